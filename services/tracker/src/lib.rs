//! The tracker service: multi-object tracking of the detected persons.
//!
//! - [`bytetrack`]: ByteTrack, faithful to the reference implementation;
//! - [`sort`]: SORT; [`ocsort`]: OC-SORT (the paper compares all three);
//! - [`kalman`]: their Kalman filters; [`geometry`]: boxes and IoU;
//! - [`track_orientation`]: a track's front/back from its pose, its motion and time;
//! - [`service`]: `Detections` in, `Tracks` out, over zenoh.

pub mod bytetrack;
pub mod geometry;
pub mod kalman;
pub mod ocsort;
pub mod service;
pub mod sort;
pub mod track_orientation;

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
        Ok(match config.algorithm {
            Algorithm::ByteTrack => MultiTracker::ByteTrack(ByteTrack::new(config.bytetrack_params()?)),
            Algorithm::Sort => MultiTracker::Sort(Sort::new(config.sort)),
            Algorithm::OcSort => MultiTracker::OcSort(OcSort::new(config.ocsort)),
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

rpf_proto::named_enum! {
    /// Which tracker: `[tracker] algorithm`, `--tracker`.
    #[derive(Default)]
    pub enum Algorithm ("tracker") {
        #[default]
        ByteTrack = "bytetrack",
        Sort = "sort",
        OcSort = "ocsort",
    }
}

rpf_proto::named_enum! {
    /// ByteTrack's settings: `[tracker] preset`, `--preset`.
    #[derive(Default)]
    pub enum Preset ("tracker preset") {
        /// The paper authors' settings.
        #[default]
        Oclreid = "oclreid",
        /// ByteTrack's demo settings, the lost-track buffer scaled by the frame rate.
        Reference = "reference",
    }
}

/// `[tracker]` section of the service config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerConfig {
    /// `bytetrack`, `sort` or `ocsort`.
    pub algorithm: Algorithm,
    /// ByteTrack settings: `oclreid` (the paper authors') or `reference` (ByteTrack's demo).
    pub preset: Preset,
    /// Frame rate the lost-track buffer of the `reference` preset is scaled by.
    pub fps: f64,
    /// Per-threshold overrides of the preset.
    pub bytetrack: ByteTrackOverrides,
    pub sort: SortParams,
    pub ocsort: OcSortParams,
    /// `[tracker.orientation]`: how a track's orientation is smoothed and what motion adds.
    pub orientation: track_orientation::OrientationParams,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            algorithm: Algorithm::ByteTrack,
            preset: Preset::Oclreid,
            fps: 10.0,
            bytetrack: ByteTrackOverrides::default(),
            sort: SortParams::default(),
            ocsort: OcSortParams::default(),
            orientation: track_orientation::OrientationParams::default(),
        }
    }
}

/// `[tracker.bytetrack]`: any ByteTrack threshold, overriding the preset's.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ByteTrackOverrides {
    pub track_thresh: Option<f64>,
    pub low_thresh: Option<f64>,
    pub new_track_thresh: Option<f64>,
    pub match_thresh: Option<f64>,
    pub second_match_thresh: Option<f64>,
    pub unconfirmed_match_thresh: Option<f64>,
    pub max_time_lost: Option<u32>,
    pub fuse_score: Option<bool>,
}

impl TrackerConfig {
    pub fn bytetrack_params(&self) -> Result<ByteTrackParams, TrackerError> {
        let mut p = match self.preset {
            Preset::Oclreid => ByteTrackParams::oclreid(),
            Preset::Reference => ByteTrackParams::reference(self.fps),
        };
        let o = self.bytetrack;
        p.track_thresh = o.track_thresh.unwrap_or(p.track_thresh);
        p.low_thresh = o.low_thresh.unwrap_or(p.low_thresh);
        p.new_track_thresh = o.new_track_thresh.unwrap_or(p.new_track_thresh);
        p.match_thresh = o.match_thresh.unwrap_or(p.match_thresh);
        p.second_match_thresh = o.second_match_thresh.unwrap_or(p.second_match_thresh);
        p.unconfirmed_match_thresh = o.unconfirmed_match_thresh.unwrap_or(p.unconfirmed_match_thresh);
        p.max_time_lost = o.max_time_lost.unwrap_or(p.max_time_lost);
        p.fuse_score = o.fuse_score.unwrap_or(p.fuse_score);
        if p.low_thresh >= p.track_thresh {
            return Err(TrackerError::Config(format!("low_thresh {} must be below track_thresh {}", p.low_thresh, p.track_thresh)));
        }
        Ok(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_replace_only_the_named_thresholds() {
        let mut c = TrackerConfig { preset: Preset::Reference, fps: 7.0, ..Default::default() };
        assert_eq!(c.bytetrack_params().unwrap(), ByteTrackParams::reference(7.0));
        c.bytetrack.match_thresh = Some(0.7);
        c.bytetrack.max_time_lost = Some(3);
        let p = c.bytetrack_params().unwrap();
        assert_eq!((p.match_thresh, p.max_time_lost, p.track_thresh), (0.7, 3, 0.5));
        c.bytetrack.low_thresh = Some(0.6);
        assert!(c.bytetrack_params().is_err());
    }

    #[test]
    fn an_unknown_algorithm_or_preset_is_refused_by_name() {
        let e = toml::from_str::<TrackerConfig>("preset = \"nope\"").unwrap_err().to_string();
        assert!(e.contains("nope") && e.contains("reference"), "{e}");
        let e = toml::from_str::<TrackerConfig>("algorithm = \"deepsort\"").unwrap_err().to_string();
        assert!(e.contains("deepsort") && e.contains("ocsort"), "{e}");
    }
}
