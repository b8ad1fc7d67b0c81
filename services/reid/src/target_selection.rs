//! Choosing the initial target: a given box at a given frame (the track with
//! the best IoU ≥ 0.5), a given track id, or — for the demo and live use — the
//! person nearest the image centre once they have been tracked for a few frames.

use rpf_proto::{BBox, Track};

#[derive(Debug, Clone, PartialEq)]
pub enum InitialTarget {
    TrackId(u64),
    BoxAt { frame_seq: u64, bbox: BBox },
    NearestCentre { min_age: u32 },
}

impl InitialTarget {
    /// The target's track id in this frame, if the rule picks one now.
    pub fn choose(&self, frame_seq: u64, tracks: &[Track], image: (u32, u32)) -> Option<u64> {
        match self {
            InitialTarget::TrackId(id) => tracks.iter().any(|t| t.id == *id).then_some(*id),
            InitialTarget::BoxAt { frame_seq: f, bbox } => (*f == frame_seq)
                .then(|| {
                    tracks
                        .iter()
                        .map(|t| (t.bbox.iou(bbox), t.id))
                        .filter(|(v, _)| *v >= 0.5)
                        .max_by(|a, b| a.0.total_cmp(&b.0))
                        .map(|(_, id)| id)
                })
                .flatten(),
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
        let b = InitialTarget::BoxAt { frame_seq: 4, bbox: BBox { x: 12.0, y: 100.0, w: 40.0, h: 100.0 } };
        assert_eq!(b.choose(3, &tracks, (640, 360)), None);
        assert_eq!(b.choose(4, &tracks, (640, 360)), Some(1));
        let far = InitialTarget::BoxAt { frame_seq: 4, bbox: BBox { x: 500.0, y: 0.0, w: 10.0, h: 10.0 } };
        assert_eq!(far.choose(4, &tracks, (640, 360)), None);
        // Track 2 is nearest the centre (320) but too young.
        assert_eq!(InitialTarget::NearestCentre { min_age: 3 }.choose(0, &tracks, (640, 360)), Some(3));
    }
}
