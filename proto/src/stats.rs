//! Counters that publishers and subscribers keep, and the service-wide
//! registry that turns them into a [`ServiceStatus`](crate::ServiceStatus).

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::messages::{Direction, ServiceStatus, TopicStats};

/// Live counters of one topic in one direction.
#[derive(Debug)]
pub struct TopicCounters {
    pub key: String,
    pub direction: Direction,
    messages: AtomicU64,
    bytes: AtomicU64,
    decode_errors: AtomicU64,
    dropped: AtomicU64,
}

impl TopicCounters {
    pub fn new(key: String, direction: Direction) -> Self {
        TopicCounters { key, direction, messages: AtomicU64::new(0), bytes: AtomicU64::new(0), decode_errors: AtomicU64::new(0), dropped: AtomicU64::new(0) }
    }

    pub fn count_message(&self, bytes: usize) {
        self.messages.fetch_add(1, Ordering::Relaxed);
        self.bytes.fetch_add(bytes as u64, Ordering::Relaxed);
    }

    pub fn count_decode_error(&self) {
        self.decode_errors.fetch_add(1, Ordering::Relaxed);
    }

    pub fn count_dropped(&self, n: u64) {
        self.dropped.fetch_add(n, Ordering::Relaxed);
    }

    pub fn snapshot(&self) -> TopicStats {
        TopicStats {
            key: self.key.clone(),
            direction: self.direction,
            messages: self.messages.load(Ordering::Relaxed),
            bytes: self.bytes.load(Ordering::Relaxed),
            decode_errors: self.decode_errors.load(Ordering::Relaxed),
            dropped: self.dropped.load(Ordering::Relaxed),
        }
    }
}

/// Processing times over a sliding window of the most recent messages.
#[derive(Debug)]
pub struct ProcessingTimes {
    window: usize,
    samples: VecDeque<f64>,
    total: u64,
}

impl ProcessingTimes {
    pub fn new(window: usize) -> Self {
        ProcessingTimes { window, samples: VecDeque::with_capacity(window), total: 0 }
    }

    pub fn record(&mut self, d: Duration) {
        if self.samples.len() == self.window {
            self.samples.pop_front();
        }
        self.samples.push_back(d.as_secs_f64() * 1e3);
        self.total += 1;
    }

    /// Percentile `p` in [0, 100] of the window in ms (nearest rank); 0 when empty.
    pub fn percentile(&self, p: f64) -> f64 {
        percentile(self.samples.iter().copied().collect(), p)
    }

    pub fn total(&self) -> u64 {
        self.total
    }
}

/// Nearest-rank percentile of `values`; 0 when empty.
pub fn percentile(mut values: Vec<f64>, p: f64) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.sort_by(|a, b| a.total_cmp(b));
    let rank = ((p / 100.0) * values.len() as f64).ceil() as usize;
    values[rank.clamp(1, values.len()) - 1]
}

/// All counters of one service instance.
#[derive(Debug)]
pub struct StatsRegistry {
    pub service: String,
    pub instance: u64,
    started: Instant,
    topics: Mutex<Vec<Arc<TopicCounters>>>,
    processing: Mutex<ProcessingTimes>,
}

impl StatsRegistry {
    pub fn new(service: &str, instance: u64) -> Arc<Self> {
        Arc::new(StatsRegistry {
            service: service.to_string(),
            instance,
            started: Instant::now(),
            topics: Mutex::new(Vec::new()),
            processing: Mutex::new(ProcessingTimes::new(1024)),
        })
    }

    /// A new set of counters for `key`, reported from now on.
    pub fn topic(&self, key: &str, direction: Direction) -> Arc<TopicCounters> {
        let c = Arc::new(TopicCounters::new(key.to_string(), direction));
        self.topics.lock().expect("stats lock").push(c.clone());
        c
    }

    /// Records the time one message took to process.
    pub fn record_processing(&self, d: Duration) {
        self.processing.lock().expect("stats lock").record(d);
    }

    pub fn snapshot(&self) -> ServiceStatus {
        let p = self.processing.lock().expect("stats lock");
        ServiceStatus {
            service: self.service.clone(),
            instance: self.instance,
            pid: std::process::id(),
            host: hostname(),
            uptime_s: self.started.elapsed().as_secs_f64(),
            topics: self.topics.lock().expect("stats lock").iter().map(|t| t.snapshot()).collect(),
            processing_ms_p50: p.percentile(50.0),
            processing_ms_p99: p.percentile(99.0),
            processed: p.total(),
        }
    }
}

fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname").map(|s| s.trim().to_string()).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_use_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile(v.clone(), 50.0), 50.0);
        assert_eq!(percentile(v.clone(), 99.0), 99.0);
        assert_eq!(percentile(v, 100.0), 100.0);
        assert_eq!(percentile(vec![], 50.0), 0.0);
        assert_eq!(percentile(vec![3.0], 1.0), 3.0);
    }

    #[test]
    fn processing_window_forgets_old_samples() {
        let mut p = ProcessingTimes::new(3);
        for ms in [100, 1, 2, 3] {
            p.record(Duration::from_millis(ms));
        }
        assert_eq!(p.total(), 4);
        assert!((p.percentile(100.0) - 3.0).abs() < 1e-9);
    }
}
