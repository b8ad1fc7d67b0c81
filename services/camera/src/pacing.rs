//! Frame pacing: the schedule is `start + n / fps` from the first frame of a run,
//! so a slow frame does not push every later frame back (no drift).

use std::time::Duration;

use tokio::time::Instant;

use crate::config::Pace;

pub struct Pacer {
    period: Option<Duration>,
    start: Option<Instant>,
}

impl Pacer {
    /// `live` sources (cameras) deliver at their own rate and are never delayed.
    pub fn new(pace: Pace, fps: f64, live: bool) -> Pacer {
        let period = (pace == Pace::Realtime && !live && fps > 0.0).then(|| Duration::from_secs_f64(1.0 / fps));
        Pacer { period, start: None }
    }

    /// Waits until frame `n` of the run is due.
    pub async fn wait(&mut self, n: u64) {
        let Some(period) = self.period else { return };
        let start = *self.start.get_or_insert_with(Instant::now);
        tokio::time::sleep_until(start + period.mul_f64(n as f64)).await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test(flavor = "multi_thread")]
    async fn realtime_pacing_follows_the_frame_rate() {
        let mut p = Pacer::new(Pace::Realtime, 50.0, false);
        let t0 = std::time::Instant::now();
        for n in 0..6 {
            p.wait(n).await;
        }
        let dt = t0.elapsed().as_secs_f64();
        assert!((0.095..0.3).contains(&dt), "5 periods of 20 ms took {dt}s");
        let mut fast = Pacer::new(Pace::Max, 1.0, false);
        let t0 = std::time::Instant::now();
        for n in 0..100 {
            fast.wait(n).await;
        }
        assert!(t0.elapsed() < Duration::from_millis(50));
    }
}
