//! The tracker service: multi-object tracking of the detected persons.
//!
//! - [`bytetrack`]: ByteTrack, faithful to the reference implementation;
//! - [`sort`]: SORT; [`ocsort`]: OC-SORT (the paper compares all three);
//! - [`kalman`]: their Kalman filters; [`geometry`]: boxes and IoU;
//! - [`service`]: `Detections` in, `Tracks` out, over zenoh.

pub mod bytetrack;
pub mod geometry;
pub mod kalman;
pub mod ocsort;
pub mod service;
pub mod sort;

use serde::{Deserialize, Serialize};

pub use bytetrack::{ByteTrack, ByteTrackParams};
pub use ocsort::{OcSort, OcSortParams};
pub use sort::{Sort, SortParams};

/// One detection given to a tracker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// `[x, y, w, h]`, pixels.
    pub tlwh: [f64; 4],
    pub score: f64,
    /// Index in the caller's detection list, reported back with the track it feeds.
    pub index: usize,
}

/// One track a tracker outputs for a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackedObject {
    pub id: u64,
    /// `[x, y, w, h]` as the tracker reports it.
    pub tlwh: [f64; 4],
    pub score: f64,
    /// The detection matched in this frame.
    pub detection: Option<usize>,
}

/// Any of the trackers, chosen by config.
#[derive(Debug, Clone)]
pub enum MultiTracker {
    ByteTrack(ByteTrack),
    Sort(Sort),
    OcSort(OcSort),
}

impl MultiTracker {
    pub fn from_config(config: &TrackerConfig) -> Result<MultiTracker, TrackerError> {
        Ok(match config.algorithm.as_str() {
            "bytetrack" => MultiTracker::ByteTrack(ByteTrack::new(config.bytetrack_params()?)),
            "sort" => MultiTracker::Sort(Sort::new(config.sort)),
            "ocsort" => MultiTracker::OcSort(OcSort::new(config.ocsort)),
            other => return Err(TrackerError::Config(format!("algorithm {other:?}: expected bytetrack, sort or ocsort"))),
        })
    }

    pub fn update(&mut self, detections: &[Detection]) -> Vec<TrackedObject> {
        match self {
            MultiTracker::ByteTrack(t) => t.update(detections),
            MultiTracker::Sort(t) => t.update(detections),
            MultiTracker::OcSort(t) => t.update(detections),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum TrackerError {
    #[error("tracker config: {0}")]
    Config(String),
}

/// `[tracker]` section of the service config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerConfig {
    /// `bytetrack`, `sort` or `ocsort`.
    pub algorithm: String,
    /// ByteTrack settings: `oclreid` (the paper authors') or `reference` (ByteTrack's demo).
    pub preset: String,
    /// Frame rate the lost-track buffer of the `reference` preset is scaled by.
    pub fps: f64,
    pub sort: SortParams,
    pub ocsort: OcSortParams,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            algorithm: "bytetrack".into(),
            preset: "oclreid".into(),
            fps: 10.0,
            sort: SortParams::default(),
            ocsort: OcSortParams::default(),
        }
    }
}

impl TrackerConfig {
    pub fn bytetrack_params(&self) -> Result<ByteTrackParams, TrackerError> {
        match self.preset.as_str() {
            "oclreid" => Ok(ByteTrackParams::oclreid()),
            "reference" => Ok(ByteTrackParams::reference(self.fps)),
            other => Err(TrackerError::Config(format!("preset {other:?}: expected oclreid or reference"))),
        }
    }
}
