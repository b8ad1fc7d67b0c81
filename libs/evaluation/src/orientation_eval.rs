//! Orientation in sequences: the hand-labelled crops of a MOTChallenge
//! sequence (`tests/data/pets09_crop_labels.csv`, crop `<id>/<frame>.jpg`)
//! looked up where they were cut from, and compared with what the pipeline
//! says at that frame:
//! - the **track**'s orientation (pose, motion and time: `rpf_tracker::track_orientation`),
//!   which is what reid files samples under;
//! - the matched **detection**'s (the pose of that frame alone).
//!
//! A label counts for both only where a track covers the person (IoU ≥ 0.5
//! with the ground-truth box); the others are reported as not tracked.

use std::collections::BTreeMap;
use std::path::Path;

use rpf_proto::{BBox, Orientation, Tracks};

/// One labelled crop.
#[derive(Debug, Clone, PartialEq)]
pub struct OrientationLabel {
    pub crop: String,
    pub person: u64,
    /// 0-based frame.
    pub frame: u64,
    pub orientation: Orientation,
    /// The label file's set (1: first, 2: "second set", 3: "third set").
    pub set: u8,
}

#[derive(Debug, thiserror::Error)]
pub enum OrientationEvalError {
    #[error("{path}")]
    File {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}:{line}: {reason}")]
    Line { path: String, line: usize, reason: String },
}

/// The front/back labels of a crop label file (side views and other rows are skipped).
pub fn read_labels(path: &Path) -> Result<Vec<OrientationLabel>, OrientationEvalError> {
    let text = std::fs::read_to_string(path).map_err(|source| OrientationEvalError::File { path: path.display().to_string(), source })?;
    let mut set = 1;
    let mut out = Vec::new();
    for (i, l) in text.lines().enumerate() {
        if l.starts_with("# second set") {
            set = 2;
        } else if l.starts_with("# third set") {
            set = 3;
        }
        if l.starts_with('#') || l.starts_with("crop,") || l.trim().is_empty() {
            continue;
        }
        let err = |reason: String| OrientationEvalError::Line { path: path.display().to_string(), line: i + 1, reason };
        let f: Vec<&str> = l.split(',').collect();
        let orientation = match f.get(1).copied() {
            Some("front") => Orientation::Front,
            Some("back") => Orientation::Back,
            Some(_) => continue,
            None => return Err(err("expected crop,orientation,…".into())),
        };
        let (person, frame) = f[0]
            .trim_end_matches(".jpg")
            .split_once('/')
            .and_then(|(p, fr)| Some((p.parse::<u64>().ok()?, fr.parse::<u64>().ok()?)))
            .ok_or_else(|| err(format!("crop {:?} is not <id>/<frame>.jpg", f[0])))?;
        if frame == 0 {
            return Err(err(format!("crop {:?}: frames are 1-based", f[0])));
        }
        out.push(OrientationLabel { crop: f[0].to_string(), person, frame: frame - 1, orientation, set });
    }
    Ok(out)
}

/// What the pipeline said at one labelled crop.
#[derive(Debug, Clone, PartialEq)]
pub struct OrientationReading {
    pub label: OrientationLabel,
    /// `None`: no track covered the person.
    pub track: Option<Orientation>,
    pub detection: Option<Orientation>,
}

/// Looks up each label in its frame's tracks; `gt` gives the person's box per (person, 0-based frame).
pub fn readings_of_frame(labels: &[OrientationLabel], frame: u64, tracks: &Tracks, gt: &BTreeMap<(u64, u64), BBox>) -> Vec<OrientationReading> {
    labels
        .iter()
        .filter(|l| l.frame == frame)
        .map(|l| {
            let matched = gt.get(&(l.person, frame)).and_then(|g| {
                tracks.tracks.iter().map(|t| (t, t.bbox.iou(g))).filter(|(_, iou)| *iou >= 0.5).max_by(|a, b| a.1.total_cmp(&b.1)).map(|(t, _)| t)
            });
            OrientationReading { label: l.clone(), track: matched.map(|t| t.orientation), detection: matched.map(|t| t.detection.orientation) }
        })
        .collect()
}

/// Right / labelled, over the readings with a track, for the track's and the detection's orientation.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OrientationScore {
    pub tracked: usize,
    pub untracked: usize,
    pub track_right: usize,
    pub detection_right: usize,
    /// Track orientation unknown (counted wrong).
    pub track_unknown: usize,
}

impl OrientationScore {
    pub fn of<'a>(readings: impl IntoIterator<Item = &'a OrientationReading>) -> OrientationScore {
        let mut s = OrientationScore::default();
        for r in readings {
            match (r.track, r.detection) {
                (Some(t), Some(d)) => {
                    s.tracked += 1;
                    s.track_right += usize::from(t == r.label.orientation);
                    s.detection_right += usize::from(d == r.label.orientation);
                    s.track_unknown += usize::from(t == Orientation::Unknown);
                }
                _ => s.untracked += 1,
            }
        }
        s
    }

    pub fn track_accuracy(&self) -> f64 {
        self.track_right as f64 / self.tracked.max(1) as f64
    }

    pub fn detection_accuracy(&self) -> f64 {
        self.detection_right as f64 / self.tracked.max(1) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_name_the_crop_file_and_line_when_malformed() {
        let dir = std::env::temp_dir().join(format!("rpf-orientation-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("labels.csv");
        std::fs::write(
            &p,
            "crop,orientation,head,torso,legs,feet\n017/000211.jpg,front,1,1,1,1\n003/000676.jpg,side,1,1,1,1\n# second set\n012/000046.jpg,back,-,-,-,-\n",
        )
        .unwrap();
        let l = read_labels(&p).unwrap();
        assert_eq!(l.len(), 2, "side views are not front/back labels");
        assert_eq!((l[0].person, l[0].frame, l[0].orientation, l[0].set), (17, 210, Orientation::Front, 1));
        assert_eq!((l[1].set, l[1].orientation), (2, Orientation::Back));
        std::fs::write(&p, "crop,orientation\nnot-a-crop,front\n").unwrap();
        let e = read_labels(&p).unwrap_err().to_string();
        assert!(e.contains("labels.csv:2") && e.contains("not-a-crop"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
