//! Person boxes from a MOTChallenge detection file instead of the detector, so
//! ReID methods can be compared on identical detections (the shared PETS09
//! `det.txt`, or one written by `rpf detect`). Frames are 1-based in the file
//! and 0-based (the camera's `seq`) here.

use std::collections::BTreeMap;
use std::path::Path;

use crate::detector::PersonBox;

/// Boxes per 0-based frame.
#[derive(Debug, Clone, Default)]
pub struct DetectionFile {
    frames: BTreeMap<u64, Vec<PersonBox>>,
}

impl DetectionFile {
    pub fn load(path: &Path) -> Result<DetectionFile, rpf_motchallenge::MotError> {
        let mut frames: BTreeMap<u64, Vec<PersonBox>> = BTreeMap::new();
        for r in rpf_motchallenge::read_mot_file(path)? {
            let b = PersonBox { x1: r.x as f32, y1: r.y as f32, x2: (r.x + r.w) as f32, y2: (r.y + r.h) as f32, score: r.score as f32 };
            frames.entry((r.frame as u64).saturating_sub(1)).or_default().push(b);
        }
        Ok(DetectionFile { frames })
    }

    /// The boxes of a 0-based frame (none when the file lists none).
    pub fn boxes(&self, frame: u64) -> &[PersonBox] {
        self.frames.get(&frame).map_or(&[], Vec::as_slice)
    }

    /// The last frame that has a box.
    pub fn last_frame(&self) -> Option<u64> {
        self.frames.keys().next_back().copied()
    }
}
