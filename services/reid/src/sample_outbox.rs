//! Samples for the trainer, kept until it acknowledges them, so that a trainer
//! restart or a cut link between the robot and the base station loses nothing
//! within the bound.
//!
//! Every samples message has a number of its own (`seq`, from 1 in the order
//! pushed; a camera that restarts numbers its frames from 0 again, so frame
//! numbers cannot order samples) and names the one sent before it (`previous_seq`);
//! the trainer takes a message only if it has that one and acknowledges
//! cumulatively (`SamplesAck`). What is not acknowledged `resend_after` after
//! it was sent is sent again, in order, once the trainer is reachable, and all
//! of it at once when a trainer (re)appears (`rewind`). Beyond
//! `capacity` unacknowledged messages the oldest are dropped and counted; the
//! chain then restarts from the last acknowledged message, so the trainer
//! takes what follows instead of waiting for what is gone.
//!
//! With an [`OutboxJournal`] attached, every push and acknowledgement is also
//! written to disk, so a restarted reid continues the chain ([`SampleOutbox::resume`]).

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use rpf_proto::TrainingSamples;

use crate::outbox_journal::{OutboxJournal, OutboxJournalError, RecoveredOutbox};

struct Pending {
    msg: TrainingSamples,
    sent_at: Option<Instant>,
    sent_before: bool,
}

pub struct SampleOutbox {
    capacity: usize,
    resend_after: Duration,
    queue: VecDeque<Pending>,
    acked: Option<u64>,
    /// When an acknowledgement last moved forward: while they keep coming
    /// (a trainer working through a backlog) nothing is sent twice.
    progress_at: Option<Instant>,
    /// How long to wait before the next resend: `resend_after`, doubled after
    /// every resend without progress (a backlog over a slow link is not sent
    /// again and again), back to `resend_after` when an acknowledgement moves.
    wait: Duration,
    dropped: u64,
    resent: u64,
    /// The number the next pushed message gets.
    next_seq: u64,
    journal: Option<OutboxJournal>,
}

impl SampleOutbox {
    pub fn new(capacity: usize, resend_after: Duration) -> SampleOutbox {
        SampleOutbox {
            capacity: capacity.max(1),
            resend_after,
            queue: VecDeque::new(),
            acked: None,
            progress_at: None,
            wait: resend_after,
            dropped: 0,
            resent: 0,
            next_seq: 1,
            journal: None,
        }
    }

    /// Continues the chain a previous process journaled: its unacknowledged
    /// messages wait to be sent again, new ones are numbered after its last.
    pub fn resume(capacity: usize, resend_after: Duration, recovered: &RecoveredOutbox) -> SampleOutbox {
        let mut o = SampleOutbox::new(capacity, resend_after);
        o.next_seq = recovered.next_seq.max(1);
        o.acked = recovered.acked;
        o.queue = recovered.pending.iter().map(|m| Pending { msg: m.clone(), sent_at: None, sent_before: true }).collect();
        while o.queue.len() > o.capacity {
            o.queue.pop_front();
            o.dropped += 1;
        }
        o
    }

    /// From now on every push and acknowledgement is journaled too.
    pub fn attach_journal(&mut self, journal: OutboxJournal) {
        self.journal = Some(journal);
    }

    /// The unacknowledged messages, oldest first.
    pub fn pending(&self) -> Vec<&TrainingSamples> {
        self.queue.iter().map(|p| &p.msg).collect()
    }

    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    pub fn acked(&self) -> Option<u64> {
        self.acked
    }

    /// Writes to the journal, if one is attached, given the unacknowledged
    /// messages, the next number and the last acknowledged; a failure is
    /// logged and the outbox goes on in memory.
    fn journal(&mut self, write: impl FnOnce(&mut OutboxJournal, &[&TrainingSamples], u64, Option<u64>) -> Result<(), OutboxJournalError>) {
        let Some(j) = self.journal.as_mut() else { return };
        let pending: Vec<&TrainingSamples> = self.queue.iter().map(|p| &p.msg).collect();
        if let Err(e) = write(j, &pending, self.next_seq, self.acked) {
            tracing::warn!(error = %rpf_runtime::ErrorChain(&e), "sample outbox not journaled: a kill now would lose these samples");
        }
    }

    /// A learning frame's samples, to be sent; gives them their `seq`.
    pub fn push(&mut self, mut msg: TrainingSamples) {
        msg.seq = self.next_seq;
        self.next_seq += 1;
        self.queue.push_back(Pending { msg, sent_at: None, sent_before: false });
        let dropped_before = self.dropped;
        while self.queue.len() > self.capacity {
            self.queue.pop_front();
            self.dropped += 1;
        }
        let dropped = self.dropped > dropped_before;
        self.journal(|j, pending, next_seq, acked| {
            j.pushed(pending.last().expect("the message just pushed"))?;
            // Nothing is acknowledged while no trainer is reachable: the log is kept bounded here.
            if dropped {
                j.compact_if_due(next_seq, acked, pending)?;
            }
            Ok(())
        });
    }

    /// The trainer has every message up to `seq` (as of `now`).
    pub fn ack(&mut self, seq: u64, now: Instant) {
        let forward = self.acked.is_none_or(|a| seq > a);
        if forward {
            self.progress_at = Some(now);
            self.wait = self.resend_after;
        }
        while self.queue.front().is_some_and(|p| p.msg.seq <= seq) {
            self.queue.pop_front();
        }
        self.acked = Some(self.acked.map_or(seq, |a| a.max(seq)));
        if forward {
            self.journal(|j, pending, next_seq, acked| {
                j.acked(seq)?;
                j.compact_if_due(next_seq, acked, pending)
            });
        }
    }

    /// What to publish now, in order, each naming its predecessor. Nothing while
    /// the trainer is unreachable; everything unacknowledged once the oldest has
    /// waited for its acknowledgement and no acknowledgement has moved forward
    /// for as long (`resend_after`, doubling per fruitless resend); otherwise
    /// what was never sent.
    pub fn due(&mut self, now: Instant, reachable: bool) -> Vec<TrainingSamples> {
        if !reachable {
            return vec![];
        }
        let wait = self.wait;
        let waited = |t: Instant| now.duration_since(t) >= wait;
        let stalled = self.queue.front().and_then(|p| p.sent_at).is_some_and(waited) && self.progress_at.is_none_or(waited);
        if stalled {
            self.wait = (self.wait * 2).min(self.resend_after * 8);
        }
        let mut previous = self.acked;
        let mut out = Vec::new();
        for p in self.queue.iter_mut() {
            if stalled || p.sent_at.is_none() {
                if p.sent_before {
                    self.resent += 1;
                }
                p.sent_at = Some(now);
                p.sent_before = true;
                let mut msg = p.msg.clone();
                msg.previous_seq = previous;
                out.push(msg);
            }
            previous = Some(p.msg.seq);
        }
        out
    }

    /// A trainer (re)appeared: what it has not acknowledged may never have
    /// reached it (sent over a link that was dropping), so all of it goes
    /// again at the next `due`, and the resend wait starts over.
    pub fn rewind(&mut self) {
        for p in self.queue.iter_mut() {
            p.sent_at = None;
        }
        self.wait = self.resend_after;
    }

    /// Messages not acknowledged yet.
    pub fn unacknowledged(&self) -> usize {
        self.queue.len()
    }

    /// Messages dropped because more than `capacity` were waiting.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Messages sent more than once.
    pub fn resent(&self) -> u64 {
        self.resent
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Samples of camera frame `frame`.
    fn msg(frame: u64) -> TrainingSamples {
        TrainingSamples { frame_seq: frame, ..Default::default() }
    }

    /// (frame, seq, previous seq) of what went out.
    fn chain(v: &[TrainingSamples]) -> Vec<(u64, u64, Option<u64>)> {
        v.iter().map(|m| (m.frame_seq, m.seq, m.previous_seq)).collect()
    }

    /// (seq, previous seq) of what went out.
    fn seqs(v: &[TrainingSamples]) -> Vec<(u64, Option<u64>)> {
        v.iter().map(|m| (m.seq, m.previous_seq)).collect()
    }

    #[test]
    fn sends_once_chains_and_resends_what_is_not_acknowledged() {
        let t0 = Instant::now();
        let mut o = SampleOutbox::new(8, Duration::from_secs(2));
        o.push(msg(3));
        o.push(msg(5));
        assert_eq!(chain(&o.due(t0, true)), [(3, 1, None), (5, 2, Some(1))], "numbered in the order pushed");
        assert!(o.due(t0 + Duration::from_secs(1), true).is_empty(), "sent once until the resend time");
        o.ack(1, t0 + Duration::from_millis(1500));
        o.push(msg(8));
        assert_eq!(seqs(&o.due(t0 + Duration::from_secs(1), true)), [(3, Some(2))]);
        // An acknowledgement came 1.5 s in: the trainer is working through them, nothing twice yet.
        assert!(o.due(t0 + Duration::from_secs(3), true).is_empty());
        // 2 and 3 are never acknowledged: both again, in order, once nothing moved for the resend time.
        assert_eq!(seqs(&o.due(t0 + Duration::from_millis(3600), true)), [(2, Some(1)), (3, Some(2))]);
        assert_eq!(o.resent(), 2);
        // Still nothing: the next resend waits twice as long (4 s), then 8 s.
        assert!(o.due(t0 + Duration::from_millis(7000), true).is_empty());
        assert_eq!(o.due(t0 + Duration::from_millis(7700), true).len(), 2);
        assert!(o.due(t0 + Duration::from_millis(15000), true).is_empty());
        assert_eq!(o.due(t0 + Duration::from_millis(15800), true).len(), 2);
        // Progress resets the wait.
        o.ack(2, t0 + Duration::from_secs(16));
        assert_eq!(seqs(&o.due(t0 + Duration::from_secs(18), true)), [(3, Some(2))]);
    }

    #[test]
    fn keeps_the_newest_while_unreachable_and_counts_what_it_drops() {
        let t0 = Instant::now();
        let mut o = SampleOutbox::new(3, Duration::from_secs(2));
        o.push(msg(1));
        o.due(t0, true);
        o.ack(1, t0);
        for s in 2..=6 {
            o.push(msg(s));
            assert!(o.due(t0, false).is_empty(), "nothing goes out while the trainer is unreachable");
        }
        assert_eq!((o.unacknowledged(), o.dropped()), (3, 2));
        // The chain restarts at the last acknowledged message: 2 and 3 are gone.
        assert_eq!(seqs(&o.due(t0, true)), [(4, Some(1)), (5, Some(4)), (6, Some(5))]);
        o.ack(6, t0);
        assert_eq!(o.unacknowledged(), 0);
    }

    #[test]
    fn a_trainer_that_reappears_gets_everything_unacknowledged_at_once() {
        let t0 = Instant::now();
        let mut o = SampleOutbox::new(8, Duration::from_secs(2));
        o.push(msg(1));
        o.push(msg(2));
        o.due(t0, true);
        o.ack(1, t0);
        o.push(msg(3));
        assert_eq!(seqs(&o.due(t0, true)), [(3, Some(2))]);
        o.rewind();
        assert_eq!(seqs(&o.due(t0 + Duration::from_millis(100), true)), [(2, Some(1)), (3, Some(2))], "no resend wait after a rewind");
        assert_eq!(o.resent(), 2);
    }

    #[test]
    fn while_no_trainer_acknowledges_the_journal_holds_about_what_the_outbox_holds() {
        let dir = std::env::temp_dir().join(format!("rpf-outbox-bounded-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut o = SampleOutbox::new(4, Duration::from_secs(2));
        o.attach_journal(OutboxJournal::create(&dir, 9, 1, None, &[]).unwrap());
        // One 1 MB patch per message, 30 messages, nothing acknowledged: the outbox keeps 4.
        let big = |frame: u64| {
            let patch = rpf_proto::Patch { width: 1, height: 1, rgb: vec![7; 1 << 20] };
            let sample = rpf_proto::TrainingSample {
                sample_id: frame,
                frame_seq: frame,
                track_id: 1,
                label: rpf_proto::SampleLabel::Target,
                orientation: rpf_proto::Orientation::Front,
                parts: Default::default(),
                patch,
            };
            TrainingSamples { frame_seq: frame, samples: vec![sample], ..Default::default() }
        };
        for f in 0..30 {
            o.push(big(f));
        }
        let size = std::fs::metadata(OutboxJournal::path_in(&dir)).unwrap().len();
        // Rewritten once past 8 MB and twice what is unacknowledged (4 MB), not 30 MB.
        assert!(size < 10 << 20, "journal of {size} bytes for 4 MB unacknowledged");
        let r = OutboxJournal::recover(&dir, 4).unwrap().unwrap();
        assert_eq!(r.pending.iter().map(|m| m.frame_seq).collect::<Vec<_>>(), [26, 27, 28, 29]);
        assert_eq!(r.next_seq, 31);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
