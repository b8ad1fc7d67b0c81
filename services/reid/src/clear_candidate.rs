//! A candidate that is clearly the target needs fewer frames (`rpf` rule,
//! `[reid] clear_candidate_frames`).
//!
//! Re-identification waits ζ_reid frames so that a score high by chance for a
//! frame or two (a crop that mixes two people, a blur) does not take the
//! target. A returning target usually scores far above δ_reid from its first
//! frame while nobody else in view could be it, and then the wait is only
//! frames without output, one wait per return (README, "A candidate that is
//! clearly the target"). Such a candidate is taken after `frames` frames
//! instead of ζ_reid, when
//!
//! - each of its last `frames` scores is above halfway between δ_reid and a
//!   certain score ((1 + δ_reid) / 2), and
//! - no other track in the frame scores above δ_sw: the bar below which the
//!   tracked target itself is dropped as "not the target", so every other
//!   person is one the classifier has ruled out.
//!
//! Nothing here is fitted: both bars are the lifecycle's own thresholds, and
//! `frames` (2) asks for more than the one frame a mixed crop lasts. A
//! candidate that fails either condition waits the ζ_reid frames as before.
//! The rule only shortens the wait: it is asked while the candidate has fewer
//! than ζ_reid scores (a track judged over a full window is judged by its
//! evidence), so `frames` ≥ ζ_reid changes nothing.

use crate::lifecycle::Observation;
use crate::track_evidence::TrackEvidence;

/// What the score of a clear candidate must exceed in each of its frames.
pub fn clear_score(delta_reid: f32) -> f32 {
    (1.0 + delta_reid) / 2.0
}

/// Whether `id` is a clear candidate this frame: its last `frames` scores in
/// `evidence` (this frame's included) all above [`clear_score`], and no other
/// track in `obs` above `delta_sw`. `frames` = 0 switches the rule off.
pub fn is_clear(evidence: &TrackEvidence, obs: &[Observation], id: u64, frames: usize, delta_reid: f32, delta_sw: f32) -> bool {
    if frames == 0 {
        return false;
    }
    let above = evidence.min_of_last(id, frames).is_some_and(|m| m > clear_score(delta_reid));
    above && obs.iter().filter(|o| o.id != id).all(|o| o.score <= delta_sw)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rpf_proto::BBox;

    fn at(id: u64, score: f32) -> Observation {
        Observation { id, score, bbox: BBox { x: 10.0 * id as f32, y: 0.0, w: 5.0, h: 10.0 }, anchor: None, witness: None, view_samples: None, lock_on: None }
    }

    #[test]
    fn two_frames_far_above_delta_reid_with_nobody_else_above_delta_sw_are_clear() {
        let mut e = TrackEvidence::new(5);
        let obs = [at(1, 0.93), at(2, 0.02)];
        e.push(1, 0.93);
        // One frame is not enough, whatever the score.
        assert!(!is_clear(&e, &obs, 1, 2, 0.7, 0.35));
        e.push(1, 0.94);
        assert!(is_clear(&e, &obs, 1, 2, 0.7, 0.35));
        // Off.
        assert!(!is_clear(&e, &obs, 1, 0, 0.7, 0.35));
        // A rival above δ_sw: not clear.
        assert!(!is_clear(&e, &[at(1, 0.94), at(2, 0.40)], 1, 2, 0.7, 0.35));
    }

    #[test]
    fn a_score_above_delta_reid_but_not_halfway_to_certain_is_not_clear() {
        let mut e = TrackEvidence::new(5);
        // Above δ_reid (0.7) but not above (1 + 0.7) / 2 = 0.85: such a candidate waits ζ_reid frames.
        for s in [0.75, 0.80] {
            e.push(1, s);
        }
        assert!(!is_clear(&e, &[at(1, 0.80)], 1, 2, 0.7, 0.35));
        e.push(1, 0.92);
        assert!(!is_clear(&e, &[at(1, 0.92)], 1, 2, 0.7, 0.35), "0.80 is among its last two");
        e.push(1, 0.92);
        assert!(is_clear(&e, &[at(1, 0.92)], 1, 2, 0.7, 0.35));
    }
}
