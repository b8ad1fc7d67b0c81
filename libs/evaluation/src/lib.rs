//! rpf's evaluations: following one target on recorded sequences.
//!
//! - [`target_labels`]: the target's ground truth (MOTChallenge + id, OCLReID, TPT-Bench);
//! - [`frame_state`]: what a scored frame's output was (reid's lifecycle state, locked, no output);
//! - [`following_metrics`]: success, wrong-target rate, re-acquisition, id switches;
//! - [`lockstep`]: perception → tracker → reid (→ trainer) in one process, deterministic;
//! - [`ocl_evaluation`]: the paper's accuracy matrix and r-mEAcc over 8 segments;
//! - [`orientation_eval`]: front/back at hand-labelled crops, as tracks and poses read them;
//! - [`same_person`]: one person under several ground-truth ids (scoring a task by the person);
//! - [`sequence_cache`]: perception, tracks and pretrained features per sequence, cached between runs;
//! - [`plots`]: the pictures;
//! - [`annotated_video`]: boxes, target and state drawn on the frames, encoded by ffmpeg.

pub mod annotated_video;
pub mod following_metrics;
pub mod frame_state;
pub mod lockstep;
pub mod ocl_evaluation;
pub mod orientation_eval;
pub mod plots;
pub mod same_person;
pub mod sequence_cache;
pub mod target_labels;
