//! Frames through zenoh on loopback: a router, a publishing client and a
//! subscribing client in this process, the same path the camera's frames take.
//!
//! - throughput: frames published as fast as the subscriber takes them
//!   (blocking QoS, FIFO subscriber), frames/s from first put to last receipt;
//! - latency: frames paced at `--rate` Hz, capture stamp → decoded at the subscriber.
//!
//! With `--separate-processes` the subscribing client is a second process (this
//! binary again, in its hidden `--sink` mode), as between two services on one host:
//! zenoh's shared memory then has to cross a process boundary.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context;

use rpf_proto::pubsub::{Delivery, Publisher, Subscriber};
use rpf_proto::stats::{percentile, StatsRegistry};
use rpf_proto::topics::{Qos, FRAMES};
use rpf_proto::{Frame, Keys, PixelEncoding};

use super::{free_tcp_endpoint, median};

#[derive(Debug, Clone, clap::Args)]
pub struct TransportArgs {
    /// MOT folder whose 768×576 JPEG frames are sent.
    #[arg(long, default_value = "../shared/data/pets09_s2l1")]
    pub frames_from: PathBuf,
    /// Frames per throughput run.
    #[arg(long, default_value_t = 300)]
    pub frames: usize,
    /// Frames per latency run.
    #[arg(long, default_value_t = 100)]
    pub latency_frames: usize,
    /// Publishing rate of the latency runs.
    #[arg(long, default_value_t = 30.0)]
    pub rate: f64,
    /// Repeats of each run; medians are reported.
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    /// A zenoh config key for the router and both clients, `KEY:VALUE` (repeatable),
    /// e.g. `transport/shared_memory/enabled:false` to measure without shared memory.
    #[arg(long = "zenoh-cfg", value_name = "KEY:VALUE")]
    pub zenoh_cfg: Vec<String>,
    /// The subscribing client in a process of its own, as between services on one host.
    #[arg(long)]
    pub separate_processes: bool,
    /// The subscriber of a `--separate-processes` run: connects here, takes
    /// `--sink-count` frames of robot `--sink-robot`, prints each one's latency.
    #[arg(long, hide = true, value_name = "ENDPOINT")]
    pub sink: Option<String>,
    #[arg(long, hide = true, default_value = "")]
    pub sink_robot: String,
    #[arg(long, hide = true, default_value_t = 0)]
    pub sink_count: usize,
    #[arg(long)]
    pub json: bool,
}

fn load_frames(dir: &std::path::Path, n: usize) -> anyhow::Result<(Vec<Frame>, Vec<Frame>)> {
    let mut jpeg = Vec::new();
    let mut raw = Vec::new();
    for i in 1..=n {
        let path = dir.join("img1").join(format!("{i:06}.jpg"));
        let data = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
        let img = image::load_from_memory(&data).with_context(|| format!("decoding {}", path.display()))?.into_rgb8();
        let (w, h) = img.dimensions();
        let frame = |encoding, data| Frame { seq: 0, source_index: i as u64 - 1, source: dir.display().to_string(), width: w, height: h, encoding, data };
        jpeg.push(frame(PixelEncoding::Jpeg, data));
        raw.push(frame(PixelEncoding::Rgb8, img.into_raw()));
    }
    Ok((jpeg, raw))
}

struct Link {
    endpoint: String,
    cfg: Vec<String>,
    _router: zenoh::Session,
    publisher_session: zenoh::Session,
    subscriber_session: zenoh::Session,
    stats: std::sync::Arc<StatsRegistry>,
}

/// Fresh keys per run, so a run's publisher never matches the previous run's
/// subscriber while that one is still being undeclared.
fn run_keys() -> anyhow::Result<Keys> {
    static RUN: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    Ok(Keys::new(&format!("bench{}-{}", std::process::id(), RUN.fetch_add(1, std::sync::atomic::Ordering::Relaxed)))?)
}

async fn link(cfg: &[String]) -> anyhow::Result<Link> {
    let endpoint = free_tcp_endpoint()?;
    let mut router = rpf_proto::session::router_config(std::slice::from_ref(&endpoint), &[])?;
    rpf_proto::session::ZenohArgs { cfg: cfg.to_vec(), ..Default::default() }.apply_overrides(&mut router)?;
    let router = zenoh::open(router).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    let client = rpf_proto::session::ZenohArgs { cfg: cfg.to_vec(), ..rpf_proto::session::ZenohArgs::client_of(&endpoint) };
    Ok(Link {
        endpoint,
        cfg: cfg.to_vec(),
        _router: router,
        publisher_session: client.open().await?,
        subscriber_session: client.open().await?,
        stats: StatsRegistry::new("bench", 1),
    })
}

/// Takes `n` frames (or what comes within 10 s of the last): each one's capture →
/// decoded latency in ms, and the wall clock (ns) at the last.
async fn receive(sub: Subscriber<Frame>, n: usize) -> (Vec<f64>, u64) {
    let mut lat = Vec::with_capacity(n);
    while lat.len() < n {
        match sub.recv_timeout(Duration::from_secs(10)).await {
            Ok(Some(r)) => lat.push(rpf_proto::now_ns().saturating_sub(r.header.capture_ns) as f64 / 1e6),
            _ => break,
        }
    }
    (lat, rpf_proto::now_ns())
}

/// The subscriber, in this process or (`--separate-processes`) in a child.
enum Sink {
    Task(tokio::task::JoinHandle<(Vec<f64>, u64)>),
    Child(std::process::Child),
}

async fn sink(link: &Link, separate: bool, n: usize) -> anyhow::Result<(Keys, Sink)> {
    let keys = run_keys()?;
    if !separate {
        let sub = Subscriber::declare(&link.subscriber_session, &keys, FRAMES, Delivery::All(16), &link.stats).await?;
        return Ok((keys, Sink::Task(tokio::spawn(receive(sub, n)))));
    }
    let exe = std::env::current_exe().context("finding this binary for the subscriber process")?;
    let mut cmd = std::process::Command::new(&exe);
    cmd.args(["--log", "warn", "bench", "transport", "--sink", &link.endpoint, "--sink-robot", keys.robot(), "--sink-count", &n.to_string()]);
    for c in &link.cfg {
        cmd.args(["--zenoh-cfg", c]);
    }
    let child = cmd.stdout(std::process::Stdio::piped()).spawn().with_context(|| format!("starting the subscriber process {}", exe.display()))?;
    Ok((keys, Sink::Child(child)))
}

impl Sink {
    async fn finish(self) -> anyhow::Result<(Vec<f64>, u64)> {
        match self {
            Sink::Task(t) => Ok(t.await?),
            Sink::Child(c) => {
                let out = tokio::task::spawn_blocking(move || c.wait_with_output()).await??;
                anyhow::ensure!(out.status.success(), "the subscriber process failed: {}", out.status);
                let text = String::from_utf8_lossy(&out.stdout);
                let mut lat = Vec::new();
                let mut end = 0;
                for line in text.lines() {
                    match line.strip_prefix("end ") {
                        Some(ns) => end = ns.parse().with_context(|| format!("subscriber's line {line:?}"))?,
                        None => lat.push(line.parse().with_context(|| format!("subscriber's line {line:?}"))?),
                    }
                }
                Ok((lat, end))
            }
        }
    }
}

/// `--sink`: the subscribing client of a `--separate-processes` run.
async fn run_sink(endpoint: &str, args: &TransportArgs) -> anyhow::Result<ExitCode> {
    let client = rpf_proto::session::ZenohArgs { cfg: args.zenoh_cfg.clone(), ..rpf_proto::session::ZenohArgs::client_of(endpoint) };
    let session = client.open().await?;
    let stats = StatsRegistry::new("bench-sink", 1);
    let sub = Subscriber::declare(&session, &Keys::new(&args.sink_robot)?, FRAMES, Delivery::All(16), &stats).await?;
    let (lat, end) = receive(sub, args.sink_count).await;
    for l in lat {
        println!("{l}");
    }
    println!("end {end}");
    Ok(ExitCode::SUCCESS)
}

/// Frames/s with the publisher blocking on a subscriber that takes everything.
async fn throughput(link: &Link, separate: bool, frames: &[Frame], n: usize) -> anyhow::Result<f64> {
    let (keys, sink) = sink(link, separate, n).await?;
    let publ = Publisher::declare_with_qos(&link.publisher_session, &keys, FRAMES, Qos::Reliable, &link.stats).await?;
    anyhow::ensure!(publ.wait_for_subscribers(Duration::from_secs(10)).await?, "subscriber never matched");
    let start = rpf_proto::now_ns();
    for i in 0..n {
        let mut f = frames[i % frames.len()].clone();
        f.seq = i as u64;
        publ.put_with_seq(&f, i as u64, rpf_proto::now_ns()).await?;
    }
    let (got, end) = sink.finish().await?;
    anyhow::ensure!(got.len() == n, "received {} of {n} frames", got.len());
    Ok(n as f64 / (end.saturating_sub(start) as f64 / 1e9))
}

/// Capture → decoded latencies (ms) of paced frames.
async fn latency(link: &Link, separate: bool, frames: &[Frame], n: usize, rate: f64) -> anyhow::Result<Vec<f64>> {
    let (keys, sink) = sink(link, separate, n).await?;
    let publ = Publisher::declare(&link.publisher_session, &keys, FRAMES, &link.stats).await?;
    anyhow::ensure!(publ.wait_for_subscribers(Duration::from_secs(10)).await?, "subscriber never matched");
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / rate));
    for i in 0..n {
        tick.tick().await;
        let mut f = frames[i % frames.len()].clone();
        f.seq = i as u64;
        publ.put_with_seq(&f, i as u64, rpf_proto::now_ns()).await?;
    }
    Ok(sink.finish().await?.0)
}

/// The envelope alone, no zenoh: ms to encode and to decode one frame (medians).
fn codec(frames: &[Frame], n: usize) -> anyhow::Result<(f64, f64)> {
    let (mut enc, mut dec) = (Vec::new(), Vec::new());
    for i in 0..n {
        let t = Instant::now();
        let bytes = rpf_proto::envelope::encode(&frames[i % frames.len()], 1, i as u64, 0)?;
        enc.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        let (_, f): (_, Frame) = rpf_proto::envelope::decode(&bytes)?;
        dec.push(t.elapsed().as_secs_f64() * 1e3);
        std::hint::black_box(f);
    }
    Ok((median(enc), median(dec)))
}

pub async fn run(args: TransportArgs) -> anyhow::Result<ExitCode> {
    if let Some(endpoint) = &args.sink {
        return run_sink(endpoint, &args).await;
    }
    let (jpeg, raw) = load_frames(&args.frames_from, 50)?;
    let link = link(&args.zenoh_cfg).await?;
    let mut rows = Vec::new();
    for (name, frames) in [("raw", &raw), ("jpeg", &jpeg)] {
        let mut fps = Vec::new();
        let mut lat = Vec::new();
        for r in 0..args.repeats {
            eprintln!("[bench transport] {name}: run {}/{}", r + 1, args.repeats);
            fps.push(throughput(&link, args.separate_processes, frames, args.frames).await?);
            lat.extend(latency(&link, args.separate_processes, frames, args.latency_frames, args.rate).await?);
        }
        let bytes = frames.iter().map(|f| f.data.len()).sum::<usize>() as f64 / frames.len() as f64;
        let (enc, dec) = codec(frames, args.latency_frames)?;
        rows.push((name, median(fps), percentile(lat.clone(), 50.0), percentile(lat, 99.0), bytes, enc, dec));
    }
    let processes = if args.separate_processes { "the subscriber in a second process" } else { "one process" };
    println!("frames 768x576 through zenoh on loopback (router + 2 clients, {processes}), medians of {} runs", args.repeats);
    println!("{:<6} {:>12} {:>10} {:>14} {:>14} {:>14} {:>14}", "FORMAT", "FRAME BYTES", "FPS", "LAT p50 ms", "LAT p99 ms", "ENCODE ms", "DECODE ms");
    for (name, fps, p50, p99, bytes, enc, dec) in &rows {
        println!("{name:<6} {bytes:>12.0} {fps:>10.1} {p50:>14.3} {p99:>14.3} {enc:>14.3} {dec:>14.3}");
    }
    if args.json {
        let v = serde_json::json!({
            "raw_fps": rows[0].1, "raw_latency_ms_p50": rows[0].2, "raw_latency_ms_p99": rows[0].3, "raw_frame_bytes": rows[0].4,
            "jpeg_fps": rows[1].1, "jpeg_latency_ms_p50": rows[1].2, "jpeg_latency_ms_p99": rows[1].3, "jpeg_frame_bytes": rows[1].4,
            "raw_encode_ms": rows[0].5, "raw_decode_ms": rows[0].6, "jpeg_encode_ms": rows[1].5, "jpeg_decode_ms": rows[1].6,
            "zenoh_cfg": args.zenoh_cfg, "separate_processes": args.separate_processes,
            "latency_rate_hz": args.rate, "repeats": args.repeats,
        });
        println!("{v}");
    }
    Ok(ExitCode::SUCCESS)
}
