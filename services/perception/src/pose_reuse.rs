//! Pose reuse across frames (issue #19: keypoints only where they tell something new).
//!
//! BlazePose is the largest per-person cost of perception (≈ 10 ms a person
//! here, against ≈ 25 ms for the whole frame's detection), and a person's pose
//! changes little from one frame to the next at 7–10 fps. A box that overlaps a
//! box of the previous frame by at least `min_iou` takes that box's pose,
//! moved and scaled with the box, instead of a new BlazePose run; a pose is
//! passed on like this for at most `max_frames` frames after it was computed,
//! so every person's pose is fresh at least every `max_frames + 1` frames.
//!
//! What the pose is used for tolerates that: part extents are fractions of the
//! box, visibility changes with occlusion (which moves boxes, and so breaks the
//! overlap), and orientation is smoothed per track in the tracker anyway.
//! Each box takes at most one previous pose and each previous pose serves at
//! most one box (boxes in the detector's order, each the best free overlap), so
//! two people who meet do not share one.

use crate::detector::PersonBox;
use crate::keypoints::{Landmark, Pose};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReuseRules {
    /// A computed pose is passed on for at most this many following frames (0: never).
    pub max_frames: u32,
    /// Overlap (IoU) with a previous frame's box needed to take its pose.
    pub min_iou: f32,
}

#[derive(Debug, Clone)]
struct Held {
    b: PersonBox,
    pose: Pose,
    /// Frames since the pose was computed (0: computed on this box's frame).
    age: u32,
}

/// The previous frame's poses, and the ones being collected for the current frame.
#[derive(Debug, Clone)]
pub struct PoseReuse {
    pub rules: ReuseRules,
    previous: Vec<Held>,
    taken: Vec<bool>,
    current: Vec<Held>,
}

/// A pose moved with its box: the same point of the person, in the new box's pixels.
pub fn moved(pose: &Pose, from: &PersonBox, to: &PersonBox) -> Pose {
    let sx = (to.x2 - to.x1) / (from.x2 - from.x1).max(1e-3);
    let sy = (to.y2 - to.y1) / (from.y2 - from.y1).max(1e-3);
    let landmarks = pose.landmarks.iter().map(|l| Landmark { x: to.x1 + (l.x - from.x1) * sx, y: to.y1 + (l.y - from.y1) * sy, ..*l }).collect();
    Pose { landmarks, world: pose.world.clone(), present: pose.present }
}

impl PoseReuse {
    pub fn new(rules: ReuseRules) -> Self {
        PoseReuse { rules, previous: Vec::new(), taken: Vec::new(), current: Vec::new() }
    }

    /// Starts a frame: what the last frame kept becomes what this one may reuse.
    pub fn next_frame(&mut self) {
        self.previous = std::mem::take(&mut self.current);
        self.taken = vec![false; self.previous.len()];
    }

    /// Drops everything (a new sequence, or a frame was skipped).
    pub fn clear(&mut self) {
        self.previous.clear();
        self.taken.clear();
        self.current.clear();
    }

    /// The pose for `b` from the previous frame, if one overlaps enough and is young enough:
    /// of the previous boxes not yet taken, the one with the highest overlap.
    pub fn take(&mut self, b: &PersonBox) -> Option<Pose> {
        if self.rules.max_frames == 0 {
            return None;
        }
        let (i, _) = self
            .previous
            .iter()
            .enumerate()
            .filter(|(i, h)| !self.taken[*i] && h.age < self.rules.max_frames)
            .map(|(i, h)| (i, h.b.iou(b)))
            .filter(|(_, iou)| *iou >= self.rules.min_iou)
            .max_by(|a, c| a.1.total_cmp(&c.1))?;
        self.taken[i] = true;
        let held = &self.previous[i];
        let pose = moved(&held.pose, &held.b, b);
        self.current.push(Held { b: *b, pose: pose.clone(), age: held.age + 1 });
        Some(pose)
    }

    /// Records a pose computed on this frame for `b`.
    pub fn computed(&mut self, b: &PersonBox, pose: &Pose) {
        if self.rules.max_frames > 0 {
            self.current.push(Held { b: *b, pose: pose.clone(), age: 0 });
        }
    }

    /// Frames since this frame's pose for `b` was computed, if it has one.
    #[cfg(test)]
    fn age_of(&self, b: &PersonBox) -> Option<u32> {
        self.current.iter().find(|h| h.b == *b).map(|h| h.age)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bx(x1: f32, y1: f32, x2: f32, y2: f32) -> PersonBox {
        PersonBox { x1, y1, x2, y2, score: 0.9 }
    }

    fn pose_at(points: &[(f32, f32)]) -> Pose {
        Pose { landmarks: points.iter().map(|&(x, y)| Landmark { x, y, visibility: 0.9, presence: 0.9 }).collect(), world: None, present: 1.0 }
    }

    #[test]
    fn a_pose_moves_and_scales_with_its_box() {
        let p = pose_at(&[(10.0, 20.0), (20.0, 120.0)]);
        let m = moved(&p, &bx(10.0, 20.0, 30.0, 120.0), &bx(15.0, 30.0, 55.0, 230.0));
        assert_eq!((m.landmarks[0].x, m.landmarks[0].y), (15.0, 30.0));
        assert_eq!((m.landmarks[1].x, m.landmarks[1].y), (35.0, 230.0));
        assert_eq!(m.landmarks[1].visibility, 0.9);
    }

    #[test]
    fn reuse_is_bounded_in_age_and_one_to_one() {
        let mut r = PoseReuse::new(ReuseRules { max_frames: 2, min_iou: 0.7 });
        let a = bx(0.0, 0.0, 40.0, 100.0);
        r.next_frame();
        assert!(r.take(&a).is_none(), "nothing to reuse on the first frame");
        r.computed(&a, &pose_at(&[(20.0, 10.0)]));
        // Frames 1 and 2 reuse it, frame 3 must compute again.
        for age in 1..=2 {
            r.next_frame();
            assert!(r.take(&a).is_some());
            assert_eq!(r.age_of(&a), Some(age));
            // A second box on the same spot gets nothing: the pose is taken.
            assert!(r.take(&bx(1.0, 0.0, 41.0, 100.0)).is_none());
        }
        r.next_frame();
        assert!(r.take(&a).is_none(), "a pose is passed on for at most max_frames frames");
        // A box that moved too far computes again.
        r.computed(&a, &pose_at(&[(20.0, 10.0)]));
        r.next_frame();
        assert!(r.take(&bx(20.0, 0.0, 60.0, 100.0)).is_none());
        // Off: never.
        let mut off = PoseReuse::new(ReuseRules { max_frames: 0, min_iou: 0.7 });
        off.computed(&a, &pose_at(&[(20.0, 10.0)]));
        off.next_frame();
        assert!(off.take(&a).is_none());
    }
}
