//! `rpf monitor`: what is alive and what flows, from any zenoh endpoint.
//!
//! - services from liveliness tokens (`rpf/<robot>/alive/<service>/<instance>`),
//!   so a restarted service shows up as a new instance;
//! - per topic: message rate, bandwidth, latency (capture time → now) and
//!   envelope decode errors seen by the monitor;
//! - per service: its own stats (decode errors, processing time) via its queryable.

use std::collections::{BTreeMap, VecDeque};
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde::Serialize;
use zenoh::sample::SampleKind;

use rpf_proto::session::ZenohArgs;
use rpf_proto::stats::percentile;
use rpf_proto::{Keys, ServiceStatus};

#[derive(Debug, Clone, clap::Args)]
pub struct MonitorArgs {
    #[arg(long, default_value = "robot")]
    pub robot: String,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// Print decoded messages of one topic (`camera/frames` or a full key) as JSON lines.
    #[arg(long, value_name = "TOPIC")]
    pub echo: Option<String>,
    /// With --echo: stop after this many messages.
    #[arg(long)]
    pub count: Option<u64>,
    /// Stop after this many seconds (default: run until Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Seconds between tables.
    #[arg(long, default_value_t = 1.0)]
    pub interval: f64,
    /// Print JSON snapshots (one per line) instead of tables.
    #[arg(long)]
    pub json: bool,
}

/// Rates are computed over this trailing window.
const WINDOW: Duration = Duration::from_secs(3);

#[derive(Default)]
struct TopicState {
    messages: u64,
    bytes: u64,
    decode_errors: u64,
    kind: Option<&'static str>,
    first_seen: Option<Instant>,
    /// (arrival, bytes, latency ms) over the trailing window.
    recent: VecDeque<(Instant, usize, f64)>,
}

#[derive(Clone)]
struct ServiceEntry {
    alive: bool,
    since: Instant,
}

#[derive(Default)]
struct State {
    topics: BTreeMap<String, TopicState>,
    services: BTreeMap<(String, u64), ServiceEntry>,
}

#[derive(Debug, Clone, Serialize)]
pub struct TopicSnapshot {
    pub key: String,
    pub kind: Option<&'static str>,
    pub messages: u64,
    pub decode_errors: u64,
    pub rate_hz: f64,
    pub bandwidth_bytes_per_s: f64,
    pub latency_ms_p50: f64,
    pub latency_ms_p99: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct ServiceSnapshot {
    pub service: String,
    pub instance: String,
    pub alive: bool,
    pub seen_s: f64,
    /// From the service's stats queryable, when it answered.
    pub stats: Option<ServiceStatus>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Snapshot {
    pub robot: String,
    pub services: Vec<ServiceSnapshot>,
    pub topics: Vec<TopicSnapshot>,
}

/// A running monitor on one session.
pub struct Monitor {
    keys: Keys,
    state: Arc<Mutex<State>>,
    _data: zenoh::pubsub::Subscriber<()>,
    _alive: zenoh::pubsub::Subscriber<()>,
}

impl Monitor {
    pub async fn start(session: &zenoh::Session, keys: Keys) -> anyhow::Result<Monitor> {
        let state: Arc<Mutex<State>> = Arc::default();
        let s = state.clone();
        let data_keys = keys.clone();
        let data = session
            .declare_subscriber(keys.all_topics())
            .callback(move |sample| {
                let key = sample.key_expr().as_str();
                if data_keys.parse_topic(key).is_none_or(|(_, t)| t == rpf_proto::keys::STATS) {
                    return;
                }
                let bytes = sample.payload().to_bytes();
                let mut st = s.lock().expect("monitor lock");
                let t = st.topics.entry(key.to_string()).or_default();
                match rpf_proto::decode_header(&bytes) {
                    Ok(h) => {
                        t.messages += 1;
                        t.bytes += bytes.len() as u64;
                        t.kind = Some(h.kind.name());
                        t.first_seen.get_or_insert_with(Instant::now);
                        let latency_ms = (rpf_proto::now_ns().saturating_sub(h.capture_ns)) as f64 / 1e6;
                        let now = Instant::now();
                        t.recent.push_back((now, bytes.len(), latency_ms));
                        while t.recent.front().is_some_and(|(at, _, _)| now.duration_since(*at) > WINDOW) {
                            t.recent.pop_front();
                        }
                    }
                    Err(_) => t.decode_errors += 1,
                }
            })
            .await
            .map_err(|e| anyhow::anyhow!("subscribing to {}: {e}", keys.all_topics()))?;
        let s = state.clone();
        let alive_keys = keys.clone();
        let alive = session
            .liveliness()
            .declare_subscriber(keys.all_liveliness())
            .history(true)
            .callback(move |sample| {
                let Some(id) = alive_keys.parse_liveliness(sample.key_expr().as_str()) else { return };
                let alive = sample.kind() == SampleKind::Put;
                s.lock().expect("monitor lock").services.insert(id, ServiceEntry { alive, since: Instant::now() });
            })
            .await
            .map_err(|e| anyhow::anyhow!("subscribing to {}: {e}", keys.all_liveliness()))?;
        Ok(Monitor { keys, state, _data: data, _alive: alive })
    }

    /// The current picture, with each live service's own stats.
    pub async fn snapshot(&self, session: &zenoh::Session) -> Snapshot {
        let mut stats: BTreeMap<u64, ServiceStatus> = BTreeMap::new();
        if let Ok(replies) = session.get(self.keys.all_stats()).timeout(Duration::from_millis(500)).await {
            while let Ok(reply) = replies.recv_async().await {
                if let Ok(sample) = reply.result() {
                    if let Ok((_, st)) = rpf_proto::decode::<ServiceStatus>(&sample.payload().to_bytes()) {
                        stats.insert(st.instance, st);
                    }
                }
            }
        }
        let st = self.state.lock().expect("monitor lock");
        let now = Instant::now();
        let topics = st
            .topics
            .iter()
            .map(|(key, t)| {
                let recent: Vec<_> = t.recent.iter().filter(|(at, _, _)| now.duration_since(*at) <= WINDOW).collect();
                // Over the trailing window, or since the first message when that is more recent.
                let span = t.first_seen.map_or(WINDOW, |f| now.duration_since(f).min(WINDOW)).as_secs_f64().max(0.1);
                let lat: Vec<f64> = recent.iter().map(|(_, _, l)| *l).collect();
                TopicSnapshot {
                    key: key.clone(),
                    kind: t.kind,
                    messages: t.messages,
                    decode_errors: t.decode_errors,
                    rate_hz: recent.len() as f64 / span,
                    bandwidth_bytes_per_s: 0.0 + recent.iter().map(|(_, b, _)| *b as f64).sum::<f64>() / span,
                    latency_ms_p50: percentile(lat.clone(), 50.0),
                    latency_ms_p99: percentile(lat, 99.0),
                }
            })
            .collect();
        let services = st
            .services
            .iter()
            .map(|((service, instance), e)| ServiceSnapshot {
                service: service.clone(),
                instance: format!("{instance:016x}"),
                alive: e.alive,
                seen_s: now.duration_since(e.since).as_secs_f64(),
                stats: stats.get(instance).cloned(),
            })
            .collect();
        Snapshot { robot: self.keys.robot().to_string(), services, topics }
    }
}

fn human_bytes(b: f64) -> String {
    match b {
        b if b >= 1e6 => format!("{:.1} MB/s", b / 1e6),
        b if b >= 1e3 => format!("{:.1} kB/s", b / 1e3),
        b => format!("{b:.0} B/s"),
    }
}

/// The snapshot as a table for a terminal.
pub fn render(s: &Snapshot) -> String {
    let mut out = format!("robot {}\n", s.robot);
    // DROPPED: what the service skipped on purpose (stale frames under load, samples
    // beyond reid's outbox while no trainer is reachable), summed over its topics.
    out += &format!("{:<12} {:<18} {:<6} {:>8} {:>10} {:>10} {:>10}\n", "SERVICE", "INSTANCE", "STATE", "PID", "P50 ms", "DEC.ERR", "DROPPED");
    for sv in &s.services {
        let (pid, p50, errs, dropped) = match &sv.stats {
            Some(st) => (
                st.pid.to_string(),
                format!("{:.2}", st.processing_ms_p50),
                st.topics.iter().map(|t| t.decode_errors).sum::<u64>().to_string(),
                st.topics.iter().map(|t| t.dropped).sum::<u64>().to_string(),
            ),
            None => ("-".into(), "-".into(), "-".into(), "-".into()),
        };
        let state = if sv.alive { "alive" } else { "gone" };
        out += &format!("{:<12} {:<18} {:<6} {:>8} {:>10} {:>10} {:>10}\n", sv.service, sv.instance, state, pid, p50, errs, dropped);
    }
    out += &format!("{:<34} {:<16} {:>9} {:>8} {:>12} {:>9} {:>9} {:>8}\n", "TOPIC", "TYPE", "MSGS", "HZ", "BANDWIDTH", "LAT p50", "LAT p99", "DEC.ERR");
    for t in &s.topics {
        out += &format!(
            "{:<34} {:<16} {:>9} {:>8.1} {:>12} {:>7.1}ms {:>7.1}ms {:>8}\n",
            t.key,
            t.kind.unwrap_or("?"),
            t.messages,
            t.rate_hz,
            human_bytes(t.bandwidth_bytes_per_s),
            t.latency_ms_p50,
            t.latency_ms_p99,
            t.decode_errors
        );
    }
    out
}

async fn echo(session: &zenoh::Session, keys: &Keys, topic: &str, count: Option<u64>, deadline: Option<Instant>) -> anyhow::Result<()> {
    let key = if topic.starts_with(rpf_proto::keys::ROOT) { topic.to_string() } else { format!("rpf/{}/{topic}", keys.robot()) };
    let sub =
        session.declare_subscriber(key.clone()).with(zenoh::handlers::FifoChannel::new(256)).await.map_err(|e| anyhow::anyhow!("subscribing to {key}: {e}"))?;
    // On stderr, so a script (or a test) knows when it may start publishing.
    eprintln!("echo: subscribed to {key}");
    let mut printed = 0u64;
    while count.is_none_or(|c| printed < c) {
        let left = deadline.map(|d| d.saturating_duration_since(Instant::now())).unwrap_or(Duration::from_secs(3600));
        let Ok(Ok(sample)) = tokio::time::timeout(left, sub.recv_async()).await else { break };
        let bytes = sample.payload().to_bytes();
        let line = match rpf_proto::envelope::decode_to_json(&bytes) {
            Ok((h, v)) => serde_json::json!({ "key": sample.key_expr().as_str(), "header": h, "message": v }),
            Err(e) => serde_json::json!({ "key": sample.key_expr().as_str(), "decode_error": e.to_string(), "bytes": bytes.len() }),
        };
        println!("{line}");
        printed += 1;
    }
    Ok(())
}

pub async fn run(args: MonitorArgs) -> anyhow::Result<ExitCode> {
    let keys = Keys::new(&args.robot)?;
    let session = args.zenoh.open().await?;
    let deadline = args.duration.map(|d| Instant::now() + Duration::from_secs_f64(d));
    if let Some(topic) = &args.echo {
        echo(&session, &keys, topic, args.count, deadline).await?;
        let _ = session.close().await;
        return Ok(ExitCode::SUCCESS);
    }
    let monitor = Monitor::start(&session, keys).await?;
    let mut shutdown = rpf_runtime::Shutdown::install();
    let interval = Duration::from_secs_f64(args.interval.max(0.1));
    loop {
        let done = deadline.is_some_and(|d| Instant::now() + interval > d);
        let wait = if done { deadline.map(|d| d.saturating_duration_since(Instant::now())).unwrap_or(interval) } else { interval };
        let interrupted = tokio::select! {
            _ = tokio::time::sleep(wait) => false,
            _ = shutdown.wait() => true,
        };
        let snap = monitor.snapshot(&session).await;
        if args.json {
            println!("{}", serde_json::to_string(&snap)?);
        } else {
            println!("{}", render(&snap));
        }
        if done || interrupted {
            break;
        }
    }
    let _ = session.close().await;
    Ok(ExitCode::SUCCESS)
}
