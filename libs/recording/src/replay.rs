//! Publishing a recording again. Each message goes out on its recorded key
//! (or the same key under another robot name), reliably and in file order,
//! as the envelope that was recorded. Latched topics are published, not
//! served to late joiners' queries: start the subscribers first.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use zenoh::qos::CongestionControl;

use crate::mcap_recording::{RecordingError, RecordingReader};

/// How fast to replay.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pace {
    /// As recorded: each message at its log time's offset from the first.
    Recorded,
    /// As fast as zenoh takes them (publishers block, nothing is dropped).
    Fast,
}

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Recording(#[from] RecordingError),
    #[error("publishing on {key}")]
    Zenoh {
        key: String,
        #[source]
        source: zenoh::Error,
    },
}

/// What to replay and where.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    pub pace: Pace,
    /// Before the first message, wait up to this long until every key to be replayed has
    /// a subscriber (zenoh delivers nothing to a subscriber that is not declared yet).
    pub wait_for_subscribers: Option<Duration>,
    /// Publish under this robot name instead of the recorded one.
    pub robot: Option<String>,
    /// Only these topics (`service/topic`, e.g. `camera/frames`); empty = all.
    pub topics: Vec<String>,
}

#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReplayReport {
    pub messages: u64,
    /// Messages per key published.
    pub per_key: BTreeMap<String, u64>,
    /// Seconds between the first and the last message's log time.
    pub recorded_s: f64,
    pub wall_s: f64,
    /// With `Pace::Recorded`: how late the latest message went out, at worst.
    pub max_lag_ms: f64,
}

/// The key a recorded message is replayed on, or None when it is not replayed.
fn replay_key(key: &str, options: &ReplayOptions) -> Option<String> {
    let (robot, service, topic) = rpf_proto::keys::split_topic_key(key)?;
    if !options.topics.is_empty() && !options.topics.iter().any(|t| t.split_once('/') == Some((service, topic))) {
        return None;
    }
    let robot = options.robot.as_deref().unwrap_or(robot);
    Some(format!("{}/{robot}/{service}/{topic}", rpf_proto::keys::ROOT))
}

/// Replays a recording on `session`, in file order.
pub async fn replay(session: &zenoh::Session, recording: &RecordingReader, options: &ReplayOptions) -> Result<ReplayReport, ReplayError> {
    // Every publisher first, so that waiting for subscribers can cover them all.
    let mut publishers: BTreeMap<String, zenoh::pubsub::Publisher<'static>> = BTreeMap::new();
    for m in recording.messages()? {
        let Some(key) = replay_key(&m?.key, options) else { continue };
        if let std::collections::btree_map::Entry::Vacant(slot) = publishers.entry(key) {
            let key = slot.key().clone();
            let p = session
                .declare_publisher(key.clone())
                .congestion_control(CongestionControl::Block)
                .await
                .map_err(|source| ReplayError::Zenoh { key, source })?;
            slot.insert(p);
        }
    }
    if let Some(wait) = options.wait_for_subscribers {
        let deadline = Instant::now() + wait;
        for (key, p) in &publishers {
            loop {
                let matched = p.matching_status().await.map_err(|source| ReplayError::Zenoh { key: key.clone(), source })?.matching();
                if matched {
                    break;
                }
                if Instant::now() >= deadline {
                    tracing::warn!(key, "no subscriber yet; replaying anyway");
                    break;
                }
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }
    }
    let mut report = ReplayReport::default();
    let started = Instant::now();
    let mut first_log: Option<u64> = None;
    let mut last_log = 0u64;
    for m in recording.messages()? {
        let m = m?;
        let Some(key) = replay_key(&m.key, options) else { continue };
        let t0 = *first_log.get_or_insert(m.log_time_ns);
        last_log = last_log.max(m.log_time_ns);
        if options.pace == Pace::Recorded {
            let due = Duration::from_nanos(m.log_time_ns.saturating_sub(t0));
            let now = started.elapsed();
            if due > now {
                tokio::time::sleep(due - now).await;
            } else {
                report.max_lag_ms = report.max_lag_ms.max((now - due).as_secs_f64() * 1e3);
            }
        }
        publishers[&key].put(m.envelope).await.map_err(|source| ReplayError::Zenoh { key: key.clone(), source })?;
        report.messages += 1;
        *report.per_key.entry(key).or_default() += 1;
    }
    report.recorded_s = first_log.map_or(0.0, |t0| (last_log - t0) as f64 / 1e9);
    report.wall_s = started.elapsed().as_secs_f64();
    Ok(report)
}
