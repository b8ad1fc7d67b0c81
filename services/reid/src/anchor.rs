//! The pretrained extractor as an anchor against self-reinforcing drift.
//!
//! The online-trained extractor and the classifiers fit on its features learn
//! from whatever the lifecycle labels "target". After a tracker id switch that
//! the classifier does not catch, they learn the wrong person, and from then on
//! vouch for him: the unseen recording of issue #14 (OCL followed a switched id
//! for 114 frames, the fixed extractor did not), and the demo's frame 88.
//!
//! The anchor is evidence the learning cannot bend: a second set of part
//! classifiers, fit on the same memory samples (same labels) but on the
//! *pretrained* extractor's features, which never change. A tracking frame is
//! learned only when the anchor agrees that the target is the target: it scores
//! the target above δ_sw and above every other track in view. The comparison is
//! relative (no threshold of its own beyond the lifecycle's δ_sw), so it means
//! the same on every recording. The anchor decides nothing else: outputs and
//! re-identification stay with the learned extractor, which is what the online
//! learning is for.
//!
//! A target alone in view cannot be compared with anyone, so the anchor's
//! relative test says nothing there. With `[reid] anchor_contradiction`, an id
//! the anchor has once found less like the target than another track in view
//! stays unlearned while it is alone, until the anchor prefers it over someone
//! again or re-identification confirms it: the realtime demo runs learned the
//! look-alike, alone, right after the anchor had named the real target (README,
//! "The anchor's contradiction kept").

use crate::classifier::PartClassifiers;
use crate::part_features::PartFeatures;
use crate::short_term_memory::ShortTermMemory;

/// The anchor's classifiers (`[reid] pretrained_anchor`).
#[derive(Debug, Clone, Default)]
pub struct Anchor {
    classifiers: PartClassifiers,
    /// Ids the anchor found less like the target than another track in view,
    /// and has not preferred over anyone since.
    contradicted: std::collections::BTreeSet<u64>,
}

/// What the anchor says about a frame the lifecycle would learn from.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// It agrees (or has no fit yet, so it cannot disagree).
    Agrees,
    /// It does not: why, for the decision's reason.
    Disagrees(String),
}

impl Anchor {
    /// Refits on the memory's anchor features (samples without them are left out).
    pub fn refit(&mut self, memory: &ShortTermMemory, lambda: f64, min_positive_samples: usize) {
        self.classifiers = PartClassifiers::fit_on(memory, &[lambda], min_positive_samples, |s| s.anchor.as_ref());
    }

    /// Whether any part classifier is fit (before that it can neither agree nor disagree).
    pub fn fitted(&self) -> bool {
        self.classifiers.fitted() > 0
    }

    /// Every track's anchor confidence (across views, as the rpf rule scores).
    pub fn scores(&self, features: &[PartFeatures]) -> Vec<f32> {
        features.iter().map(|f| PartClassifiers::mean(&self.classifiers.part_scores_across_views(f))).collect()
    }

    /// Whether the anchor agrees that track `target` (an index into `ids` and
    /// `features`) is the target: above `delta_sw` and above every other track.
    pub fn verdict(&self, ids: &[u64], features: &[PartFeatures], target: usize, delta_sw: f32) -> Verdict {
        if !self.fitted() {
            return Verdict::Agrees;
        }
        Self::verdict_on_scores(ids, &self.scores(features), target, delta_sw)
    }

    /// [`Self::verdict_on_scores`], remembering contradictions: a target that
    /// another track outscores is marked, a target that outscores a track in
    /// view is cleared, and a marked target alone in view is refused.
    pub fn judge(&mut self, ids: &[u64], scores: &[f32], target: usize, delta_sw: f32) -> Verdict {
        let id = ids[target];
        let verdict = Self::verdict_on_scores(ids, scores, target, delta_sw);
        let rivals = scores.len() > 1;
        if Self::best_rival(scores, target).is_some_and(|(_, s)| s > scores[target]) {
            self.contradicted.insert(id);
        } else if rivals && verdict == Verdict::Agrees {
            self.contradicted.remove(&id);
        }
        match verdict {
            Verdict::Agrees if !rivals && self.contradicted.contains(&id) => {
                Verdict::Disagrees("the pretrained anchor preferred another track over it and nobody is in view to compare it with".into())
            }
            v => v,
        }
    }

    /// The ids it holds contradicted (for the snapshot).
    pub fn contradicted(&self) -> Vec<u64> {
        self.contradicted.iter().copied().collect()
    }

    /// Restores what [`Self::contradicted`] returned.
    pub fn restore_contradicted(&mut self, ids: &[u64]) {
        self.contradicted = ids.iter().copied().collect();
    }

    /// Re-identification confirmed `id` as the target: an earlier contradiction no longer holds.
    pub fn confirmed(&mut self, id: u64) {
        self.contradicted.remove(&id);
    }

    /// The highest-scoring track other than `target`, and its score.
    fn best_rival(scores: &[f32], target: usize) -> Option<(usize, f32)> {
        scores.iter().copied().enumerate().filter(|(i, _)| *i != target).max_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// [`Self::verdict`] on the scores [`Self::scores`] gave (a fitted anchor's).
    pub fn verdict_on_scores(ids: &[u64], scores: &[f32], target: usize, delta_sw: f32) -> Verdict {
        let own = scores[target];
        if own <= delta_sw {
            return Verdict::Disagrees(format!("the pretrained anchor scores it {own:.2} ≤ δ_sw"));
        }
        match Self::best_rival(scores, target) {
            Some((i, s)) if s > own => Verdict::Disagrees(format!("the pretrained anchor prefers track {} ({s:.2} > {own:.2})", ids[i])),
            _ => Verdict::Agrees,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::part_features::PARTS;
    use crate::short_term_memory::MemorySample;
    use rpf_proto::{BodyParts, Orientation, SampleLabel};

    const DIM: usize = 8;

    fn features(x: f32) -> PartFeatures {
        let mut f = PartFeatures { features: vec![vec![0.0; DIM]; PARTS], visible: [false; PARTS] };
        for p in 0..5 {
            f.features[p][0] = x;
            f.features[p][1] = 1.0 - x;
            f.visible[p] = true;
        }
        f
    }

    fn memory(target: f32, other: f32) -> ShortTermMemory {
        let mut m = ShortTermMemory::new(64);
        for i in 0..20u64 {
            let (label, x) = if i % 2 == 0 { (SampleLabel::Target, target) } else { (SampleLabel::Other, other) };
            m.push(MemorySample {
                id: i,
                patch: vec![],
                parts: BodyParts::default(),
                orientation: Orientation::Front,
                label,
                // The learned features say nothing (every sample alike); the anchor's tell them apart.
                features: features(0.5),
                anchor: Some(features(x)),
                version: 3,
            });
        }
        m
    }

    #[test]
    fn the_anchor_refuses_a_frame_where_another_track_looks_more_like_the_target() {
        let mut a = Anchor::default();
        a.refit(&memory(1.0, 0.0), 0.1, 5);
        // Track 7 is labelled the target but looks like the others; track 8 looks like the target.
        match a.verdict(&[7, 8], &[features(0.1), features(0.95)], 0, 0.35) {
            Verdict::Disagrees(r) => assert!(r.contains("≤ δ_sw") || r.contains("track 8"), "{r}"),
            Verdict::Agrees => panic!("the anchor should disagree"),
        }
        // Labelled right: it agrees.
        assert_eq!(a.verdict(&[7, 8], &[features(0.95), features(0.1)], 0, 0.35), Verdict::Agrees);
        // A rival above δ_sw but below the target: agrees.
        assert_eq!(a.verdict(&[7, 8], &[features(0.95), features(0.6)], 0, 0.35), Verdict::Agrees);
    }

    #[test]
    fn an_id_the_anchor_contradicted_is_not_learned_alone_until_it_wins_a_comparison_or_is_confirmed() {
        let mut a = Anchor::default();
        // Alone and never contradicted: learned.
        assert_eq!(a.judge(&[4], &[0.6], 0, 0.35), Verdict::Agrees);
        // Track 3 looks more like the target than id 4: refused, and remembered.
        assert!(matches!(a.judge(&[4, 3], &[0.5, 0.6], 0, 0.35), Verdict::Disagrees(r) if r.contains("track 3")));
        // Track 3 leaves; id 4 alone is still refused.
        assert!(matches!(a.judge(&[4], &[0.6], 0, 0.35), Verdict::Disagrees(r) if r.contains("nobody is in view")));
        // Another id alone is not affected.
        assert_eq!(a.judge(&[9], &[0.6], 0, 0.35), Verdict::Agrees);
        // Id 4 outscores someone in view: cleared, learned alone again.
        assert_eq!(a.judge(&[4, 5], &[0.6, 0.4], 0, 0.35), Verdict::Agrees);
        assert_eq!(a.judge(&[4], &[0.6], 0, 0.35), Verdict::Agrees);
        // Contradicted again, then confirmed by re-identification: cleared.
        assert!(matches!(a.judge(&[4, 3], &[0.5, 0.6], 0, 0.35), Verdict::Disagrees(_)));
        a.confirmed(4);
        assert_eq!(a.judge(&[4], &[0.6], 0, 0.35), Verdict::Agrees);
        // Refitting keeps what the anchor remembers.
        assert!(matches!(a.judge(&[4, 3], &[0.5, 0.6], 0, 0.35), Verdict::Disagrees(_)));
        a.refit(&memory(1.0, 0.0), 0.1, 5);
        assert!(matches!(a.judge(&[4], &[0.6], 0, 0.35), Verdict::Disagrees(_)));
    }

    #[test]
    fn an_anchor_without_a_fit_never_blocks_learning() {
        let a = Anchor::default();
        assert_eq!(a.verdict(&[1, 2], &[features(0.0), features(1.0)], 0, 0.35), Verdict::Agrees);
        let mut m = memory(1.0, 0.0);
        for s in m.iter_mut() {
            s.anchor = None;
        }
        let mut a = Anchor::default();
        a.refit(&m, 0.1, 5);
        assert_eq!(a.verdict(&[1, 2], &[features(0.0), features(1.0)], 0, 0.35), Verdict::Agrees);
    }
}
