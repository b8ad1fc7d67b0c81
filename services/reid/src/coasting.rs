//! Coasting: the target's box carried through a short gap in the tracker's
//! output (issue #14).
//!
//! When a detector misses the target for a few frames (a pose or a blur the
//! detector does not take), ByteTrack keeps the track as
//! lost and brings the same id back when the person is detected again; the
//! lifecycle takes the id back then. In between nobody says where the target
//! is, and a robot following it would stop for every such miss. Coasting
//! fills those frames with the target's last box moved at its last velocity,
//! for at most `max_frames` frames, marked as coasted on the wire
//! (`TargetState::coasted`), and only where the gap is the tracker's:
//!
//! - the target's id is missing from this frame's tracks (a track reid
//!   dropped — its score fell to δ_sw — is not coasted: the evidence says
//!   it is someone else);
//! - the predicted box lies inside the image: a box at the image's border
//!   is a person leaving the view;
//! - no other track covers the predicted box beyond the overlap guard (the
//!   share the lifecycle's learning guard uses, 0.2): there the target is
//!   hidden behind someone, not missed by the detector in plain view, and a
//!   box on top of another person is a claim nothing in the frame supports.
//!   Recordings labelled the OCLReID way mark a hidden target absent (the
//!   demo's labels do), where PETS09's ground truth keeps its box: README,
//!   "Coasting through a detector's miss", has both (`coast_hidden` lifts
//!   this condition);
//! - the gap follows the target's last output frame without a break, and
//!   ends at the first frame with an output (the old id back, or another
//!   track re-identified).
//!
//! Nothing is scored or learned from a coasted frame; the lifecycle does not
//! see it.

use rpf_proto::BBox;

use crate::track_evidence::covered_share;

/// A predicted box within this many pixels of the image's border is leaving the view.
const BORDER_PX: f32 = 1.0;

#[derive(Debug, Clone, Default)]
pub struct Coasting {
    max_frames: u32,
    /// A predicted box covered beyond this share by another track is hidden, not missed.
    overlap_guard: f32,
    last: Option<LastSeen>,
}

#[derive(Debug, Clone, Copy)]
struct LastSeen {
    id: u64,
    bbox: BBox,
    /// Pixels per frame of the box's top-left corner, from the last two output frames.
    velocity: (f32, f32),
    /// Frames coasted since `bbox` was output.
    coasted: u32,
}

impl Coasting {
    /// `max_frames` = 0: never coasts.
    pub fn new(max_frames: u32, overlap_guard: f32) -> Coasting {
        Coasting { max_frames, overlap_guard, last: None }
    }

    /// Called once per decided frame with its output (the target's track id
    /// and box, `None` when the lifecycle output nothing), this frame's tracks
    /// (id and box) and the image size. Returns the coasted box for a frame
    /// without output, or `None`.
    pub fn step(&mut self, output: Option<(u64, BBox)>, tracks: &[(u64, BBox)], (width, height): (u32, u32)) -> Option<(u64, BBox)> {
        if let Some((id, bbox)) = output {
            let velocity = match self.last {
                // Over the coasted frames too: the box moved this far in coasted + 1 frames.
                Some(l) if l.id == id => {
                    let n = (l.coasted + 1) as f32;
                    ((bbox.x - l.bbox.x) / n, (bbox.y - l.bbox.y) / n)
                }
                _ => (0.0, 0.0),
            };
            self.last = Some(LastSeen { id, bbox, velocity, coasted: 0 });
            return None;
        }
        let last = self.last.take()?;
        if last.coasted >= self.max_frames || tracks.iter().any(|(id, _)| *id == last.id) {
            return None;
        }
        let k = (last.coasted + 1) as f32;
        let b = BBox { x: last.bbox.x + last.velocity.0 * k, y: last.bbox.y + last.velocity.1 * k, ..last.bbox };
        let inside = b.x > BORDER_PX && b.y > BORDER_PX && b.x + b.w < width as f32 - BORDER_PX && b.y + b.h < height as f32 - BORDER_PX;
        let hidden = tracks.iter().any(|(_, t)| covered_share(&b, t) > self.overlap_guard);
        if !inside || hidden {
            return None;
        }
        self.last = Some(LastSeen { coasted: last.coasted + 1, ..last });
        Some((last.id, b))
    }

    /// Forgets the last output (reid's state was restored from a snapshot; a
    /// new target id needs no call: its first output starts from rest).
    pub fn clear(&mut self) {
        self.last = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const IMAGE: (u32, u32) = (768, 576);
    const NONE: &[(u64, BBox)] = &[];

    fn b(x: f32, y: f32) -> BBox {
        BBox { x, y, w: 40.0, h: 100.0 }
    }

    fn coasting(max_frames: u32) -> Coasting {
        Coasting::new(max_frames, 0.2)
    }

    #[test]
    fn a_lost_target_is_carried_at_its_last_velocity_for_at_most_max_frames() {
        let mut c = coasting(3);
        assert_eq!(c.step(Some((4, b(100.0, 200.0))), NONE, IMAGE), None);
        assert_eq!(c.step(Some((4, b(110.0, 202.0))), NONE, IMAGE), None);
        assert_eq!(c.step(None, NONE, IMAGE), Some((4, b(120.0, 204.0))));
        assert_eq!(c.step(None, NONE, IMAGE), Some((4, b(130.0, 206.0))));
        assert_eq!(c.step(None, NONE, IMAGE), Some((4, b(140.0, 208.0))));
        assert_eq!(c.step(None, NONE, IMAGE), None, "three frames at most");
        assert_eq!(c.step(None, NONE, IMAGE), None, "and not again until the target is output");
    }

    #[test]
    fn the_velocity_after_a_coast_spans_the_coasted_frames() {
        let mut c = coasting(5);
        c.step(Some((4, b(100.0, 200.0))), NONE, IMAGE);
        c.step(None, NONE, IMAGE);
        c.step(None, NONE, IMAGE);
        // Back after two coasted frames, 30 px further: 10 px per frame.
        c.step(Some((4, b(130.0, 200.0))), NONE, IMAGE);
        assert_eq!(c.step(None, NONE, IMAGE), Some((4, b(140.0, 200.0))));
    }

    #[test]
    fn a_target_reid_dropped_while_its_track_is_there_is_not_coasted() {
        let mut c = coasting(3);
        c.step(Some((4, b(100.0, 200.0))), &[(4, b(100.0, 200.0))], IMAGE);
        assert_eq!(c.step(None, &[(4, b(102.0, 200.0))], IMAGE), None);
    }

    #[test]
    fn a_target_hidden_behind_another_track_is_not_coasted_and_one_beside_it_is() {
        let mut c = coasting(3);
        c.step(Some((4, b(100.0, 200.0))), NONE, IMAGE);
        // Another person beside the last box: it covers none of it.
        assert_eq!(c.step(None, &[(7, b(160.0, 200.0))], IMAGE), Some((4, b(100.0, 200.0))));
        // Then in front of it, covering 30 of its 40 px.
        assert_eq!(c.step(None, &[(7, b(110.0, 200.0))], IMAGE), None);
    }

    #[test]
    fn a_target_at_the_image_border_is_leaving_and_is_not_coasted() {
        let mut c = coasting(3);
        c.step(Some((4, b(0.0, 200.0))), NONE, IMAGE);
        assert_eq!(c.step(None, NONE, IMAGE), None, "left edge");
        c.step(Some((4, b(700.0, 200.0))), NONE, IMAGE);
        c.step(Some((4, b(720.0, 200.0))), NONE, IMAGE);
        // 720 + 20 + 40 = 780 > 768: the prediction leaves the image.
        assert_eq!(c.step(None, NONE, IMAGE), None, "moving out on the right");
    }

    #[test]
    fn zero_max_frames_never_coasts() {
        let mut c = coasting(0);
        c.step(Some((4, b(100.0, 200.0))), NONE, IMAGE);
        assert_eq!(c.step(None, NONE, IMAGE), None);
    }

    #[test]
    fn another_target_starts_from_rest() {
        let mut c = coasting(3);
        c.step(Some((4, b(100.0, 200.0))), NONE, IMAGE);
        c.step(Some((9, b(300.0, 200.0))), NONE, IMAGE);
        assert_eq!(c.step(None, NONE, IMAGE), Some((9, b(300.0, 200.0))));
    }
}
