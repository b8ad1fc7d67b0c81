//! Front or back from the pose alone, per detection.
//!
//! No cue here depends on how a person looks (skin, hair, clothes): a rule
//! that reads some people's orientation worse because of their skin is not
//! acceptable, whatever its mean accuracy. Two cues, each signed (+ front,
//! − back) with a confidence in [0, 1]:
//! - **shoulder order**: facing the camera, the person's left shoulder (11)
//!   appears right of the right one (12); the hips (23, 24) stand in when the
//!   shoulders are not confident. Nearly edge-on pairs say nothing;
//! - **face depth** (world landmarks, the `_world` models): facing the camera,
//!   the nose is nearer to it than the ears are (world z grows away from the camera).
//!
//! The detection's orientation is the mean of the cues present; where they
//! disagree the mean is small and the answer is [`Orientation::Unknown`].
//! The tracker smooths it over a track's frames and adds the track's motion
//! (`rpf_tracker::track_orientation`).
//!
//! Measured on the labelled PETS09 crops (README, "Orientation"): BlazePose
//! full reads them far better than lite (lite confuses small persons seen from
//! behind with faces), so full is the default model.

use rpf_proto::Orientation;

use crate::detector::PersonBox;
use crate::keypoints::Landmark;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrientationRules {
    /// Shoulder (or hip) horizontal separation below this fraction of the box width is edge-on.
    pub min_separation: f32,
    /// Nose-before-ears depth (metres) that counts as fully confident.
    pub face_depth: f32,
    /// Below this combined confidence the orientation is unknown.
    pub min_confidence: f32,
}

impl Default for OrientationRules {
    fn default() -> Self {
        OrientationRules { min_separation: 0.08, face_depth: 0.05, min_confidence: 0.2 }
    }
}

/// The cues of one detection, signed (+ front) and scaled by confidence; `None` where a cue has no evidence.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OrientationCues {
    pub shoulder_order: Option<f32>,
    pub face_depth: Option<f32>,
}

impl OrientationCues {
    /// The mean of the cues present, in [−1, 1] (0 without any).
    pub fn combined(&self) -> f32 {
        let v: Vec<f32> = [self.shoulder_order, self.face_depth].into_iter().flatten().collect();
        if v.is_empty() {
            0.0
        } else {
            v.iter().sum::<f32>() / v.len() as f32
        }
    }
}

impl OrientationRules {
    /// The cues; `ok[i]` says landmark `i` is confident (visible, inside image and box).
    pub fn cues(&self, lm: &[Landmark], world: Option<&[[f32; 3]]>, ok: &[bool], b: &PersonBox) -> OrientationCues {
        let ok = |i: usize| ok.get(i).copied().unwrap_or(false);
        let w = (b.x2 - b.x1).max(1.0);
        let mut shoulder_order = None;
        for (left, right) in [(11usize, 12usize), (23, 24)] {
            if !(ok(left) && ok(right)) {
                continue;
            }
            let dx = (lm[left].x - lm[right].x) / w;
            if dx.abs() < self.min_separation {
                continue;
            }
            let confidence = (dx.abs() / (2.0 * self.min_separation)).min(1.0) * lm[left].visibility.min(lm[right].visibility);
            shoulder_order = Some(dx.signum() * confidence);
            break;
        }
        let face_depth = world.filter(|w| w.len() > 8 && lm.len() > 8).map(|w| {
            let depth = w[0][2] - (w[7][2] + w[8][2]) / 2.0;
            // Nearer (smaller z) than the ears: front. The nose's visibility says how much to trust it.
            -depth.signum() * (depth.abs() / self.face_depth).min(1.0) * lm[0].visibility
        });
        OrientationCues { shoulder_order, face_depth }
    }

    /// Orientation and its confidence from the cues.
    pub fn decide(&self, cues: &OrientationCues) -> (Orientation, f32) {
        let s = cues.combined();
        if s.abs() < self.min_confidence {
            (Orientation::Unknown, s.abs())
        } else if s > 0.0 {
            (Orientation::Front, s.abs().min(1.0))
        } else {
            (Orientation::Back, s.abs().min(1.0))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lm(x: f32, vis: f32) -> Landmark {
        Landmark { x, y: 0.0, visibility: vis, presence: 1.0 }
    }

    #[test]
    fn cues_that_disagree_leave_the_orientation_unknown() {
        let r = OrientationRules::default();
        let b = PersonBox { x1: 0.0, y1: 0.0, x2: 100.0, y2: 200.0, score: 1.0 };
        let mut pts = vec![lm(50.0, 0.9); 33];
        pts[11] = lm(70.0, 0.9); // left shoulder right of the right one: front
        pts[12] = lm(30.0, 0.9);
        let ok = vec![true; 33];
        let mut world = vec![[0.0f32; 3]; 33];
        world[0][2] = -0.1; // nose nearer than the ears: front
        let c = r.cues(&pts, Some(&world), &ok, &b);
        assert_eq!(r.decide(&c).0, Orientation::Front);
        world[0][2] = 0.1; // nose behind the ears: back, against the shoulders
        let c = r.cues(&pts, Some(&world), &ok, &b);
        assert_eq!(r.decide(&c).0, Orientation::Unknown, "{c:?}");
        // Without world landmarks the shoulders decide alone.
        let c = r.cues(&pts, None, &ok, &b);
        assert_eq!((c.face_depth, r.decide(&c).0), (None, Orientation::Front));
        // Edge-on shoulders and no world landmarks: nothing to go on.
        pts[11] = lm(52.0, 0.9);
        pts[12] = lm(48.0, 0.9);
        let c = r.cues(&pts, None, &ok, &b);
        assert_eq!(r.decide(&c), (Orientation::Unknown, 0.0));
    }
}
