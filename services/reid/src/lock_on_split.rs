//! A chosen box that held two people (`[reid] lock_on_split`, rpf's rule).
//!
//! The detector gives one box to two people walking close together, one
//! behind the other. When the target is chosen on such a box, initial training
//! learns both, and when the two part the tracker keeps the id on one of them,
//! not necessarily the one the user chose: PETS09 task 3 locks on track 30,
//! whose box covers the target and the woman behind him; seven frames later a
//! new track 31 is born inside it on the target, track 30 stays on the woman,
//! and every method followed her (0.139 success, 0.749 wrong target).
//!
//! While the classifier is in initial training, the chosen box vouches for the
//! target, so a track that appears overlapping the target's box beyond
//! `overlap_guard` means the box may have held two people. Which of the two was
//! chosen is decided by appearance once they are apart: each one's whole-body
//! feature (the pretrained extractor's, which the learning cannot bend) against
//! the one of the chosen box, the first sample; over ζ_reid frames in which
//! neither is covered by another track, the more similar is the target. Until
//! then the id is kept and nothing is learned (the crops mix the two). A person
//! merely walking past is decided the same way, and the target's own crop is
//! the one most like its chosen box, so it keeps its id.
//! On task 3 the chosen box's feature is 0.83-0.88 like the target's crops
//! once apart, 0.72-0.77 like the woman's (pretrained OSNet, frames 539-552).

use crate::lifecycle::Observation;
use crate::track_evidence::overlap_by_others;

/// A pending decision between the target's id and a track that appeared on its box.
#[derive(Debug, Clone, PartialEq)]
pub struct LockOnSplit {
    /// The target's id when the newcomer appeared.
    pub target: u64,
    pub newcomer: u64,
    /// Frames since the newcomer appeared.
    pub frames: u32,
    /// Sums of the target's and the newcomer's similarities to the chosen box over
    /// the frames where neither was covered, and how many such frames.
    sums: (f32, f32),
    apart: usize,
}

/// What one frame of a pending split decided.
#[derive(Debug, Clone, PartialEq)]
pub enum SplitOutcome {
    /// Not decided yet: the id is kept, nothing learned.
    Pending(String),
    /// The target is this id (the reason says why).
    Decided(u64, String),
}

impl LockOnSplit {
    /// A split, if a track not in the previous frame (`before`) covers the
    /// target's box beyond `guard` in `obs` (the most covering one).
    pub fn detect(obs: &[Observation], target: u64, before: &[u64], guard: f32) -> Option<LockOnSplit> {
        let t = obs.iter().find(|o| o.id == target)?;
        let (newcomer, _) =
            overlap_by_others(t, obs).into_iter().filter(|(id, share)| *share > guard && !before.contains(id)).max_by(|a, b| a.1.total_cmp(&b.1))?;
        Some(LockOnSplit::new(target, newcomer))
    }

    pub fn new(target: u64, newcomer: u64) -> LockOnSplit {
        LockOnSplit { target, newcomer, frames: 0, sums: (0.0, 0.0), apart: 0 }
    }

    /// One frame: the two ids' similarities where both are present, neither is
    /// covered beyond `guard` by anyone, and both have one; decided once each
    /// has `needed` of them, when one of the two is gone, or after `patience`
    /// frames (then the id is kept).
    pub fn step(&mut self, obs: &[Observation], guard: f32, needed: usize, patience: u32) -> SplitOutcome {
        self.frames += 1;
        let (a, b) = (self.target, self.newcomer);
        let find = |id: u64| obs.iter().find(|o| o.id == id);
        match (find(a), find(b)) {
            (Some(_), None) => return SplitOutcome::Decided(a, format!("track {b} gone: target id {a} kept")),
            (None, Some(_)) => return SplitOutcome::Decided(b, format!("target id {a} gone: track {b}, on its box, continues it")),
            (None, None) => return SplitOutcome::Decided(a, format!("target id {a} and track {b} both gone")),
            (Some(ta), Some(tb)) => {
                let clear = |o: &Observation| overlap_by_others(o, obs).iter().all(|(_, s)| *s <= guard);
                if let (true, true, Some(sa), Some(sb)) = (clear(ta), clear(tb), ta.lock_on, tb.lock_on) {
                    self.sums = (self.sums.0 + sa, self.sums.1 + sb);
                    self.apart += 1;
                }
            }
        }
        let n = self.apart;
        if n >= needed.max(1) {
            let (ma, mb) = (self.sums.0 / n as f32, self.sums.1 / n as f32);
            let (winner, why) = if mb > ma { (b, "is the target") } else { (a, "keeps the target") };
            SplitOutcome::Decided(winner, format!("like the chosen box over {n} frames apart: track {a} {ma:.2}, track {b} {mb:.2}: track {winner} {why}"))
        } else if self.frames >= patience {
            SplitOutcome::Decided(a, format!("not apart long enough in {} frames ({n} frames seen): target id {a} kept", self.frames))
        } else {
            SplitOutcome::Pending(format!(
                "track {b} appeared on the target's box: which one was chosen is judged once apart ({n} of {needed} frames); not learned"
            ))
        }
    }
}

#[cfg(test)]
mod tests {
    use rpf_proto::BBox;

    use super::*;

    /// Boxes and pretrained similarities of PETS09 task 3 (rpf's detector), frames 534-543.
    fn obs(id: u64, [x, y, w, h]: [f32; 4], lock_on: f32) -> Observation {
        Observation { id, score: 0.5, bbox: BBox { x, y, w, h }, anchor: None, witness: None, view_samples: None, lock_on: Some(lock_on) }
    }

    #[test]
    fn the_track_born_on_the_chosen_box_is_the_target_once_apart_if_it_is_more_like_it() {
        let before = [27, 28, 29, 30, 23];
        let at_535 = [obs(30, [306.0, 386.0, 71.0, 145.0], 0.85), obs(31, [283.0, 390.0, 54.0, 144.0], 0.83), obs(27, [195.0, 170.0, 28.0, 74.0], 0.5)];
        let mut split = LockOnSplit::detect(&at_535, 30, &before, 0.2).expect("track 31 covers 0.43 of track 30's box");
        assert_eq!(split.newcomer, 31);
        assert!(LockOnSplit::detect(&at_535, 30, &[27, 28, 29, 30, 31], 0.2).is_none(), "a track seen before is not a split");
        assert!(matches!(split.step(&at_535, 0.2, 5, 50), SplitOutcome::Pending(_)), "overlapping: not judged");
        // Apart from frame 539 (track 31 covers 0.15 of 30): the chosen box is more like 31.
        let apart =
            [(284.0, 238.0, 0.74, 0.90), (277.0, 230.0, 0.76, 0.88), (271.0, 225.0, 0.76, 0.88), (266.0, 216.0, 0.75, 0.82), (263.0, 210.0, 0.72, 0.82)];
        let mut last = None;
        for (i, &(x30, x31, s30, s31)) in apart.iter().enumerate() {
            let frame = [obs(30, [x30, 379.0, 65.0, 143.0], s30), obs(31, [x31, 382.0, 56.0, 147.0], s31)];
            last = Some(split.step(&frame, 0.2, 5, 50));
            if i < 4 {
                assert!(matches!(last, Some(SplitOutcome::Pending(_))), "{last:?}");
            }
        }
        let Some(SplitOutcome::Decided(31, why)) = last else { panic!("{last:?}") };
        assert!(why.contains("track 31 is the target"), "{why}");
    }

    #[test]
    fn the_target_keeps_its_id_when_more_like_the_chosen_box_gone_partners_and_patience() {
        let apart = |s30: f32, s31: f32| [obs(30, [0.0, 0.0, 50.0, 100.0], s30), obs(31, [200.0, 0.0, 50.0, 100.0], s31)];
        let fresh = || LockOnSplit::new(30, 31);
        let mut split = fresh();
        assert!(matches!(split.step(&apart(0.9, 0.7), 0.2, 2, 50), SplitOutcome::Pending(_)));
        let SplitOutcome::Decided(30, why) = split.step(&apart(0.9, 0.7), 0.2, 2, 50) else { panic!() };
        assert!(why.contains("track 30 keeps the target"), "{why}");
        // One of the two gone decides at once.
        assert!(matches!(fresh().step(&[obs(31, [0.0, 0.0, 50.0, 100.0], 0.5)], 0.2, 5, 50), SplitOutcome::Decided(31, _)));
        assert!(matches!(fresh().step(&[obs(30, [0.0, 0.0, 50.0, 100.0], 0.5)], 0.2, 5, 50), SplitOutcome::Decided(30, _)));
        // Never apart: the id is kept after `patience` frames.
        let together = [obs(30, [0.0, 0.0, 50.0, 100.0], 0.9), obs(31, [10.0, 0.0, 50.0, 100.0], 0.5)];
        let mut split = fresh();
        assert!(matches!(split.step(&together, 0.2, 5, 2), SplitOutcome::Pending(_)));
        let SplitOutcome::Decided(30, why) = split.step(&together, 0.2, 5, 2) else { panic!() };
        assert!(why.contains("not apart long enough"), "{why}");
    }
}
