//! From BlazePose landmarks to the paper's body parts and orientation.
//!
//! Rules (DESIGN.md §1, step 2):
//! - a landmark is *confident* when its visibility ≥ `min_visibility` and it
//!   lies inside the image and inside the person box (with a small slack);
//! - a part is visible when one of its landmarks is confident:
//!   head = nose, eyes, ears, mouth (0–10); torso = shoulders and hips (11, 12, 23, 24);
//!   legs = knees (25, 26); feet = ankles, heels, foot tips (27–32);
//! - part extents are fractions of the box height: head from the top to the
//!   shoulders, torso from the shoulders to the hips, legs from the hips to the
//!   ankles, feet from the ankles to the bottom; where landmarks are missing,
//!   body proportions stand in (head 0–0.18, torso 0.18–0.55, legs 0.5–0.9, feet 0.85–1);
//! - orientation from the shoulders' left/right order (the person's left
//!   shoulder, 11, appears right of the right one, 12, when they face the
//!   camera), the hips (23, 24) when the shoulders are not confident;
//!   when neither pair is confident or the pair is nearly edge-on, the face
//!   evidence below decides alone, and "unknown" remains only without a head.
//!   BlazePose reads a small, distant person seen from behind as facing the
//!   camera about half the time, never the reverse (measured on the labelled
//!   PETS09 crops), so a "front" reading must also show a face: skin-coloured
//!   pixels on at least `min_face_skin` of the head region the landmarks locate.
//!   Known limits (the labelled crops' misses): the RGB skin rule misses a
//!   dark-skinned face in this footage's light, and fair or brown hair and a
//!   neck pass as skin from behind.
//! - BlazePose also fits a whole body into a box cut off by the image's bottom
//!   edge (compressing the legs into it), so such a box is checked against the
//!   shape of a standing person: its visible share of the body is about
//!   (h/w) / `full_body_aspect` (the lowest h/w of whole persons in PETS09's
//!   ground truth is 1.9, its 1st percentile 2.0); the knees (at ~72 % of the
//!   body height) and ankles (~93 %) must lie within that share for the legs
//!   and feet to count as visible.

use rpf_proto::{BodyParts, Orientation, PartExtent};

use crate::detector::PersonBox;
use crate::image::RgbImage;
use crate::keypoints::Landmark;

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
    /// Shoulder (or hip) horizontal separation below this fraction of the box width is edge-on.
    pub min_separation: f32,
    /// Share of skin-coloured pixels in the head region that shows a face.
    pub min_face_skin: f32,
    /// h/w of a whole standing person, from below (boxes cut by the image's bottom edge).
    pub full_body_aspect: f32,
}

impl Default for PartRules {
    fn default() -> Self {
        PartRules { min_visibility: 0.5, box_slack: 0.1, min_separation: 0.08, min_face_skin: 0.2, full_body_aspect: 2.0 }
    }
}

/// Parts and orientation of one person.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartsEstimate {
    pub parts: BodyParts,
    pub orientation: Orientation,
    pub orientation_confidence: f32,
}

impl PartRules {
    fn confident(&self, l: &Landmark, b: &PersonBox, image: (u32, u32)) -> bool {
        let (w, h) = (b.x2 - b.x1, b.y2 - b.y1);
        let in_image = l.x >= 0.0 && l.y >= 0.0 && l.x < image.0 as f32 && l.y < image.1 as f32;
        let in_box = l.x >= b.x1 - self.box_slack * w
            && l.x <= b.x2 + self.box_slack * w
            && l.y >= b.y1 - self.box_slack * h
            && l.y <= b.y2 + self.box_slack * h;
        l.visibility >= self.min_visibility && in_image && in_box
    }

    pub fn estimate(&self, lm: &[Landmark], b: &PersonBox, img: &RgbImage) -> PartsEstimate {
        let ok: Vec<bool> = lm.iter().map(|l| self.confident(l, b, (img.width, img.height))).collect();
        let mut visible = [HEAD, TORSO, LEGS, FEET].map(|ids| ids.iter().any(|&i| ok.get(i).copied().unwrap_or(false)));
        if b.y2 >= img.height as f32 - 2.0 {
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
        let (mut orientation, mut orientation_confidence) = self.orientation(lm, &ok, b);
        if visible[0] {
            let skin = face_skin(lm, b, img);
            match orientation {
                Orientation::Front if skin < self.min_face_skin => {
                    orientation = Orientation::Back;
                    orientation_confidence *= 1.0 - skin / self.min_face_skin;
                }
                // Edge-on or hidden shoulders and hips: the face alone decides, with less confidence.
                Orientation::Unknown => {
                    let front = skin >= self.min_face_skin;
                    orientation = if front { Orientation::Front } else { Orientation::Back };
                    orientation_confidence = 0.5 * (skin - self.min_face_skin).abs() / self.min_face_skin.max(1e-6);
                    orientation_confidence = orientation_confidence.min(0.5);
                }
                _ => {}
            }
        }
        PartsEstimate { parts: BodyParts { visible, extents }, orientation, orientation_confidence }
    }

    fn orientation(&self, lm: &[Landmark], ok: &[bool], b: &PersonBox) -> (Orientation, f32) {
        let w = (b.x2 - b.x1).max(1.0);
        for (left, right) in [(11usize, 12usize), (23, 24)] {
            if !(ok.get(left).copied().unwrap_or(false) && ok.get(right).copied().unwrap_or(false)) {
                continue;
            }
            let dx = (lm[left].x - lm[right].x) / w;
            if dx.abs() < self.min_separation {
                continue;
            }
            let confidence = (dx.abs() / (2.0 * self.min_separation)).min(1.0) * lm[left].visibility.min(lm[right].visibility);
            return (if dx > 0.0 { Orientation::Front } else { Orientation::Back }, confidence);
        }
        (Orientation::Unknown, 0.0)
    }
}

/// Share of skin-coloured pixels (the classic RGB rule of Kovac et al. 2003)
/// in the head region: centred on the mean of the head landmarks, as tall as
/// 18 % of the box, 80 % as wide.
pub fn face_skin(lm: &[Landmark], b: &PersonBox, img: &RgbImage) -> f32 {
    let head = &lm[..HEAD.len().min(lm.len())];
    if head.is_empty() {
        return 0.0;
    }
    let hx = head.iter().map(|l| l.x).sum::<f32>() / head.len() as f32;
    let hy = head.iter().map(|l| l.y).sum::<f32>() / head.len() as f32;
    let r = (0.18 * (b.y2 - b.y1)).max(2.0) / 2.0;
    let (x0, x1) = ((hx - 0.8 * r).max(0.0) as u32, ((hx + 0.8 * r).min(img.width as f32)).max(0.0) as u32);
    let (y0, y1) = ((hy - r).max(0.0) as u32, ((hy + r).min(img.height as f32)).max(0.0) as u32);
    let (mut n, mut skin) = (0u32, 0u32);
    for y in y0..y1 {
        for x in x0..x1 {
            let i = ((y * img.width + x) * 3) as usize;
            let (r, g, b) = (img.data[i] as i32, img.data[i + 1] as i32, img.data[i + 2] as i32);
            let spread = r.max(g).max(b) - r.min(g).min(b);
            n += 1;
            skin += u32::from(r > 95 && g > 40 && b > 20 && spread > 15 && (r - g).abs() > 15 && r > g && r > b);
        }
    }
    if n == 0 { 0.0 } else { skin as f32 / n as f32 }
}

/// Body-proportion extents, for persons without keypoints.
pub fn default_extents() -> [PartExtent; 4] {
    PROPORTIONS.map(|(top, bottom)| PartExtent { top, bottom })
}
