//! ONNX Runtime: one process-wide environment loaded from the onnxruntime wheel.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use crate::EngineError;

/// Path of `libonnxruntime.so` resolved when rpf was built (from `.rpf/onnxruntime`).
pub const BUILT_IN_DYLIB: &str = env!("RPF_ORT_DYLIB");

/// Where the ONNX Runtime library was loaded from.
#[derive(Debug, Clone, serde::Serialize)]
pub struct OnnxRuntimeInfo {
    pub dylib: PathBuf,
}

static ENVIRONMENT: OnceLock<Result<ort::environment::Environment, String>> = OnceLock::new();

/// The library to load: `ORT_DYLIB_PATH` when a user points elsewhere, else the built-in one.
pub fn dylib_path() -> PathBuf {
    std::env::var_os("ORT_DYLIB_PATH").map(PathBuf::from).unwrap_or_else(|| PathBuf::from(BUILT_IN_DYLIB))
}

/// The process-wide environment, created on first use.
pub fn environment() -> Result<&'static ort::environment::Environment, EngineError> {
    let path = dylib_path();
    let env = ENVIRONMENT.get_or_init(|| {
        if !path.exists() {
            return Err("file does not exist (run scripts/setup.sh, or set ORT_DYLIB_PATH)".to_string());
        }
        let env = ort::init_from(&path).map_err(|e| e.to_string())?.with_name("rpf").build().map_err(|e| e.to_string())?;
        tracing::info!(dylib = %path.display(), "ONNX Runtime loaded");
        Ok(env)
    });
    env.as_ref().map_err(|reason| EngineError::OnnxRuntimeLoad { path: path.display().to_string(), reason: reason.clone() })
}

/// Loads ONNX Runtime (once per process) and says from where.
pub fn init_onnx_runtime() -> Result<OnnxRuntimeInfo, EngineError> {
    environment()?;
    Ok(OnnxRuntimeInfo { dylib: dylib_path() })
}

/// Opens a model with `intra_threads` threads, naming the file in every error.
/// Intra-op threads do not spin between runs: rpf alternates several sessions
/// in one process (detector, keypoints, ReID), and on a small robot computer a
/// spinning pool of one session steals the cores the next session needs.
pub fn load_session(path: &Path, intra_threads: usize) -> Result<ort::session::Session, EngineError> {
    let mut builder = session_builder(path, intra_threads)?;
    builder.commit_from_file(path).map_err(session_err(path, "not a loadable ONNX model"))
}

/// As [`load_session`], with the model's 4-D inputs free in H and W
/// ([`crate::onnx_shape::free_spatial_dims`]): a fully convolutional model then runs at
/// any size its strides divide, not only the one it was exported at. Also returns the
/// first 4-D input's shape as the file declared it.
pub fn load_session_free_spatial_dims(path: &Path, intra_threads: usize) -> Result<(ort::session::Session, [i64; 4]), EngineError> {
    let mut builder = session_builder(path, intra_threads)?;
    let err = |reason: String| EngineError::Model { path: path.display().to_string(), reason };
    let bytes = std::fs::read(path).map_err(|e| err(format!("cannot read: {e}")))?;
    let freed = crate::onnx_shape::free_spatial_dims(&bytes).map_err(|e| err(format!("cannot free its input's H and W: {e}")))?;
    let session = builder.commit_from_memory(&freed.bytes).map_err(session_err(path, "not a loadable ONNX model once its input's H and W were freed"))?;
    Ok((session, freed.declared_image_shape))
}

fn session_err<'a>(path: &'a Path, what: &'static str) -> impl Fn(ort::Error) -> EngineError + 'a {
    move |source| EngineError::Session { path: path.display().to_string(), what, source }
}

/// A builder for `path` (which must exist) with `intra_threads` threads that do not spin.
fn session_builder(path: &Path, intra_threads: usize) -> Result<ort::session::builder::SessionBuilder, EngineError> {
    let env = environment()?;
    if !path.exists() {
        return Err(EngineError::Model { path: path.display().to_string(), reason: "file not found".into() });
    }
    let builder = ort::session::Session::builder(env).map_err(session_err(path, "no session builder"))?;
    // These hand the builder back in their error; only the error is kept.
    let builder = builder.with_intra_threads(intra_threads).map_err(|e| session_err(path, "setting the thread count")(e.into()))?;
    builder.with_intra_op_spinning(false).map_err(|e| session_err(path, "setting the thread spinning")(e.into()))
}
