//! rpf's evaluations: following one target on recorded sequences.
//!
//! - [`target_labels`]: the target's ground truth (MOTChallenge + id, OCLReID, TPT-Bench);
//! - [`following_metrics`]: success, wrong-target rate, re-acquisition, id switches;
//! - [`lockstep`]: perception → tracker → reid (→ trainer) in one process, deterministic;
//! - [`plots`]: the pictures.

pub mod following_metrics;
pub mod lockstep;
pub mod plots;
pub mod target_labels;
