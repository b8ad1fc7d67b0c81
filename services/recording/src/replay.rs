//! Publishing a recording again. Each message goes out on its recorded key
//! (or the same key under another robot name), reliably and in file order,
//! as the envelope that was recorded. Latched topics are published, not
//! served to late joiners' queries: start the subscribers first.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use zenoh::qos::CongestionControl;

use crate::mcap_recording::{Recorded, RecordingError};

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
    #[error("publishing on {key}: {reason}")]
    Zenoh { key: String, reason: String },
}

/// What to replay and where.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    pub pace: Pace,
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

/// Replays `messages` (a recording in file order) on `session`.
pub async fn replay(
    session: &zenoh::Session,
    messages: impl Iterator<Item = Result<Recorded, RecordingError>>,
    options: &ReplayOptions,
) -> Result<ReplayReport, ReplayError> {
    let mut publishers: BTreeMap<String, zenoh::pubsub::Publisher<'static>> = BTreeMap::new();
    let mut report = ReplayReport::default();
    let started = Instant::now();
    let mut first_log: Option<u64> = None;
    let mut last_log = 0u64;
    for m in messages {
        let m = m?;
        let Some((robot, service, topic)) = rpf_proto::keys::split_topic_key(&m.key) else { continue };
        if !options.topics.is_empty() && !options.topics.iter().any(|t| t.split_once('/') == Some((service, topic))) {
            continue;
        }
        let robot = options.robot.as_deref().unwrap_or(robot);
        let key = format!("{}/{robot}/{service}/{topic}", rpf_proto::keys::ROOT);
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
        if !publishers.contains_key(&key) {
            let p = session
                .declare_publisher(key.clone())
                .congestion_control(CongestionControl::Block)
                .await
                .map_err(|e| ReplayError::Zenoh { key: key.clone(), reason: e.to_string() })?;
            publishers.insert(key.clone(), p);
        }
        publishers[&key].put(m.envelope).await.map_err(|e| ReplayError::Zenoh { key: key.clone(), reason: e.to_string() })?;
        report.messages += 1;
        *report.per_key.entry(key).or_default() += 1;
    }
    report.recorded_s = first_log.map_or(0.0, |t0| (last_log - t0) as f64 / 1e9);
    report.wall_s = started.elapsed().as_secs_f64();
    Ok(report)
}
