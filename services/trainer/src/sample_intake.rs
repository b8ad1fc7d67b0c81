//! Which samples messages the trainer takes: per reid instance (the envelope's
//! producer), a message is taken only if it follows the last one taken
//! (`previous_seq`, reid's own numbering, not the camera's), so a message lost on the way is noticed and the
//! reid's outbox sends it again; a message taken already is a duplicate. The
//! acknowledgement is always the last message taken (see reid's `sample_outbox`).

use std::collections::HashMap;

use rpf_proto::TrainingSamples;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Intake {
    /// New and in order: train on it.
    Take,
    /// Taken before (a resend).
    Duplicate,
    /// Something before it is missing: not taken; the reid resends from the gap.
    Gap,
}

#[derive(Debug, Default)]
pub struct SampleIntake {
    last: HashMap<u64, u64>,
}

impl SampleIntake {
    /// An intake that has taken up to `seq` of each producer already (what a restarted trainer recovered).
    pub fn from_chains(chains: std::collections::BTreeMap<u64, u64>) -> SampleIntake {
        SampleIntake { last: chains.into_iter().collect() }
    }

    /// Whether to take `msg` from `producer`; a taken one becomes the last.
    pub fn offer(&mut self, producer: u64, msg: &TrainingSamples) -> Intake {
        let verdict = match self.last.get(&producer) {
            // A reid this trainer has not heard from: start its chain here.
            None => Intake::Take,
            Some(&last) if msg.seq <= last => Intake::Duplicate,
            Some(&last) if msg.previous_seq.is_none_or(|p| p <= last) => Intake::Take,
            Some(_) => Intake::Gap,
        };
        if verdict == Intake::Take {
            self.last.insert(producer, msg.seq);
        }
        verdict
    }

    /// Forgets a take that could not be queued for training (it is not
    /// acknowledged, so it comes again).
    pub fn undo(&mut self, producer: u64, previous_last: Option<u64>) {
        match previous_last {
            Some(p) => self.last.insert(producer, p),
            None => self.last.remove(&producer),
        };
    }

    /// The last message taken from `producer`: what to acknowledge.
    pub fn last(&self, producer: u64) -> Option<u64> {
        self.last.get(&producer).copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn msg(seq: u64, previous: Option<u64>) -> TrainingSamples {
        TrainingSamples { seq, previous_seq: previous, ..Default::default() }
    }

    #[test]
    fn takes_in_order_refuses_gaps_and_ignores_duplicates() {
        let mut i = SampleIntake::default();
        assert_eq!(i.offer(1, &msg(4, Some(2))), Intake::Take, "a new producer's chain starts anywhere");
        assert_eq!(i.offer(1, &msg(7, Some(6))), Intake::Gap, "6 never came");
        assert_eq!(i.last(1), Some(4));
        assert_eq!(i.offer(1, &msg(6, Some(4))), Intake::Take);
        assert_eq!(i.offer(1, &msg(7, Some(6))), Intake::Take);
        assert_eq!(i.offer(1, &msg(6, Some(4))), Intake::Duplicate);
        // After the outbox dropped messages, its chain restarts at what was acknowledged.
        assert_eq!(i.offer(1, &msg(20, Some(7))), Intake::Take);
        assert_eq!(i.offer(2, &msg(1, None)), Intake::Take, "producers are independent");
        i.undo(2, None);
        assert_eq!(i.last(2), None);
    }

    /// issue #17: a camera restarted under a running reid numbers its frames from 0
    /// again. Chained and acknowledged by frame number, its first learning frames
    /// were below what the trainer had acknowledged: the trainer took them for
    /// duplicates and reid dropped them as acknowledged, so they were lost silently.
    #[test]
    fn samples_after_a_camera_restart_are_new_to_the_trainer() {
        use rpf_reid::sample_outbox::SampleOutbox;
        use std::time::{Duration, Instant};
        let t0 = Instant::now();
        let mut o = SampleOutbox::new(8, Duration::from_secs(2));
        let mut trainer = SampleIntake::default();
        for frame in [400, 401, 402, /* the camera restarts */ 0, 1, 2] {
            o.push(TrainingSamples { frame_seq: frame, ..Default::default() });
            for m in o.due(t0, true) {
                assert_eq!(trainer.offer(7, &m), Intake::Take, "frame {} (seq {}) is new", m.frame_seq, m.seq);
                o.ack(trainer.last(7).unwrap(), t0);
            }
        }
        assert_eq!((trainer.last(7), o.unacknowledged()), (Some(6), 0), "all six taken and acknowledged");
    }
}
