//! Messages of the data path. Times live in the [`Header`](crate::Header):
//! every message downstream of a frame carries that frame's capture time, so
//! latency is always "capture → now". Messages link back to their frame by `frame_seq`.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::envelope::{Message, MessageKind};

// ---------------------------------------------------------------------------
// camera
// ---------------------------------------------------------------------------

/// How a frame's pixels are encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub enum PixelEncoding {
    /// Packed 8-bit RGB, row-major, `width * height * 3` bytes.
    Rgb8,
    /// A baseline JPEG file.
    Jpeg,
}

/// One camera frame. Its sequence number and capture time are in the header.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Frame {
    /// Sequence number of the frame in this camera run (0, 1, 2, …; also the header's `seq`).
    pub seq: u64,
    /// Index of the frame in its source (0-based; restarts at 0 when a file loops).
    pub source_index: u64,
    /// Source description, e.g. the file or device path.
    pub source: String,
    pub width: u32,
    pub height: u32,
    pub encoding: PixelEncoding,
    #[serde(with = "crate::byte_buffer")]
    #[schemars(with = "String", extend("contentEncoding" = "base64"))]
    pub data: Vec<u8>,
}

// ---------------------------------------------------------------------------
// perception
// ---------------------------------------------------------------------------

/// Axis-aligned box: top-left corner and size, in image pixels.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct BBox {
    pub x: f32,
    pub y: f32,
    pub w: f32,
    pub h: f32,
}

impl BBox {
    pub fn center(&self) -> (f32, f32) {
        (self.x + self.w / 2.0, self.y + self.h / 2.0)
    }

    /// Intersection over union (0 for disjoint or empty boxes).
    pub fn iou(&self, o: &BBox) -> f32 {
        let iw = (self.x + self.w).min(o.x + o.w) - self.x.max(o.x);
        let ih = (self.y + self.h).min(o.y + o.h) - self.y.max(o.y);
        if iw <= 0.0 || ih <= 0.0 {
            return 0.0;
        }
        let i = iw * ih;
        i / (self.w * self.h + o.w * o.h - i)
    }
}

/// One body landmark in image pixels, with its confidence in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct Keypoint {
    pub x: f32,
    pub y: f32,
    pub confidence: f32,
}

/// The four body parts of the paper, in the order of [`BodyParts`] arrays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
pub enum BodyPart {
    Head,
    Torso,
    Legs,
    Feet,
}

impl BodyPart {
    pub const ALL: [BodyPart; 4] = [BodyPart::Head, BodyPart::Torso, BodyPart::Legs, BodyPart::Feet];
}

/// Vertical extent of a part, as fractions of the person crop's height (0 = top).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct PartExtent {
    pub top: f32,
    pub bottom: f32,
}

/// Visibility and extent of head, torso, legs and feet (indexed by [`BodyPart`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct BodyParts {
    pub visible: [bool; 4],
    pub extents: [PartExtent; 4],
}

/// Which way the person faces.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
pub enum Orientation {
    Front,
    Back,
    #[default]
    Unknown,
}

/// Why a detection has or lacks keypoints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
pub enum KeypointStatus {
    /// Landmarks were computed for this box.
    Computed,
    /// The box was below the keypoint score threshold.
    #[default]
    NotRequested,
    /// The box was too small to give usable landmarks.
    TooSmall,
    /// The landmarks of the previous frames' overlapping box, moved with the box (not a new
    /// observation: the tracker's orientation smoothing does not count it again).
    Reused,
}

/// One detected person.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct PersonDetection {
    pub bbox: BBox,
    /// Detector score (objectness × person-class score).
    pub score: f32,
    /// Below the detector's high threshold: kept for ByteTrack's second association.
    pub low_score: bool,
    pub keypoint_status: KeypointStatus,
    /// The 33 BlazePose landmarks in image pixels (empty unless computed).
    pub keypoints: Vec<Keypoint>,
    pub parts: BodyParts,
    pub orientation: Orientation,
    pub orientation_confidence: f32,
}

/// All persons found in one frame.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct Detections {
    pub frame_seq: u64,
    pub image_width: u32,
    pub image_height: u32,
    pub persons: Vec<PersonDetection>,
}

// ---------------------------------------------------------------------------
// tracker
// ---------------------------------------------------------------------------

/// One confirmed track in one frame.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct Track {
    pub id: u64,
    /// The tracker's (filtered) box.
    pub bbox: BBox,
    /// Frames since the track was started.
    pub age: u32,
    /// The detection matched to the track in this frame, with keypoints and parts.
    pub detection: PersonDetection,
    /// The track's orientation: the detections' pose readings, the track's
    /// motion and time together (`rpf_tracker::track_orientation`). What reid
    /// files a sample under and scores it with.
    pub orientation: Orientation,
    pub orientation_confidence: f32,
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct Tracks {
    pub frame_seq: u64,
    pub image_width: u32,
    pub image_height: u32,
    pub tracks: Vec<Track>,
}

// ---------------------------------------------------------------------------
// reid
// ---------------------------------------------------------------------------

/// States of the target lifecycle (Algorithm 1 of the paper).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
pub enum LifecycleState {
    /// No target chosen yet.
    #[default]
    Initial,
    /// Target chosen; the classifier is being trained before it is trusted.
    InitialTraining,
    /// The target's track is present and confidently the target.
    Tracking,
    /// The target is lost; looking for it among the tracks.
    Reidentifying,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct TrackScore {
    pub track_id: u64,
    /// Target confidence of this track (Eq. 3).
    pub score: f32,
    /// Each part's classifier score, in reid's part order ({front, back} × {head,
    /// torso, legs, feet, whole}); `None` where the part is not visible or not fitted.
    pub parts: [Option<f32>; 10],
    /// The confidence the decision rule used (the paper's rule: `score`; rpf's:
    /// the track's evidence over its recent frames).
    pub evidence: f32,
    /// Highest cosine similarity of its whole-body feature to a target sample's in reid's memory (0: none).
    pub target_similarity: f32,
    /// The same to the memory's other people.
    pub other_similarity: f32,
    /// The pretrained anchor's confidence, in frames where reid computed it
    /// (re-identifying, learning, or lock-step's cached features).
    pub anchor: Option<f32>,
}

/// What the classifiers were fit on: the short-term memory's samples by label and orientation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
pub struct MemoryComposition {
    pub targets: u32,
    pub others: u32,
    pub target_front: u32,
    pub target_back: u32,
    pub other_front: u32,
    pub other_back: u32,
}

/// The reid service's decision for one frame; published for every frame.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct TargetState {
    pub frame_seq: u64,
    pub state: LifecycleState,
    pub target_id: Option<u64>,
    pub bbox: Option<BBox>,
    pub confidence: f32,
    pub image_width: u32,
    pub image_height: u32,
    pub scores: Vec<TrackScore>,
    /// Version of the extractor weights that produced the scores (0 = pretrained).
    pub weights_version: u64,
    /// The rule that decided this frame, in words (e.g. "track 7 above δ_reid 5 of 5 frames").
    pub decision: String,
    /// Whether this frame's samples went to memory and training.
    pub learned: bool,
    /// The short-term memory the classifiers were fit on.
    pub memory: MemoryComposition,
    /// Not decided by reid: no pixels for this frame (dropped on the way, or
    /// reid was behind and answered newer tracks first), so the tracker's id
    /// of the target is carried forward with this frame's box; nothing scored
    /// or learned (`scores` empty).
    pub carried: bool,
    /// `bbox` is predicted, not tracked: the tracker stopped reporting the
    /// target's id a few frames ago, and its last box moves on at its last
    /// velocity (reid's `coasting`). The lifecycle is re-identifying meanwhile.
    pub coasted: bool,
}

/// Label of a training sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub enum SampleLabel {
    Target,
    Other,
}

/// A person patch resized for the extractor (256×128 RGB by default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Patch {
    pub width: u32,
    pub height: u32,
    #[serde(with = "crate::byte_buffer")]
    #[schemars(with = "String", extend("contentEncoding" = "base64"))]
    pub rgb: Vec<u8>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TrainingSample {
    /// Unique per reid instance: `(producer, sample_id)` identifies a sample for journaling.
    pub sample_id: u64,
    pub frame_seq: u64,
    pub track_id: u64,
    pub label: SampleLabel,
    pub orientation: Orientation,
    pub parts: BodyParts,
    pub patch: Patch,
}

/// Labelled samples of one learning frame, reid → trainer.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct TrainingSamples {
    /// The camera frame they come from.
    pub frame_seq: u64,
    pub samples: Vec<TrainingSample>,
    /// This reid's own number for the message, from 1, one more per learning
    /// frame. The chain and the acknowledgements run on it, not on `frame_seq`:
    /// a restarted camera numbers its frames from 0 again, and its samples must
    /// not look like ones the trainer already has.
    pub seq: u64,
    /// `seq` of the message this reid sent before it (none: its first, or the
    /// first after what the trainer acknowledged). The trainer takes a message
    /// only if it has that one, so nothing lost in between goes unnoticed.
    pub previous_seq: Option<u64>,
}

/// Trainer → reid: every samples message of `producer` up to `seq` is in
/// (cumulative; the reid's outbox forgets them).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
pub struct SamplesAck {
    pub producer: u64,
    pub seq: u64,
}

// ---------------------------------------------------------------------------
// trainer
// ---------------------------------------------------------------------------

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub enum TensorDtype {
    F32,
}

/// One named tensor, little-endian.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct NamedTensor {
    pub name: String,
    pub shape: Vec<i64>,
    pub dtype: TensorDtype,
    #[serde(with = "crate::byte_buffer")]
    #[schemars(with = "String", extend("contentEncoding" = "base64"))]
    pub data: Vec<u8>,
}

impl NamedTensor {
    /// Whether the bytes fit the shape (f32: four per element, no negative dimension).
    pub fn check_size(&self) -> Result<(), WeightsIntegrityError> {
        let elems: i64 = self.shape.iter().product();
        if self.shape.iter().any(|d| *d < 0) || elems as usize * 4 != self.data.len() {
            return Err(WeightsIntegrityError::Size { tensor: self.name.clone(), shape: self.shape.clone(), bytes: self.data.len() });
        }
        Ok(())
    }
}

/// The trainer's current trainable tensors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ModelWeights {
    /// Increases by one per published update; 0 is the pretrained model.
    pub version: u64,
    /// Architecture the tensors belong to, e.g. "osnet_x0_25".
    pub architecture: String,
    pub tensors: Vec<NamedTensor>,
    /// xxh3-64 over names, shapes and data, see [`ModelWeights::compute_checksum`].
    pub checksum: u64,
    /// Id of the key that signed them ([`crate::weights_signature::key_id`]); 0 when unsigned.
    pub signer: u64,
    /// Ed25519 signature over architecture, version and tensors
    /// ([`crate::weights_signature`]); empty when unsigned.
    #[serde(with = "crate::byte_buffer")]
    #[schemars(with = "String", extend("contentEncoding" = "base64"))]
    pub signature: Vec<u8>,
}

impl ModelWeights {
    pub fn compute_checksum(&self) -> u64 {
        let mut h = xxhash_rust::xxh3::Xxh3::new();
        h.update(self.architecture.as_bytes());
        for t in &self.tensors {
            h.update(t.name.as_bytes());
            for d in &t.shape {
                h.update(&d.to_le_bytes());
            }
            h.update(&t.data);
        }
        h.digest()
    }

    /// Recomputes the checksum and checks that every tensor's data fits its shape.
    /// Weights with their checksum set (unsigned).
    pub fn checksummed(version: u64, architecture: &str, tensors: Vec<NamedTensor>) -> ModelWeights {
        let mut w = ModelWeights { version, architecture: architecture.into(), tensors, checksum: 0, signer: 0, signature: vec![] };
        w.checksum = w.compute_checksum();
        w
    }

    pub fn verify(&self) -> Result<(), WeightsIntegrityError> {
        for t in &self.tensors {
            t.check_size()?;
        }
        let computed = self.compute_checksum();
        if computed != self.checksum {
            return Err(WeightsIntegrityError::Checksum { stated: self.checksum, computed });
        }
        Ok(())
    }
}

/// Why [`ModelWeights::verify`] refused weights: they were damaged on the way.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WeightsIntegrityError {
    #[error("tensor {tensor} has shape {shape:?} but {bytes} bytes")]
    Size { tensor: String, shape: Vec<i64>, bytes: usize },
    #[error("checksum {stated:016x} does not match contents ({computed:016x})")]
    Checksum { stated: u64, computed: u64 },
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct LossTerms {
    pub total: f32,
    pub ce_global: f32,
    pub ce_parts: f32,
    pub triplet: f32,
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct BufferFill {
    /// e.g. "long/front/target".
    pub name: String,
    pub len: u32,
    pub capacity: u32,
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, JsonSchema)]
pub struct TrainerStatus {
    pub weights_version: u64,
    pub steps: u64,
    pub steps_per_s: f32,
    pub loss: LossTerms,
    pub memory: Vec<BufferFill>,
    /// Share of target samples accepted as keyframes into long-term memory.
    pub keyframe_acceptance: f32,
    /// "cpu" or "cuda:0".
    pub device: String,
    /// xxh3-64 of the long-term memory's sample ids (sorted), so a monitor or
    /// a test can tell that a restarted trainer recovered the same memory.
    pub long_term_digest: u64,
    /// What the trainer resumed from at start, e.g. "checkpoint 3 + journal (41 records)".
    pub resumed_from: String,
}

// ---------------------------------------------------------------------------
// follower
// ---------------------------------------------------------------------------

/// Why the follower commands a stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub enum StopReason {
    TargetLost,
    StaleTargetState,
    Shutdown,
    /// The target state had a non-finite or empty box (never a motion).
    InvalidTargetState,
    /// The follower has just started: whatever a previous instance commanded ends here.
    Startup,
}

/// Base velocity command (REP-103: x forward, z up).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct VelocityCommand {
    pub frame_seq: u64,
    /// Forward speed, m/s.
    pub linear_x: f32,
    /// Turn rate, rad/s (positive = left).
    pub angular_z: f32,
    pub stop: Option<StopReason>,
}

// ---------------------------------------------------------------------------
// every service
// ---------------------------------------------------------------------------

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub enum Direction {
    In,
    Out,
}

/// Counters of one topic in one service.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TopicStats {
    pub key: String,
    pub direction: Direction,
    pub messages: u64,
    pub bytes: u64,
    pub decode_errors: u64,
    /// Messages this service skipped on purpose (e.g. a stale frame under load).
    pub dropped: u64,
}

/// A service's answer on `rpf/<robot>/<service>/stats`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ServiceStatus {
    pub service: String,
    pub instance: u64,
    pub pid: u32,
    pub host: String,
    pub uptime_s: f64,
    pub topics: Vec<TopicStats>,
    /// Per-message processing time over the recent window.
    pub processing_ms_p50: f64,
    pub processing_ms_p99: f64,
    pub processed: u64,
}

macro_rules! impl_message {
    ($($ty:ty => $kind:ident),* $(,)?) => {
        $(impl Message for $ty { const KIND: MessageKind = MessageKind::$kind; })*
    };
}

impl_message! {
    Frame => Frame,
    Detections => Detections,
    Tracks => Tracks,
    TargetState => TargetState,
    TrainingSamples => TrainingSamples,
    ModelWeights => ModelWeights,
    TrainerStatus => TrainerStatus,
    VelocityCommand => VelocityCommand,
    ServiceStatus => ServiceStatus,
    SamplesAck => SamplesAck,
}
