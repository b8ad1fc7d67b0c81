//! The perception service: YOLOX person detection and BlazePose keypoints →
//! part visibility, part extents and orientation (issue #3).
//!
//! This crate holds the `[perception]` config now; the detector and keypoint
//! logic lands with issue #3.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PerceptionConfig {
    /// Any YOLOX-format ONNX export; its input size is read from the model.
    pub detector_model: String,
    /// BlazePose landmark model.
    pub keypoint_model: String,
    /// Boxes below this score are discarded (ByteTrack's second association uses those above).
    pub score_floor: f32,
    /// NMS IoU among person boxes.
    pub nms_iou: f32,
    /// Keypoints are computed only for boxes at or above this score.
    pub keypoint_min_score: f32,
    /// Boxes shorter than this (pixels) get no keypoints.
    pub keypoint_min_height: f32,
    /// ONNX Runtime intra-op threads.
    pub intra_threads: usize,
}

impl Default for PerceptionConfig {
    fn default() -> Self {
        PerceptionConfig {
            detector_model: "../shared/models/yolox_nano_416x416.onnx".into(),
            keypoint_model: "../shared/models/blazepose_landmark_lite.onnx".into(),
            score_floor: 0.1,
            nms_iou: 0.45,
            keypoint_min_score: 0.5,
            keypoint_min_height: 48.0,
            intra_threads: 2,
        }
    }
}
