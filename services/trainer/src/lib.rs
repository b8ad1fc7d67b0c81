//! The trainer service: memory manager, keyframe selection, consolidation and
//! online fine-tuning of the extractor (issue #6).
//!
//! This crate holds the `[trainer]` config now; the logic lands with issue #6.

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
    pub memory: String,
    /// SGD learning rate.
    pub learning_rate: f64,
    /// Label smoothing of the 2-class cross-entropy heads.
    pub label_smoothing: f64,
    /// Margin of the batch-hard triplet loss.
    pub triplet_margin: f64,
    /// First trainable stage of the backbone ("from conv3 on").
    pub trainable_from: String,
    /// Publish weights at most this often.
    pub publish_interval_ms: u64,
    /// Write a checkpoint this often.
    pub checkpoint_interval_s: u64,
    /// Flush the long-term-memory journal at least this often.
    pub journal_flush_ms: u64,
    /// CPU threads when no GPU is present.
    pub cpu_threads: usize,
}

impl Default for TrainerConfig {
    /// The paper's defaults.
    fn default() -> Self {
        TrainerConfig {
            short_term_size: 64,
            long_term_size: 512,
            batch_size: 64,
            delta_l: 0.02,
            memory: "reservoir".into(),
            learning_rate: 0.01,
            label_smoothing: 0.1,
            triplet_margin: 1.0,
            trainable_from: "conv3".into(),
            publish_interval_ms: 1000,
            checkpoint_interval_s: 30,
            journal_flush_ms: 1000,
            cpu_threads: 2,
        }
    }
}
