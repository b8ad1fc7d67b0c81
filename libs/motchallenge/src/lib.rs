//! MOTChallenge data and metrics.
//!
//! - [`format`]: `frame,id,x,y,w,h,score,…` files (ground truth, detections,
//!   tracker results), read with errors that name the file and line;
//! - [`metrics`]: CLEAR-MOT (MOTA, MOTP, FP, FN, ID switches, fragmentations,
//!   mostly tracked/lost) and IDF1/IDP/IDR, computed the way py-motmetrics 1.4
//!   does so the numbers can be compared directly.

pub mod format;
pub mod metrics;

pub use format::{read_mot_file, write_mot_rows, MotError, MotRow};
pub use metrics::{evaluate, MotMetrics};
