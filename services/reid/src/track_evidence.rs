//! Evidence that Algorithm 1 throws away, kept for the `rpf` rule
//! ([`crate::lifecycle::Rule::Rpf`]):
//!
//! - [`TrackEvidence`]: a track's recent scores. A returning target's score
//!   wavers around δ_reid (pose, blur, partial occlusion); requiring ζ_reid
//!   *consecutive* frames above it resets on every dip, so the mean of the
//!   last ζ_reid scores is judged instead.
//! - [`overlap_by_others`]: how much of the target's box other tracks cover;
//!   an overlapped crop mixes two people, and is not learned from.
//! - [`clean_occluders`]: which of the tracks covering the target stand in
//!   front of it. Their crops are their own (the occluded person is behind
//!   them), so they are clean negatives even when the target's crop is not.
//! - [`nearer_cover`]: the nearer track covering a track; the covered track's
//!   crop shows that person more than itself (`[reid] skip_occluded_scores`).
//! - [`ScoreCalibration`]: how high non-targets score with this recording's
//!   classifier (optional; see its doc for what it measured).

use std::collections::{HashMap, VecDeque};

use rpf_proto::BBox;

use crate::lifecycle::Observation;

/// The last `window` scores of each track.
#[derive(Debug, Clone, Default)]
pub struct TrackEvidence {
    window: usize,
    scores: HashMap<u64, VecDeque<f32>>,
}

impl TrackEvidence {
    pub fn new(window: usize) -> Self {
        TrackEvidence { window: window.max(1), scores: HashMap::new() }
    }

    pub fn push(&mut self, id: u64, score: f32) {
        let q = self.scores.entry(id).or_default();
        q.push_back(score);
        while q.len() > self.window {
            q.pop_front();
        }
    }

    /// Mean of the track's recent scores (`None` before its first).
    pub fn mean(&self, id: u64) -> Option<f32> {
        let q = self.scores.get(&id).filter(|q| !q.is_empty())?;
        Some(q.iter().sum::<f32>() / q.len() as f32)
    }

    /// Lowest of the track's recent scores (`None` before its first): above
    /// δ_reid over a full window is the paper's ζ_reid consecutive frames.
    pub fn min(&self, id: u64) -> Option<f32> {
        let q = self.scores.get(&id).filter(|q| !q.is_empty())?;
        q.iter().copied().reduce(f32::min)
    }

    /// Lowest of the track's last `k` scores, `None` while it has fewer.
    pub fn min_of_last(&self, id: u64, k: usize) -> Option<f32> {
        let q = self.scores.get(&id).filter(|q| q.len() >= k && k > 0)?;
        q.iter().rev().take(k).copied().reduce(f32::min)
    }

    /// Scores held for the track (at most the window).
    pub fn len(&self, id: u64) -> usize {
        self.scores.get(&id).map_or(0, |q| q.len())
    }

    /// The tracks with evidence.
    pub fn ids(&self) -> impl Iterator<Item = u64> + '_ {
        self.scores.keys().copied()
    }

    /// Keeps only the tracks `keep` says yes to (the tracker's present ones).
    pub fn retain(&mut self, keep: impl Fn(u64) -> bool) {
        self.scores.retain(|id, _| keep(*id));
    }

    pub fn clear(&mut self) {
        self.scores.clear();
    }
}

/// Out-of-sample scores of the target and of people known not to be the
/// target: the tracks of learning frames, scored before that frame's refit.
/// The others' high quantile says how high a non-target scores with *this*
/// recording's classifier, so re-identification can ask for that instead of a
/// fixed δ_reid that means something else for every memory, λ and extractor.
/// It is trusted only while the classifier separates the two (the others'
/// high quantile below the target's low one); otherwise δ_reid stands.
#[derive(Debug, Clone, Default)]
pub struct ScoreCalibration {
    others: VecDeque<f32>,
    target: VecDeque<f32>,
}

/// Scores kept (about 30 learning frames of a crowd).
const CALIBRATION_WINDOW: usize = 256;
/// Fewer scores than this: not calibrated yet.
const CALIBRATION_MIN: usize = 32;

impl ScoreCalibration {
    pub fn push_other(&mut self, score: f32) {
        push_bounded(&mut self.others, score, CALIBRATION_WINDOW);
    }

    pub fn push_target(&mut self, score: f32) {
        push_bounded(&mut self.target, score, CALIBRATION_WINDOW / 4);
    }

    /// The `q` quantile of the others' scores, once there are enough.
    pub fn others_quantile(&self, q: f32) -> Option<f32> {
        quantile(&self.others, q, CALIBRATION_MIN)
    }

    /// The `q` quantile of the target's scores, once there are enough.
    pub fn target_quantile(&self, q: f32) -> Option<f32> {
        quantile(&self.target, q, CALIBRATION_MIN / 4)
    }

    /// The others' `q` quantile, if it lies below the target's `1 − q` quantile (the classifier separates them).
    pub fn separating_threshold(&self, q: f32) -> Option<f32> {
        let (o, t) = (self.others_quantile(q)?, self.target_quantile(1.0 - q)?);
        (o < t).then_some(o)
    }

    pub fn clear(&mut self) {
        self.others.clear();
        self.target.clear();
    }
}

fn push_bounded(q: &mut VecDeque<f32>, v: f32, cap: usize) {
    q.push_back(v);
    while q.len() > cap {
        q.pop_front();
    }
}

fn quantile(q: &VecDeque<f32>, p: f32, min: usize) -> Option<f32> {
    if q.len() < min.max(1) {
        return None;
    }
    let mut v: Vec<f32> = q.iter().copied().collect();
    v.sort_by(f32::total_cmp);
    Some(v[((v.len() - 1) as f32 * p).round() as usize])
}

/// Share of `target`'s box area covered by each other track's box (0 when disjoint).
pub fn overlap_by_others(target: &Observation, obs: &[Observation]) -> Vec<(u64, f32)> {
    obs.iter().filter(|o| o.id != target.id).map(|o| (o.id, covered_share(&target.bbox, &o.bbox))).collect()
}

/// Share of `of`'s area that `by` covers (0 for an empty box).
pub fn covered_share(of: &BBox, by: &BBox) -> f32 {
    let area = of.w * of.h;
    if area > 0.0 {
        intersection(of, by) / area
    } else {
        0.0
    }
}

/// The tracks that cover `target` beyond `guard` and stand in front of it,
/// with no track in front of *them* covering them beyond `guard`: people on
/// one floor seen from above their feet, so the lower a box's bottom edge in
/// the image, the nearer the person (a box cut by the image's bottom edge is
/// nearest). Their crops show themselves, not the target behind them.
pub fn clean_occluders(target: &Observation, obs: &[Observation], guard: f32) -> Vec<u64> {
    overlap_by_others(target, obs)
        .into_iter()
        .filter(|(_, share)| *share > guard)
        .filter_map(|(id, _)| obs.iter().find(|o| o.id == id))
        .filter(|o| bottom(o) > bottom(target) && nearer_cover(o, obs, guard).is_none())
        .map(|o| o.id)
        .collect()
}

/// The nearer track (bottom edge lower, as in [`clean_occluders`]) covering
/// `o` most, if it covers more than `guard` of it: `o`'s crop then shows
/// that person in front more than `o` itself. Returns (its id, the share).
pub fn nearer_cover(o: &Observation, obs: &[Observation], guard: f32) -> Option<(u64, f32)> {
    obs.iter()
        .filter(|n| n.id != o.id && bottom(n) > bottom(o))
        .map(|n| (n.id, covered_share(&o.bbox, &n.bbox)))
        .filter(|&(_, share)| share > guard)
        .max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0)))
}

/// The image row of a box's bottom edge: the lower, the nearer the person.
fn bottom(o: &Observation) -> f32 {
    o.bbox.y + o.bbox.h
}

fn intersection(a: &BBox, b: &BBox) -> f32 {
    let w = (a.x + a.w).min(b.x + b.w) - a.x.max(b.x);
    let h = (a.y + a.h).min(b.y + b.h) - a.y.max(b.y);
    w.max(0.0) * h.max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn evidence_is_the_mean_of_the_last_window_scores() {
        let mut e = TrackEvidence::new(3);
        assert_eq!(e.mean(1), None);
        for s in [0.0, 0.9, 0.6, 0.9] {
            e.push(1, s);
        }
        assert_eq!(e.len(1), 3);
        assert!((e.mean(1).unwrap() - 0.8).abs() < 1e-6);
        e.retain(|id| id != 1);
        assert_eq!(e.len(1), 0);
    }

    #[test]
    fn calibration_needs_enough_scores_then_gives_their_quantile() {
        let mut c = ScoreCalibration::default();
        for i in 0..31 {
            c.push_other(i as f32 / 100.0);
        }
        assert_eq!(c.others_quantile(0.95), None);
        c.push_other(0.31);
        // 0.00 … 0.31: the 95 % quantile is the 30th of 32 (index round(31 × 0.95) = 29).
        assert_eq!(c.others_quantile(0.95), Some(0.29));
        for _ in 0..CALIBRATION_WINDOW {
            c.push_other(0.9);
        }
        assert_eq!(c.others_quantile(0.0), Some(0.9), "old scores leave the window");
        // Trusted only while the target scores above the others.
        for _ in 0..8 {
            c.push_target(0.8);
        }
        assert_eq!(c.separating_threshold(0.95), None, "others at 0.9, target at 0.8: not separated");
        for _ in 0..CALIBRATION_WINDOW {
            c.push_other(0.1);
        }
        assert_eq!(c.separating_threshold(0.95), Some(0.1));
    }

    #[test]
    fn clean_occluders_are_the_covering_tracks_in_front_that_nobody_covers() {
        let o = |id, x, y, h| Observation { id, score: 0.0, bbox: BBox { x, y, w: 10.0, h }, anchor: None, witness: None, view_samples: None, lock_on: None };
        // The target's feet at 20. Track 2 covers half of it with its feet at 25 (nearer): clean.
        // Track 3 covers it as much but stands behind (feet at 15): its crop shows the target.
        let target = o(1, 0.0, 0.0, 20.0);
        assert_eq!(clean_occluders(&target, &[target, o(2, 5.0, 5.0, 20.0), o(3, 5.0, -5.0, 20.0)], 0.2), vec![2]);
        // Below the guard: not an occluder at all.
        assert!(clean_occluders(&target, &[target, o(2, 9.0, 5.0, 20.0)], 0.2).is_empty());
        // Track 4, nearer still, covers track 2: track 2's crop is mixed too.
        assert!(clean_occluders(&target, &[target, o(2, 5.0, 5.0, 20.0), o(4, 7.0, 10.0, 20.0)], 0.2).iter().all(|id| *id != 2));
    }

    #[test]
    fn a_track_is_behind_the_nearer_track_that_covers_it_most() {
        let o = |id, x, y, h| Observation { id, score: 0.0, bbox: BBox { x, y, w: 10.0, h }, anchor: None, witness: None, view_samples: None, lock_on: None };
        // Track 1's feet at 20: track 2 (feet at 25) covers 0.375 of it, track 3 (feet at 28) 0.24.
        let (t1, t2, t3) = (o(1, 0.0, 0.0, 20.0), o(2, 5.0, 5.0, 20.0), o(3, -6.0, 8.0, 20.0));
        let obs = [t1, t2, t3];
        let (by, share) = nearer_cover(&t1, &obs, 0.2).expect("covered by nearer tracks");
        assert_eq!(by, 2);
        assert!((share - 0.375).abs() < 1e-6, "{share}");
        // Track 2 is behind track 3 but not covered by it; track 3 is nearest of all.
        assert_eq!(nearer_cover(&t2, &obs, 0.2), None);
        assert_eq!(nearer_cover(&t3, &obs, 0.2), None);
        // At or below the guard nobody is behind anybody.
        assert_eq!(nearer_cover(&t1, &obs, 0.5), None);
    }

    #[test]
    fn overlap_is_the_share_of_the_target_box_covered() {
        let o =
            |id, x| Observation { id, score: 0.0, bbox: BBox { x, y: 0.0, w: 10.0, h: 20.0 }, anchor: None, witness: None, view_samples: None, lock_on: None };
        let v = overlap_by_others(&o(1, 0.0), &[o(1, 0.0), o(2, 5.0), o(3, 40.0)]);
        assert_eq!(v, vec![(2, 0.5), (3, 0.0)]);
    }
}
