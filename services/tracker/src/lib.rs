//! The tracker service: ByteTrack (SORT and OC-SORT selectable) (issue #4).
//!
//! This crate holds the `[tracker]` config now; the trackers land with issue #4.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerConfig {
    /// `bytetrack`, `sort` or `ocsort`.
    pub algorithm: String,
    /// Detections at or above this score enter the first association.
    pub high_score: f32,
    /// Detections between this and `high_score` enter the second association.
    pub low_score: f32,
    /// An unmatched detection at or above this score starts a new track.
    pub new_track_score: f32,
    /// IoU-cost limit of the first association.
    pub match_threshold: f32,
    /// IoU-cost limit of the second (low-score) association.
    pub second_match_threshold: f32,
    /// IoU-cost limit for matching unconfirmed tracks.
    pub unconfirmed_match_threshold: f32,
    /// Frames a lost track is kept before it is removed.
    pub lost_track_frames: u32,
}

impl Default for TrackerConfig {
    /// The OCLReID authors' ByteTrack settings.
    fn default() -> Self {
        TrackerConfig {
            algorithm: "bytetrack".into(),
            high_score: 0.6,
            low_score: 0.1,
            new_track_score: 0.7,
            match_threshold: 0.1,
            second_match_threshold: 0.5,
            unconfirmed_match_threshold: 0.3,
            lost_track_frames: 10,
        }
    }
}
