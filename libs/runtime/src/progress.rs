//! One progress display for long work (evaluations, benchmarks, video
//! drawing): on a terminal, bars with position, rate and ETA (`indicatif`)
//! that the log lines go around instead of through (the tracing writer
//! suspends the bars while it writes: see [`init_tracing`](crate::init_tracing));
//! elsewhere (CI logs, files), plain `tracing` lines at every tenth of the
//! work and at least once a minute (none in the first 5 s), so a log stays
//! readable.

use std::io::{IsTerminal, Write};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};

/// The bars of this process, when stderr is a terminal.
fn bars() -> Option<&'static MultiProgress> {
    static BARS: OnceLock<Option<MultiProgress>> = OnceLock::new();
    BARS.get_or_init(|| std::io::stderr().is_terminal().then(|| MultiProgress::with_draw_target(ProgressDrawTarget::stderr()))).as_ref()
}

/// Plain lines begin after this long: work that takes less says only that it finished.
const QUIET: Duration = Duration::from_secs(5);

/// Work of a known size, counted in `unit`s ("frames", "steps", "tasks").
pub struct Progress {
    label: String,
    unit: &'static str,
    total: u64,
    done: u64,
    started: Instant,
    bar: Option<ProgressBar>,
    /// Plain lines: the next tenth to report, and when the last line went out.
    next_tenth: u64,
    last_line: Instant,
}

/// `123 s` → "2 min 3 s".
pub fn human_duration(d: Duration) -> String {
    let s = d.as_secs();
    match s {
        0..=59 => format!("{s} s"),
        60..=3599 => format!("{} min {} s", s / 60, s % 60),
        _ => format!("{} h {} min", s / 3600, (s % 3600) / 60),
    }
}

impl Progress {
    pub fn new(label: impl Into<String>, total: u64, unit: &'static str) -> Progress {
        let label = label.into();
        let bar = bars().map(|m| {
            let b = m.add(ProgressBar::new(total));
            b.set_style(
                ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {msg}, {elapsed} so far, ETA {eta}")
                    .expect("a valid template")
                    .progress_chars("=> "),
            );
            b.set_prefix(label.clone());
            b.set_message(unit);
            b
        });
        let now = Instant::now();
        Progress { label, unit, total, done: 0, started: now, bar, next_tenth: 1, last_line: now }
    }

    /// The estimated time left, from the rate so far.
    pub fn eta(&self) -> Option<Duration> {
        (self.done > 0 && self.total > self.done).then(|| self.started.elapsed().mul_f64((self.total - self.done) as f64 / self.done as f64))
    }

    pub fn set(&mut self, done: u64) {
        self.done = done.min(self.total);
        if let Some(b) = &self.bar {
            b.set_position(self.done);
            return;
        }
        if self.started.elapsed() < QUIET {
            return; // short work says only that it finished
        }
        let tenth = (self.done * 10).checked_div(self.total).unwrap_or(10);
        if tenth >= self.next_tenth || self.last_line.elapsed() >= Duration::from_secs(60) {
            self.next_tenth = tenth + 1;
            self.last_line = Instant::now();
            let eta = self.eta().map(|e| format!(", ETA {}", human_duration(e))).unwrap_or_default();
            let rate = self.done as f64 / self.started.elapsed().as_secs_f64().max(1e-9);
            tracing::info!(
                "{}: {}/{} {} ({:.0} %), {rate:.1} {}/s{eta}",
                self.label,
                self.done,
                self.total,
                self.unit,
                100.0 * self.done as f64 / self.total.max(1) as f64,
                self.unit
            );
        }
    }

    pub fn inc(&mut self) {
        self.set(self.done + 1);
    }

    /// Done: the bar goes, one line stays.
    pub fn finish(self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
        tracing::info!("{}: {} {} in {}", self.label, self.done, self.unit, human_duration(self.started.elapsed()));
    }
}

/// stderr for the log, with the bars moved out of the way while a line is written.
pub(crate) struct LogWriter(Vec<u8>);

impl Write for LogWriter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        if self.0.is_empty() {
            return Ok(());
        }
        let out = redact(std::mem::take(&mut self.0));
        match bars() {
            Some(m) => m.suspend(|| std::io::stderr().write_all(&out)),
            None => std::io::stderr().write_all(&out),
        }
    }
}

impl Drop for LogWriter {
    fn drop(&mut self) {
        let _ = self.flush();
    }
}

/// Secrets no log line may carry (the zenoh password from the environment),
/// each replaced by `***` in whatever a log line says.
static SECRETS: std::sync::OnceLock<Vec<Vec<u8>>> = std::sync::OnceLock::new();

pub(crate) fn set_secrets(secrets: Vec<String>) {
    let _ = SECRETS.set(secrets.into_iter().filter(|s| s.len() >= 3).map(String::into_bytes).collect());
}

fn redact(line: Vec<u8>) -> Vec<u8> {
    let Some(secrets) = SECRETS.get().filter(|s| !s.is_empty()) else { return line };
    let mut line = line;
    for secret in secrets {
        let mut out = Vec::with_capacity(line.len());
        let mut rest = &line[..];
        while let Some(at) = rest.windows(secret.len()).position(|w| w == &secret[..]) {
            out.extend_from_slice(&rest[..at]);
            out.extend_from_slice(b"***");
            rest = &rest[at + secret.len()..];
        }
        out.extend_from_slice(rest);
        line = out;
    }
    line
}

pub(crate) fn log_writer() -> LogWriter {
    LogWriter(Vec::with_capacity(256))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_secret_is_blanked_wherever_a_log_line_names_it() {
        set_secrets(vec!["hunter2".into(), "no".into()]);
        assert_eq!(redact(b"password: \"hunter2\", again hunter2hunter2; no".to_vec()), b"password: \"***\", again ******; no".to_vec());
        assert_eq!(redact(b"nothing secret".to_vec()), b"nothing secret".to_vec());
    }

    #[test]
    fn eta_follows_the_rate_and_durations_read_as_people_say_them() {
        let mut p = Progress::new("test", 100, "frames");
        assert_eq!(p.eta(), None, "nothing done: no estimate");
        p.started = Instant::now() - Duration::from_secs(10);
        p.set(25);
        let eta = p.eta().unwrap().as_secs_f64();
        assert!((eta - 30.0).abs() < 0.5, "a quarter in 10 s leaves 30 s: {eta}");
        p.set(100);
        assert_eq!(p.eta(), None);
        assert_eq!(human_duration(Duration::from_secs(42)), "42 s");
        assert_eq!(human_duration(Duration::from_secs(123)), "2 min 3 s");
        assert_eq!(human_duration(Duration::from_secs(3 * 3600 + 120)), "3 h 2 min");
    }
}
