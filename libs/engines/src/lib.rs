//! The two inference engines rpf uses, initialised in one place.
//!
//! - ONNX Runtime (via `ort`, loaded at run time) runs the fixed models:
//!   detector, keypoints, fixed ReID embedders.
//! - libtorch (via `tch`) runs and trains the feature extractor that learns online.
//!
//! Both libraries come from the pinned Python wheels that `scripts/setup.sh`
//! installs; their paths are baked in at build time so no variable is needed.

pub mod onnx;
pub mod onnx_protobuf;
pub mod onnx_shape;
pub mod torch;

pub use onnx::{init_onnx_runtime, OnnxRuntimeInfo};
pub use torch::{select_device, TorchInfo};

#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    #[error("ONNX Runtime library {path} could not be loaded: {reason}")]
    OnnxRuntimeLoad { path: String, reason: String },
    #[error("model {path}: {reason}")]
    Model { path: String, reason: String },
    /// ONNX Runtime refused: what rpf was doing, and ONNX Runtime's own error.
    #[error("model {path}: {what}")]
    Session {
        path: String,
        what: &'static str,
        #[source]
        source: ort::Error,
    },
    #[error("libtorch: {0}")]
    Torch(String),
}
