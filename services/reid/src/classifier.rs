//! The target classifier: one ridge regressor per part (Eq. 3), fit on the
//! short-term memory (target 1, others 0) for parts with at least
//! `min_positive_samples` positive samples. A track's confidence is the mean
//! score of its visible, fitted parts; 0.5 when it has none.
//!
//! λ is the paper's fixed value, or (`[reid] ridge_lambda_candidates`) chosen
//! for each part at each fit by leave-one-out on the memory itself
//! ([`Ridge::fit_choosing_lambda`]): how much to trust the samples
//! then follows how well they predict each other, in every recording alike,
//! instead of one value chosen on some recordings.

use rpf_proto::SampleLabel;

use crate::part_features::{PartFeatures, PARTS, WHOLE};
use crate::ridge::Ridge;
use crate::short_term_memory::{MemorySample, ShortTermMemory};

#[derive(Debug, Clone, Default)]
pub struct PartClassifiers {
    parts: Vec<Option<Ridge>>,
}

impl PartClassifiers {
    /// Fits every part that has enough positives in `memory`.
    pub fn fit(memory: &ShortTermMemory, lambda: f64, min_positive_samples: usize) -> PartClassifiers {
        Self::fit_on(memory, &[lambda], min_positive_samples, |s| Some(&s.features))
    }

    /// As [`Self::fit`], each part's λ the one of `candidates` with the smallest
    /// leave-one-out error on its samples (one candidate: that λ, as [`Self::fit`]).
    pub fn fit_choosing_lambda(memory: &ShortTermMemory, candidates: &[f64], min_positive_samples: usize) -> PartClassifiers {
        Self::fit_on(memory, candidates, min_positive_samples, |s| Some(&s.features))
    }

    /// As [`Self::fit`], on the features `features` picks from each sample
    /// (the pretrained anchor's, see [`crate::anchor`]); samples without them are left out.
    pub fn fit_on(
        memory: &ShortTermMemory,
        lambdas: &[f64],
        min_positive_samples: usize,
        features: impl Fn(&MemorySample) -> Option<&PartFeatures>,
    ) -> PartClassifiers {
        let parts = (0..PARTS)
            .map(|p| {
                let samples: Vec<(&[f32], f64)> = memory
                    .iter()
                    .filter_map(|s| features(s).map(|f| (s, f)))
                    .filter(|(_, f)| f.visible[p])
                    .map(|(s, f)| (f.features[p].as_slice(), if s.label == SampleLabel::Target { 1.0 } else { 0.0 }))
                    .collect();
                let positives = samples.iter().filter(|(_, y)| *y == 1.0).count();
                if positives < min_positive_samples {
                    return None;
                }
                let x: Vec<&[f32]> = samples.iter().map(|(f, _)| *f).collect();
                let y: Vec<f64> = samples.iter().map(|(_, y)| *y).collect();
                Ridge::fit_choosing_lambda(&x, &y, lambdas).ok().map(|(ridge, _)| ridge)
            })
            .collect();
        PartClassifiers { parts }
    }

    pub fn fitted(&self) -> usize {
        self.parts.iter().flatten().count()
    }

    /// Eq. 3: mean over the visible, fitted parts; 0.5 when there are none.
    pub fn confidence(&self, f: &PartFeatures) -> f32 {
        Self::mean(&self.part_scores(f))
    }

    /// Each part's score: `None` where the part is not visible or has no fit.
    pub fn part_scores(&self, f: &PartFeatures) -> [Option<f32>; PARTS] {
        let mut out = [None; PARTS];
        for (p, r) in self.parts.iter().enumerate() {
            if f.visible[p] {
                out[p] = r.as_ref().map(|r| r.predict(&f.features[p]) as f32);
            }
        }
        out
    }

    /// As [`Self::part_scores`], but a person none of whose visible parts has a
    /// fit (seen in a view the memory holds no target samples of) is scored by
    /// the other view's whole-body classifier on its whole-body feature, in
    /// that view's slot: whole-body appearance changes less between front and
    /// back than any part, and 0.5 says nothing at all.
    pub fn part_scores_across_views(&self, f: &PartFeatures) -> [Option<f32>; PARTS] {
        let mut out = self.part_scores(f);
        if out.iter().all(Option::is_none) {
            let own = if f.visible[5 + WHOLE] { 5 + WHOLE } else { WHOLE };
            let other = if own == WHOLE { 5 + WHOLE } else { WHOLE };
            if f.visible[own] {
                out[other] = self.parts.get(other).and_then(Option::as_ref).map(|r| r.predict(&f.features[own]) as f32);
            }
        }
        out
    }

    /// Eq. 3 from part scores: their mean, 0.5 when there are none.
    pub fn mean(parts: &[Option<f32>; PARTS]) -> f32 {
        let scores: Vec<f64> = parts.iter().flatten().map(|s| *s as f64).collect();
        if scores.is_empty() {
            0.5
        } else {
            (scores.iter().sum::<f64>() / scores.len() as f64) as f32
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::short_term_memory::MemorySample;
    use rpf_proto::{BodyParts, Orientation};

    fn features(dir: f32, visible: [bool; PARTS]) -> PartFeatures {
        let v = vec![dir, 1.0 - dir.abs(), 0.0];
        PartFeatures { features: vec![v; PARTS], visible }
    }

    fn sample(label: SampleLabel, f: PartFeatures) -> MemorySample {
        MemorySample { id: 0, patch: vec![], parts: BodyParts::default(), orientation: Orientation::Front, label, features: f, anchor: None, version: 0 }
    }

    #[test]
    fn parts_need_five_positives_and_unfitted_tracks_score_one_half() {
        let mut only_whole = [false; PARTS];
        only_whole[4] = true;
        let mut m = ShortTermMemory::new(64);
        for _ in 0..4 {
            m.push(sample(SampleLabel::Target, features(1.0, only_whole)));
            m.push(sample(SampleLabel::Other, features(0.0, only_whole)));
        }
        let c = PartClassifiers::fit(&m, 1.0, 5);
        assert_eq!(c.fitted(), 0);
        assert_eq!(c.confidence(&features(1.0, only_whole)), 0.5);
        m.push(sample(SampleLabel::Target, features(1.0, only_whole)));
        let c = PartClassifiers::fit(&m, 1.0, 5);
        assert_eq!(c.fitted(), 1);
        let target = c.confidence(&features(1.0, only_whole));
        let other = c.confidence(&features(0.0, only_whole));
        assert!(target > 0.5 && other < 0.5, "{target} {other}");
        // A track whose visible parts are all unfitted still scores 0.5.
        let mut head_only = [false; PARTS];
        head_only[0] = true;
        assert_eq!(c.confidence(&features(1.0, head_only)), 0.5);
    }

    #[test]
    fn a_view_without_target_samples_is_scored_by_the_other_views_whole_body_classifier() {
        let mut whole_back = [false; PARTS];
        whole_back[5 + WHOLE] = true;
        let mut whole_front = [false; PARTS];
        whole_front[WHOLE] = true;
        let mut m = ShortTermMemory::new(64);
        for _ in 0..6 {
            m.push(sample(SampleLabel::Target, features(1.0, whole_back)));
            m.push(sample(SampleLabel::Other, features(0.0, whole_back)));
        }
        let c = PartClassifiers::fit(&m, 1.0, 5);
        // Seen from the front: no front classifier is fitted.
        let front_target = features(1.0, whole_front);
        assert!(c.part_scores(&front_target).iter().all(Option::is_none));
        assert_eq!(c.confidence(&front_target), 0.5);
        let across = c.part_scores_across_views(&front_target);
        let s = across[5 + WHOLE].expect("the back whole-body classifier scores it");
        assert!(s > 0.5, "{s}");
        let other = PartClassifiers::mean(&c.part_scores_across_views(&features(0.0, whole_front)));
        assert!(other < 0.5, "{other}");
        // Nothing fitted at all: still nothing.
        assert!(PartClassifiers::default().part_scores_across_views(&front_target).iter().all(Option::is_none));
    }

    #[test]
    fn a_chosen_lambda_fits_each_part_as_the_fixed_one_would() {
        let mut whole = [false; PARTS];
        whole[WHOLE] = true;
        let mut m = ShortTermMemory::new(64);
        for i in 0..8 {
            let jitter = 0.05 * (i % 3) as f32;
            m.push(sample(SampleLabel::Target, features(1.0 - jitter, whole)));
            m.push(sample(SampleLabel::Other, features(jitter - 0.2, whole)));
        }
        let probe = features(0.8, whole);
        // One candidate is the fixed λ, to the bit.
        let one = PartClassifiers::fit_choosing_lambda(&m, &[0.3], 5);
        assert_eq!(one.confidence(&probe), PartClassifiers::fit(&m, 0.3, 5).confidence(&probe));
        // Several: the fit is that of whichever λ leave-one-out chose, one of the candidates.
        let chosen = PartClassifiers::fit_choosing_lambda(&m, &[0.01, 10.0], 5).confidence(&probe);
        let fixed = [0.01, 10.0].map(|l| PartClassifiers::fit(&m, l, 5).confidence(&probe));
        assert!(fixed.contains(&chosen), "{chosen} not one of {fixed:?}");
        // Well-separated classes predict each other best with little regularisation.
        assert_eq!(chosen, fixed[0]);
    }
}
