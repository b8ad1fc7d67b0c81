//! From BlazePose landmarks to the paper's body parts and orientation.
//!
//! Rules (docs/architecture.md §2, step 2):
//! - a landmark is *confident* when its visibility ≥ `min_visibility` and it
//!   lies inside the image and inside the person box (with a small slack);
//! - a part is visible when one of its landmarks is confident:
//!   head = nose, eyes, ears, mouth (0–10); torso = shoulders and hips (11, 12, 23, 24);
//!   legs = knees (25, 26); feet = ankles, heels, foot tips (27–32);
//! - part extents are fractions of the box height: head from the top to the
//!   shoulders, torso from the shoulders to the hips, legs from the hips to the
//!   ankles, feet from the ankles to the bottom; where landmarks are missing,
//!   body proportions stand in (head 0–0.18, torso 0.18–0.55, legs 0.5–0.9, feet 0.85–1);
//! - orientation from the pose alone ([`crate::orientation`]): no skin,
//!   hair or clothing cue;
//! - BlazePose also fits a whole body into a box cut off by the image's bottom
//!   edge (compressing the legs into it), so such a box is checked against the
//!   shape of a standing person: its visible share of the body is about
//!   (h/w) / `full_body_aspect` (the lowest h/w of whole persons in PETS09's
//!   ground truth is 1.9, its 1st percentile 2.0); the knees (at ~72 % of the
//!   body height) and ankles (~93 %) must lie within that share for the legs
//!   and feet to count as visible.

use rpf_proto::{BodyParts, Orientation, PartExtent};

use crate::detector::PersonBox;
use crate::keypoints::{Landmark, Pose};
use crate::orientation::{OrientationCues, OrientationRules};

const HEAD: &[usize] = &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10];
const TORSO: &[usize] = &[11, 12, 23, 24];
const LEGS: &[usize] = &[25, 26];
const FEET: &[usize] = &[27, 28, 29, 30, 31, 32];

/// Default body proportions (top, bottom) per part.
const PROPORTIONS: [(f32, f32); 4] = [(0.0, 0.18), (0.18, 0.55), (0.5, 0.9), (0.85, 1.0)];

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartRules {
    pub min_visibility: f32,
    /// Landmarks this far (fraction of box size) outside the box still count.
    pub box_slack: f32,
    /// Front or back from the landmarks.
    pub orientation: OrientationRules,
    /// h/w of a whole standing person, from below (boxes cut by the image's bottom edge).
    pub full_body_aspect: f32,
}

impl Default for PartRules {
    fn default() -> Self {
        PartRules { min_visibility: 0.5, box_slack: 0.1, orientation: OrientationRules::default(), full_body_aspect: 2.0 }
    }
}

/// Parts and orientation of one person.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartsEstimate {
    pub parts: BodyParts,
    pub orientation: Orientation,
    pub orientation_confidence: f32,
    /// What the orientation was decided from.
    pub cues: OrientationCues,
}

impl PartRules {
    fn confident(&self, l: &Landmark, b: &PersonBox, image: (u32, u32)) -> bool {
        let (w, h) = (b.x2 - b.x1, b.y2 - b.y1);
        let in_image = l.x >= 0.0 && l.y >= 0.0 && l.x < image.0 as f32 && l.y < image.1 as f32;
        let in_box =
            l.x >= b.x1 - self.box_slack * w && l.x <= b.x2 + self.box_slack * w && l.y >= b.y1 - self.box_slack * h && l.y <= b.y2 + self.box_slack * h;
        l.visibility >= self.min_visibility && in_image && in_box
    }

    /// Parts and orientation from a pose; `image` is the frame's (width, height).
    pub fn estimate(&self, pose: &Pose, b: &PersonBox, image: (u32, u32)) -> PartsEstimate {
        let lm = &pose.landmarks;
        let ok: Vec<bool> = lm.iter().map(|l| self.confident(l, b, image)).collect();
        let mut visible = [HEAD, TORSO, LEGS, FEET].map(|ids| ids.iter().any(|&i| ok.get(i).copied().unwrap_or(false)));
        if b.y2 >= image.1 as f32 - 2.0 {
            let share = (b.y2 - b.y1) / (b.x2 - b.x1).max(1.0) / self.full_body_aspect;
            visible[2] &= share >= 0.72;
            visible[3] &= share >= 0.93;
        }
        let h = (b.y2 - b.y1).max(1.0);
        let frac = |y: f32| ((y - b.y1) / h).clamp(0.0, 1.0);
        let mean_y = |ids: &[usize]| -> Option<f32> {
            let ys: Vec<f32> = ids.iter().filter(|&&i| ok.get(i).copied().unwrap_or(false)).map(|&i| lm[i].y).collect();
            (!ys.is_empty()).then(|| ys.iter().sum::<f32>() / ys.len() as f32)
        };
        let shoulders = mean_y(&[11, 12]).map(frac).unwrap_or(PROPORTIONS[0].1);
        let hips = mean_y(&[23, 24]).map(frac).unwrap_or(PROPORTIONS[1].1);
        let ankles = mean_y(&[27, 28]).map(frac).unwrap_or(PROPORTIONS[2].1);
        let bounds = [(0.0, shoulders), (shoulders, hips), (hips, ankles), (ankles.min(0.95), 1.0)];
        let mut extents = [PartExtent::default(); 4];
        for (k, (top, bottom)) in bounds.into_iter().enumerate() {
            // Keep every part at least 5 % of the height so it covers a feature-map row.
            let (top, bottom) = if bottom - top < 0.05 { PROPORTIONS[k] } else { (top, bottom) };
            extents[k] = PartExtent { top, bottom };
        }
        let cues = self.orientation.cues(lm, pose.world.as_deref(), &ok, b);
        let (orientation, orientation_confidence) = self.orientation.decide(&cues);
        PartsEstimate { parts: BodyParts { visible, extents }, orientation, orientation_confidence, cues }
    }
}

pub fn default_extents() -> [PartExtent; 4] {
    PROPORTIONS.map(|(top, bottom)| PartExtent { top, bottom })
}
