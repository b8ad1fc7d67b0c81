//! The trainer service: online continual learning of the extractor (docs/architecture.md
//! §2, step 5), in a process of its own so it can sit on a GPU host.
//!
//! - [`sample`]: samples as the trainer keeps them; [`memory_manager`]: S, L and batches;
//! - [`keyframe_selection`]: which targets enter L (Eq. 5);
//! - [`consolidation`]: L's strategies — [`consolidation::reservoir`], [`consolidation::mir`],
//!   [`consolidation::bioslam`], [`consolidation::latest`], none;
//! - [`losses`]: Eq. 1–2; [`sgd`]: the optimiser; [`online_trainer`]: a training step;
//! - [`checkpoint`] and [`journal`]: state on disk, resume after a crash;
//! - [`sample_intake`]: which samples messages are taken (in order, once) and acknowledged;
//! - [`sample_intake`]: which samples messages are taken (in order, once) and acknowledged;
//! - [`worker`]: the training thread; [`service`]: zenoh in and out.

pub mod checkpoint;
pub mod consolidation;
pub mod journal;
pub mod keyframe_selection;
pub mod losses;
pub mod memory_manager;
pub mod online_trainer;
pub mod sample;
pub mod sample_intake;
pub mod service;
pub mod sgd;
pub mod worker;

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainerConfig {
    /// Short-term memory |S| (most recent samples, class-balanced).
    pub short_term_size: usize,
    /// Long-term memory |L|.
    pub long_term_size: usize,
    /// Training batch size, drawn from S ∪ L, half target, half others.
    pub batch_size: usize,
    /// δ_l: a target sample is a keyframe when its loss exceeds the last training loss by this.
    pub delta_l: f32,
    /// Consolidation strategy: `reservoir`, `mir`, `bioslam`, `latest` or `none`.
    pub memory: consolidation::Strategy,
    /// SGD learning rate.
    pub learning_rate: f64,
    /// SGD momentum (0: plain SGD).
    pub momentum: f64,
    /// Label smoothing of the 2-class cross-entropy heads.
    pub label_smoothing: f64,
    /// Margin of the batch-hard triplet loss.
    pub triplet_margin: f64,
    /// First trainable backbone stage ("conv3" for OSNet, "layer3" for ResNet18).
    pub trainable_from: String,
    /// What the trainable stages compute in: `fp32`, `bf16` (fp32 weights, bf16
    /// products: `rpf_model::mixed_precision`) or `auto` (bf16 where the CPU has
    /// bf16 instructions or on a GPU). The frozen stages, the losses and the
    /// published weights stay fp32.
    pub precision: rpf_model::mixed_precision::Precision,
    /// Publish weights at most this often. Each version costs reid a new ONNX
    /// session and its memory's features extracted again (README "Where the CPU goes").
    pub publish_interval_ms: u64,
    /// Write a checkpoint this often.
    pub checkpoint_interval_s: u64,
    /// Flush the long-term-memory journal at least this often.
    pub journal_flush_ms: u64,
    /// CPU threads when no GPU is present.
    pub cpu_threads: usize,
    /// Scheduling niceness of the whole process (0–19). Training uses what the
    /// frame path leaves: on a robot computer shared with perception and reid,
    /// 10 keeps the trainer from delaying frames; 0 on a dedicated GPU host.
    pub nice: i32,
    /// Checkpoints and journals.
    pub state_dir: String,
    /// Seed of the heads' initialisation, batch drawing and reservoir sampling.
    pub seed: u64,
    /// The Ed25519 private key (PKCS#8 PEM, `deploy/make-weights-key.sh`) that
    /// signs every published weights version, so reid can tell them from
    /// forgeries (`rpf_proto::weights_signature`). Empty: unsigned.
    pub weights_signing_key: String,
}

impl Default for TrainerConfig {
    /// The paper's defaults.
    fn default() -> Self {
        TrainerConfig {
            short_term_size: 64,
            long_term_size: 512,
            batch_size: 64,
            delta_l: 0.02,
            memory: consolidation::Strategy::Reservoir,
            learning_rate: 0.01,
            momentum: 0.0,
            label_smoothing: 0.1,
            triplet_margin: 1.0,
            trainable_from: "conv3".into(),
            precision: rpf_model::mixed_precision::Precision::Fp32,
            publish_interval_ms: 3000,
            checkpoint_interval_s: 30,
            journal_flush_ms: 1000,
            cpu_threads: 1,
            nice: 10,
            state_dir: ".rpf/state/trainer".into(),
            seed: 0,
            weights_signing_key: String::new(),
        }
    }
}
