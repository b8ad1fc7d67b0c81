//! The reid service ("RPF-ReID"): which track, if any, is the target, every frame.
//!
//! - [`model`] (the `rpf-model` crate): the feature extractor (OSNet x0_25, ResNet18), shared with the trainer;
//! - [`part_features`] (in `rpf-model` too): part features from the feature map;
//! - [`ridge`]: the per-part ridge classifier;
//! - [`lifecycle`]: Algorithm 1's state machine (the paper's rule and rpf's); [`track_evidence`]: what rpf's rule adds; [`target_selection`]: the initial target;
//!   [`lock_on_split`]: a chosen box that held two people; [`clear_candidate`]: a return that needs no ζ_reid frames;
//! - [`short_term_memory`]: the samples the classifiers are fit on; [`classifier`]: Eq. 3;
//! - [`target_reid`]: one frame, all of the above; [`patch`]: person patches;
//! - [`snapshot`]: the state a restarted reid continues from;
//! - [`sample_outbox`]: samples kept until the trainer acknowledges them; [`outbox_journal`]: the outbox on disk, continued after a restart;
//! - [`trainer_presence`]: whether a trainer is reachable, from liveliness tokens;
//! - [`service`]: frames and tracks in, `TargetState` and samples out, weights applied.

pub mod anchor;
pub mod classifier;
pub mod clear_candidate;
pub mod coasting;
pub mod lifecycle;
pub mod lock_on_split;
pub mod outbox_journal;
pub mod ridge;
pub mod sample_outbox;
pub mod service;
pub mod short_term_memory;
pub mod snapshot;
pub mod target_reid;
pub mod target_selection;
pub mod track_evidence;
pub mod trainer_presence;
pub mod witness;

pub use rpf_imaging::patch;
pub use rpf_model as model;
pub use rpf_model::part_features;

use serde::{Deserialize, Serialize};

rpf_proto::named_enum! {
    /// Which engine computes the frame path's feature maps: `[reid] engine`.
    pub enum Engine ("reid engine") {
        /// The OSNet export's graph with the current weights folded in (fastest on CPU).
        OnnxRuntime = "onnxruntime",
        Libtorch = "libtorch",
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReidConfig {
    /// `osnet_x0_25` or `resnet18`.
    pub backbone: rpf_model::Architecture,
    /// Pretrained weights (safetensors, torchreid tensor names).
    pub weights: String,
    /// Engine of the frame path: `onnxruntime` (the OSNet export's graph with
    /// the current weights folded in; fastest on CPU) or `libtorch`.
    pub engine: Engine,
    /// The feature-map export whose graph the `onnxruntime` engine runs.
    pub onnx_featuremap: String,
    /// Intra-op threads of the frame path (both engines; with `onnxruntime` the
    /// deployed reid gives libtorch, which then only pools part features, one thread).
    pub threads: usize,
    /// Patch size fed to the extractor (H × W).
    pub patch_height: u32,
    pub patch_width: u32,
    /// How part features weigh the feature map's columns: `uniform` (the paper's
    /// masked average) or `centred` (towards the box's centre, away from the
    /// background at its sides; `part_features`). The trainer reads it too.
    pub part_pooling: rpf_model::part_features::PartPooling,
    /// Ridge regression regulariser λ.
    pub ridge_lambda: f64,
    /// `rpf` rule: λ chosen per part at each fit, among these, by leave-one-out
    /// error on the short-term memory (`classifier.rs`); empty (the default):
    /// `ridge_lambda` always, as the paper.
    pub ridge_lambda_candidates: Vec<f64>,
    /// A part's classifier is fit only with at least this many positive samples.
    pub min_positive_samples: usize,
    /// Short-term memory |S| the classifiers are fit on (class-balanced).
    pub short_term_size: usize,
    /// δ_sw: at or below this confidence while tracking, an id switch is suspected.
    pub delta_sw: f32,
    /// δ_reid: confidence a track must exceed to be re-identified as the target.
    pub delta_reid: f32,
    /// ζ_reid: consecutive frames above δ_reid before a track becomes the target.
    pub zeta_reid: u32,
    /// Frames of initial training after the target is chosen.
    pub initial_training_frames: u32,
    /// Re-identification rule: `paper` (Algorithm 1 as published) or `rpf`
    /// (plus the occlusion guard, calibrated re-identification and track evidence; see `track_evidence`).
    pub rule: crate::lifecycle::Rule,
    /// `rpf`: a target box covered beyond this share by another track is not learned from.
    pub overlap_guard: f32,
    /// `rpf`: a target that another track outscores is not learned from: the
    /// classifier ranks someone else above it, so it may be the wrong person.
    pub outscored_guard: bool,
    /// `rpf`: a track whose box overlaps the target's is not learned as "other"
    /// (its crop shows part of the target).
    pub skip_overlapping_negatives: bool,
    /// `rpf`: on a frame whose target is not learned because another track
    /// covers it, a track standing in front of the target (its feet lower in
    /// the image) whose own box nobody in front of it covers is still learned
    /// as "other": its crop is its own, and it is the look-alike that will be
    /// confused with the target next (see `track_evidence::clean_occluders`).
    /// Only once the trainer's weights are in use: it is there to teach the
    /// online learning, and the pretrained extractor's classifiers lost by it (README).
    pub occluder_negatives: bool,
    /// `rpf`: when the tracker brings the target's absent id back, it is the
    /// target again only if no other track has better evidence of being it
    /// (trackers swap ids where the target was hidden; see `lifecycle`).
    pub contested_return: bool,
    /// `rpf`: a track covered beyond `overlap_guard` by a nearer track is
    /// scored on a crop that shows that person in front more than itself, so
    /// that frame's score is not evidence of who it is: it is left out of the
    /// track's evidence, and the track is neither taken back as the returning
    /// target nor re-identified nor handed the target in that frame (see
    /// `track_evidence::nearer_cover`).
    pub skip_occluded_scores: bool,
    /// `rpf`: every track's recent scores are kept in every state, and while
    /// tracking, a target whose own mean over its last ζ_reid scores is at or
    /// below δ_reid is handed over to a track that passes re-identification
    /// (its mean above δ_reid, over ζ_reid frames, above the target's): the
    /// tracker's ids move between people where they overlap, and the doubtful
    /// id need not fall to δ_sw before the person with the evidence is taken
    /// (see `lifecycle::Lifecycle::handover`). Only once the trainer's weights
    /// are in use: with the pretrained extractor everyone scores alike, and it
    /// lost on PETS09 and the demo (README, "Handing a doubtful target over").
    pub handover: bool,
    /// `rpf`: while the classifier is still in initial training, a target id the
    /// tracker drops is continued by a new track on the target's last box instead
    /// of re-identification, which an untrained classifier cannot do (everyone
    /// scores alike). See `lifecycle::Lifecycle::relock`.
    pub initial_relock: bool,
    /// `rpf`: during initial training, a track that appears on the target's box
    /// (the chosen box held two people, or someone walks past) is judged against
    /// the chosen box once the two are apart, by the pretrained extractor's
    /// whole-body features; the more similar one is the target. See `lock_on_split`.
    pub lock_on_split: bool,
    /// `rpf`: a candidate whose last this-many scores are all above
    /// (1 + δ_reid) / 2, while no other track scores above δ_sw, is re-identified
    /// without waiting ζ_reid frames. 0: off; ζ_reid or more: no effect. See `clear_candidate`.
    pub clear_candidate_frames: u32,
    /// `rpf`: a target whose id the tracker stops reporting is output at its
    /// last box, moved at its last velocity, for at most this many frames
    /// (marked `coasted`; 0: off). See `coasting`.
    pub coast_frames: u32,
    /// `rpf`: coast also where another track covers the predicted box beyond
    /// `overlap_guard` (the target hidden behind someone). Off: README,
    /// "Coasting through a detector's miss".
    pub coast_hidden: bool,
    /// `rpf`: learn only after ζ_reid consecutive certain frames (above δ_reid,
    /// not overlapped, not outscored), not from every frame above δ_sw.
    pub learn_when_certain: bool,
    /// `rpf`: learn a tracking frame only when the pretrained extractor's
    /// classifiers agree it shows the target (see `anchor`): evidence the online
    /// learning cannot bend after an id switch. Costs a second extraction per
    /// learning frame once the trainer's weights are in use. Ignored under `paper`.
    pub pretrained_anchor: bool,
    /// `rpf`, with `pretrained_anchor`: a target id the anchor has found less
    /// like the target than another track in view is not learned while it is
    /// alone, until the anchor prefers it over a track in view or
    /// re-identification confirms it (see `anchor`).
    pub anchor_contradiction: bool,
    /// `rpf`, with `pretrained_anchor`: a re-identification candidate needs the
    /// anchor's mean score over its evidence frames above δ_reid as well (the
    /// open set: the learned extractor is sure of newcomers it never saw as
    /// "other"). Costs a second extraction per frame while re-identifying.
    /// Off by default: on PETS09 it held back the returning target as often
    /// as newcomers (README, "The open set").
    pub anchor_reid: bool,
    /// `rpf`: a re-identification candidate must also be vouched for by a
    /// second fixed embedder that never learns (`witness_model`; see `witness`).
    /// Costs one embedding per candidate above δ_sw per frame while re-identifying,
    /// and one per memory sample. Needs the frame's patches (every mode but the
    /// fixed extractor's cached lock-step replay).
    pub witness: bool,
    /// `rpf`: a tracked target is not dropped for a low score in a view (front or
    /// back) the memory holds fewer than `min_positive_samples` target samples of,
    /// while no track overlaps or outscores it and it has been certain since its id
    /// last could have moved (`Lifecycle::unfamiliar_view`; README).
    pub unfamiliar_view: bool,
    /// `rpf`: re-identification and handover ask for each of a candidate's last
    /// ζ_reid scores above δ_reid (the paper's consecutive frames) instead of
    /// their mean (`LifecycleParams::evidence_streak`; README).
    pub evidence_streak: bool,
    /// The witness's ONNX model (OpenVINO person-reidentification-retail-0248).
    pub witness_model: String,
    /// `rpf`: re-identification asks for a quantile of the others' out-of-sample
    /// scores (while it lies below the target's) instead of δ_reid. Off by
    /// default: with the fixed extractor it doubled the wrong-target rate (README).
    pub calibrated_reid: bool,
    /// The quantile…
    pub calibration_quantile: f32,
    /// …but never less than this (the score of a classifier that knows nothing).
    pub calibration_floor: f32,
    /// Where the service keeps its snapshot (memory, classifier inputs, lifecycle).
    pub state_dir: String,
    /// Snapshot period while running (0: only on shutdown).
    pub snapshot_interval_ms: u64,
    /// A snapshot older than this at start is a past session and is not restored.
    pub snapshot_max_age_s: u64,
    /// Sample messages kept for the trainer until it acknowledges them (the
    /// bound while it is unreachable; the oldest are dropped, and counted, beyond).
    pub sample_buffer: usize,
    /// Unacknowledged samples are sent again after this long without an
    /// acknowledgement (doubling per fruitless resend, up to 8×).
    pub sample_resend_ms: u64,
    /// The trainer's Ed25519 public key (PEM, `deploy/make-weights-key.sh`). Set:
    /// only weights signed by that key are applied, from the trainer or from a
    /// snapshot (`rpf_proto::weights_signature`). Empty: any well-formed weights
    /// are (one host without logins, evaluation).
    pub weights_verify_key: String,
}

impl ReidConfig {
    /// The extractor these settings name (what the trainer reads of `[reid]`).
    pub fn model_spec(&self) -> rpf_model::ModelSpec {
        rpf_model::ModelSpec {
            backbone: self.backbone,
            weights: self.weights.clone(),
            patch_width: self.patch_width,
            patch_height: self.patch_height,
            part_pooling: self.part_pooling,
        }
    }

    /// The first of `ridge_lambda` and `ridge_lambda_candidates` that is not a
    /// positive number, named by its key: a ridge fit with it would fail and leave
    /// its part unfitted, silently.
    pub fn check_ridge_lambdas(&self) -> Result<(), String> {
        let bad = |l: &f64| !(l.is_finite() && *l > 0.0);
        if bad(&self.ridge_lambda) {
            return Err(format!("ridge_lambda = {} is not a positive number", self.ridge_lambda));
        }
        match self.ridge_lambda_candidates.iter().find(|l| bad(l)) {
            Some(l) => Err(format!("ridge_lambda_candidates holds {l}, not a positive number")),
            None => Ok(()),
        }
    }
}

impl Default for ReidConfig {
    /// The paper's defaults.
    fn default() -> Self {
        let model = rpf_model::ModelSpec::default();
        ReidConfig {
            backbone: model.backbone,
            weights: model.weights,
            engine: Engine::OnnxRuntime,
            onnx_featuremap: "../shared/models/osnet_x0_25_market1501_featuremap.onnx".into(),
            threads: 2,
            patch_height: model.patch_height,
            patch_width: model.patch_width,
            part_pooling: model.part_pooling,
            ridge_lambda: 1.0,
            ridge_lambda_candidates: vec![],
            min_positive_samples: 5,
            short_term_size: 64,
            delta_sw: 0.35,
            delta_reid: 0.7,
            zeta_reid: 5,
            initial_training_frames: 10,
            rule: crate::lifecycle::Rule::default(),
            overlap_guard: 0.2,
            outscored_guard: true,
            skip_overlapping_negatives: true,
            occluder_negatives: true,
            contested_return: false,
            skip_occluded_scores: false,
            handover: true,
            initial_relock: true,
            lock_on_split: true,
            clear_candidate_frames: 2,
            coast_frames: 7,
            coast_hidden: false,
            learn_when_certain: false,
            pretrained_anchor: true,
            anchor_contradiction: true,
            anchor_reid: false,
            witness: false,
            unfamiliar_view: false,
            evidence_streak: false,
            witness_model: "../shared/models/person-reidentification-retail-0248.onnx".into(),
            calibrated_reid: false,
            calibration_quantile: 0.95,
            calibration_floor: 0.5,
            state_dir: ".rpf/state/reid".into(),
            snapshot_interval_ms: 1000,
            snapshot_max_age_s: 30,
            sample_buffer: 256,
            sample_resend_ms: 2000,
            weights_verify_key: String::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lambda_that_is_not_positive_is_named_by_its_key() {
        assert_eq!(ReidConfig::default().check_ridge_lambdas(), Ok(()));
        let c = ReidConfig { ridge_lambda_candidates: vec![0.3, 0.0], ..Default::default() };
        assert_eq!(c.check_ridge_lambdas(), Err("ridge_lambda_candidates holds 0, not a positive number".into()));
        let c = ReidConfig { ridge_lambda: f64::NAN, ..Default::default() };
        assert!(c.check_ridge_lambdas().unwrap_err().starts_with("ridge_lambda = NaN"));
    }
}
