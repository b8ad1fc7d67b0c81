//! Choosing the initial target: given boxes at given frames (the track with
//! the best IoU ≥ 0.5 in the first of those frames that has one; several
//! frames, because the tracker may not have confirmed the person yet in the
//! first), a given track id, or — for the demo and live use — the
//! person nearest the image centre once they have been tracked for a few frames.

use rpf_proto::{BBox, Track};

/// Lock-on IoU: a box picks a track only if they overlap at least this much.
pub const LOCK_ON_IOU: f32 = 0.5;

/// The id of the candidate box best overlapping `target`, if that IoU is at
/// least [`LOCK_ON_IOU`] (the one rule for locking a labelled box onto a track,
/// in the service, the lock-step evaluation and the tracker-only baseline).
pub fn best_overlap<'a>(candidates: impl IntoIterator<Item = (u64, &'a BBox)>, target: &BBox) -> Option<u64> {
    candidates.into_iter().map(|(id, b)| (b.iou(target), id)).filter(|(v, _)| *v >= LOCK_ON_IOU).max_by(|a, b| a.0.total_cmp(&b.0)).map(|(_, id)| id)
}

#[derive(Debug, Clone, PartialEq)]
pub enum InitialTarget {
    TrackId(u64),
    /// (frame seq, box) pairs, e.g. the labelled target in its first frames.
    BoxesAt(Vec<(u64, BBox)>),
    NearestCentre {
        min_age: u32,
    },
}

impl InitialTarget {
    /// The target's track id in this frame, if the rule picks one now.
    pub fn choose(&self, frame_seq: u64, tracks: &[Track], image: (u32, u32)) -> Option<u64> {
        match self {
            InitialTarget::TrackId(id) => tracks.iter().any(|t| t.id == *id).then_some(*id),
            InitialTarget::BoxesAt(boxes) => {
                boxes.iter().filter(|(f, _)| *f == frame_seq).find_map(|(_, bbox)| best_overlap(tracks.iter().map(|t| (t.id, &t.bbox)), bbox))
            }
            InitialTarget::NearestCentre { min_age } => {
                let (cx, cy) = (image.0 as f32 / 2.0, image.1 as f32 / 2.0);
                tracks
                    .iter()
                    .filter(|t| t.age >= *min_age)
                    .map(|t| {
                        let (x, y) = t.bbox.center();
                        ((x - cx).powi(2) + (y - cy).powi(2), t.id)
                    })
                    .min_by(|a, b| a.0.total_cmp(&b.0))
                    .map(|(_, id)| id)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track(id: u64, x: f32, age: u32) -> Track {
        Track { id, bbox: BBox { x, y: 100.0, w: 40.0, h: 100.0 }, age, ..Default::default() }
    }

    #[test]
    fn each_rule_picks_its_track() {
        let tracks = [track(1, 10.0, 5), track(2, 300.0, 1), track(3, 250.0, 5)];
        assert_eq!(InitialTarget::TrackId(3).choose(0, &tracks, (640, 360)), Some(3));
        assert_eq!(InitialTarget::TrackId(9).choose(0, &tracks, (640, 360)), None);
        let b = InitialTarget::BoxesAt(vec![(4, BBox { x: 12.0, y: 100.0, w: 40.0, h: 100.0 }), (5, BBox { x: 252.0, y: 100.0, w: 40.0, h: 100.0 })]);
        assert_eq!(b.choose(3, &tracks, (640, 360)), None);
        assert_eq!(b.choose(4, &tracks, (640, 360)), Some(1));
        assert_eq!(b.choose(5, &tracks, (640, 360)), Some(3));
        let far = InitialTarget::BoxesAt(vec![(4, BBox { x: 500.0, y: 0.0, w: 10.0, h: 10.0 })]);
        assert_eq!(far.choose(4, &tracks, (640, 360)), None);
        // Track 2 is nearest the centre (320) but too young.
        assert_eq!(InitialTarget::NearestCentre { min_age: 3 }.choose(0, &tracks, (640, 360)), Some(3));
    }
}
