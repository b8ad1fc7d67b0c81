//! The perception service: everything the tracker and the ReID model need to
//! know about each person in a frame.
//!
//! - [`detector`]: YOLOX person detection (any YOLOX-format ONNX);
//! - [`keypoints`]: BlazePose landmarks per person box;
//! - [`pose_reuse`]: a person's pose carried over from the previous frame;
//! - [`parts`]: landmarks → part visibility and part extents;
//! - [`orientation`]: landmarks → front or back, from the pose alone;
//! - [`image`]: frame decoding and OpenCV-compatible resampling;
//! - [`service`]: `Frame` in, `Detections` out, over zenoh.

pub mod detection_file;
pub mod detector;
pub use rpf_imaging::rgb as image;
pub mod keypoints;
pub mod orientation;
pub mod parts;
pub mod pose_reuse;
pub mod service;

use std::path::Path;

use serde::{Deserialize, Serialize};

use rpf_engines::EngineError;
use rpf_proto::{BBox, Detections, Keypoint, KeypointStatus, PersonDetection};

pub use detector::{DetectorInput, PersonBox, YoloxDetector};
pub use image::RgbImage;
pub use keypoints::{BlazePose, Landmark};
pub use parts::{PartRules, PartsEstimate};
pub use pose_reuse::{PoseReuse, ReuseRules};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PerceptionConfig {
    /// Any YOLOX-format ONNX export; its input size is read from the model.
    pub detector_model: String,
    /// The size the detector runs a frame at: the model's square, or fitted to the frame's letterbox.
    pub detector_input: DetectorInput,
    /// BlazePose landmark model.
    pub keypoint_model: String,
    /// Boxes below this score are discarded (down to 0.1 they feed ByteTrack's second association).
    pub score_floor: f32,
    /// Boxes below this score are flagged `low_score`.
    pub high_score: f32,
    /// NMS IoU among person boxes.
    pub nms_iou: f32,
    /// Keypoints are computed only for boxes at or above this score.
    pub keypoint_min_score: f32,
    /// Boxes shorter than this (pixels) get no keypoints.
    pub keypoint_min_height: f32,
    /// Square keypoint crop = this × the box's longer side.
    pub keypoint_margin: f32,
    /// A landmark counts when its visibility is at least this.
    pub min_visibility: f32,
    /// ONNX Runtime intra-op threads (the detector's, and BlazePose's unless `keypoint_threads` says otherwise).
    pub intra_threads: usize,
    /// BlazePose's own intra-op threads; 0: `intra_threads`. Alone, BlazePose full runs no
    /// faster on two threads than on one, while YOLOX does (README, "A thread budget").
    pub keypoint_threads: usize,
    /// A computed pose is carried to the next frames' overlapping box for at most this many frames (0: every box every frame).
    pub pose_reuse_frames: u32,
    /// IoU with the previous frame's box needed to carry its pose over.
    pub pose_reuse_iou: f32,
}

impl Default for PerceptionConfig {
    fn default() -> Self {
        PerceptionConfig {
            detector_model: "../shared/models/yolox_nano_416x416.onnx".into(),
            detector_input: DetectorInput::Model,
            keypoint_model: "../shared/models/blazepose_landmark_full_world.onnx".into(),
            score_floor: 0.1,
            high_score: 0.5,
            nms_iou: 0.45,
            keypoint_min_score: 0.5,
            keypoint_min_height: 48.0,
            keypoint_margin: 1.25,
            min_visibility: 0.5,
            intra_threads: 2,
            keypoint_threads: 0,
            pose_reuse_frames: 0,
            pose_reuse_iou: 0.7,
        }
    }
}

/// Detector, keypoints and part rules, loaded once.
pub struct Perception {
    pub detector: YoloxDetector,
    pub keypoints: BlazePose,
    pub rules: PartRules,
    pub config: PerceptionConfig,
    reuse: PoseReuse,
    /// The frame the reuse state belongs to (a gap in the sequence clears it).
    last_frame: Option<u64>,
}

impl Perception {
    pub fn load(config: &PerceptionConfig) -> Result<Perception, EngineError> {
        let detector =
            YoloxDetector::load_with(Path::new(&config.detector_model), config.intra_threads, config.score_floor, config.nms_iou, config.detector_input)?;
        let keypoint_threads = if config.keypoint_threads == 0 { config.intra_threads } else { config.keypoint_threads };
        let mut keypoints = BlazePose::load(Path::new(&config.keypoint_model), keypoint_threads)?;
        keypoints.margin = config.keypoint_margin;
        if !keypoints.has_world_landmarks() {
            // Orientation then rests on the shoulder order alone (no face-depth cue).
            tracing::warn!(model = %config.keypoint_model, "keypoint model has no world landmarks (output Identity_4): orientation uses the shoulder order only");
        }
        let rules = PartRules { min_visibility: config.min_visibility, ..PartRules::default() };
        let reuse = PoseReuse::new(ReuseRules { max_frames: config.pose_reuse_frames, min_iou: config.pose_reuse_iou });
        Ok(Perception { detector, keypoints, rules, config: config.clone(), reuse, last_frame: None })
    }

    /// Keypoints, parts and orientation of one person box, on its own (no pose carried over).
    pub fn describe(&mut self, img: &RgbImage, b: &PersonBox) -> Result<PersonDetection, EngineError> {
        self.describe_with(img, b, false)
    }

    fn describe_with(&mut self, img: &RgbImage, b: &PersonBox, in_sequence: bool) -> Result<PersonDetection, EngineError> {
        let mut p = PersonDetection {
            bbox: BBox { x: b.x1, y: b.y1, w: b.x2 - b.x1, h: b.y2 - b.y1 },
            score: b.score,
            low_score: b.score < self.config.high_score,
            ..Default::default()
        };
        p.parts.extents = parts::default_extents();
        if b.score < self.config.keypoint_min_score {
            p.keypoint_status = KeypointStatus::NotRequested;
            return Ok(p);
        }
        if b.y2 - b.y1 < self.config.keypoint_min_height {
            p.keypoint_status = KeypointStatus::TooSmall;
            return Ok(p);
        }
        let carried = if in_sequence { self.reuse.take(b) } else { None };
        let pose = match carried {
            Some(pose) => {
                p.keypoint_status = KeypointStatus::Reused;
                pose
            }
            None => {
                let pose = self.keypoints.landmarks(img, b)?;
                if in_sequence {
                    self.reuse.computed(b, &pose);
                }
                p.keypoint_status = KeypointStatus::Computed;
                pose
            }
        };
        let est = self.rules.estimate(&pose, b, (img.width, img.height));
        p.keypoints = pose.landmarks.iter().map(|l| Keypoint { x: l.x, y: l.y, confidence: l.visibility }).collect();
        p.parts = est.parts;
        p.orientation = est.orientation;
        p.orientation_confidence = est.orientation_confidence;
        Ok(p)
    }

    /// Keypoints, parts and orientation for one frame's boxes, from a detector or from elsewhere
    /// (a detection file). Frames come in sequence order: a pose may be carried over from
    /// `frame_seq - 1` ([`pose_reuse`]); any other predecessor starts afresh.
    pub fn process_boxes(&mut self, img: &RgbImage, frame_seq: u64, boxes: &[PersonBox]) -> Result<Detections, EngineError> {
        if self.last_frame.map(|f| f + 1) != Some(frame_seq) {
            self.reuse.clear();
        }
        self.reuse.next_frame();
        self.last_frame = Some(frame_seq);
        let persons = boxes.iter().map(|b| self.describe_with(img, b, true)).collect::<Result<Vec<_>, _>>()?;
        Ok(Detections { frame_seq, image_width: img.width, image_height: img.height, persons })
    }

    /// Everything about one frame.
    pub fn process(&mut self, img: &RgbImage, frame_seq: u64) -> Result<Detections, EngineError> {
        let boxes = self.detector.detect(img)?;
        self.process_boxes(img, frame_seq, &boxes)
    }
}
