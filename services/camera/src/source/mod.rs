//! Frame sources. Every source says at open time what it is (size, rate,
//! length) and fails then, naming itself, if it cannot be read.

mod image_folder;
mod mot;
mod v4l2;
mod video;

use std::path::{Path, PathBuf};

use crate::config::CameraConfig;

pub use image_folder::ImageFolderSource;
pub use mot::MotSource;
pub use v4l2::V4l2Source;
pub use video::VideoSource;

/// What failed underneath a source error (a file, a decoder, a device).
pub type Cause = Box<dyn std::error::Error + Send + Sync>;

#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    #[error("source {source_name}: {reason}")]
    Open {
        source_name: String,
        reason: String,
        #[source]
        cause: Option<Cause>,
    },
    #[error("source {source_name}, frame {index}: {reason}")]
    Read {
        source_name: String,
        index: u64,
        reason: String,
        #[source]
        cause: Option<Cause>,
    },
}

impl SourceError {
    /// The source cannot be used, for a reason rpf found itself.
    pub(crate) fn open(source: impl std::fmt::Display, reason: impl std::fmt::Display) -> Self {
        SourceError::Open { source_name: source.to_string(), reason: reason.to_string(), cause: None }
    }
    /// The source cannot be used: `what` failed, because of `cause`.
    pub(crate) fn open_because(source: impl std::fmt::Display, what: &str, cause: impl Into<Cause>) -> Self {
        SourceError::Open { source_name: source.to_string(), reason: what.to_string(), cause: Some(cause.into()) }
    }
    /// Frame `index` cannot be read, for a reason rpf found itself (ffmpeg's own words included).
    pub(crate) fn read(source: impl std::fmt::Display, index: u64, reason: impl std::fmt::Display) -> Self {
        SourceError::Read { source_name: source.to_string(), index, reason: reason.to_string(), cause: None }
    }
    /// Frame `index` cannot be read: `what` failed, because of `cause`.
    pub(crate) fn read_because(source: impl std::fmt::Display, index: u64, what: &str, cause: impl Into<Cause>) -> Self {
        SourceError::Read { source_name: source.to_string(), index, reason: what.to_string(), cause: Some(cause.into()) }
    }
}

/// What kind of source a `source` string names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SourceSpec {
    Video(PathBuf),
    /// A MOTChallenge sequence folder (`seqinfo.ini` + `img1/`).
    Mot(PathBuf),
    ImageFolder(PathBuf),
    V4l2(PathBuf),
}

impl SourceSpec {
    pub fn parse(source: &str) -> Result<SourceSpec, SourceError> {
        if let Some(dev) = source.strip_prefix("v4l2:") {
            return Ok(SourceSpec::V4l2(dev.into()));
        }
        if source.starts_with("/dev/video") {
            return Ok(SourceSpec::V4l2(source.into()));
        }
        let path = Path::new(source);
        let meta = std::fs::metadata(path).map_err(|e| SourceError::open_because(source, "cannot read it", e))?;
        if meta.is_dir() {
            if path.join("seqinfo.ini").is_file() {
                Ok(SourceSpec::Mot(path.into()))
            } else {
                Ok(SourceSpec::ImageFolder(path.into()))
            }
        } else {
            Ok(SourceSpec::Video(path.into()))
        }
    }
}

/// A source's fixed properties.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceInfo {
    pub description: String,
    pub width: u32,
    pub height: u32,
    pub fps: f64,
    /// Number of frames, when the source knows it.
    pub frames: Option<u64>,
    /// A live device: frames come at the device's own rate.
    pub live: bool,
}

/// Pixels as the source has them: decoded RGB, or a JPEG file's bytes.
#[derive(Debug, Clone, PartialEq)]
pub enum Pixels {
    Rgb { width: u32, height: u32, data: Vec<u8> },
    Jpeg { width: u32, height: u32, data: Vec<u8> },
}

#[derive(Debug, Clone, PartialEq)]
pub struct SourceFrame {
    /// Index in the source (restarts at 0 on loop).
    pub index: u64,
    /// Index in this run (never restarts): the pacing schedule's clock.
    pub index_in_run: u64,
    pub pixels: Pixels,
}

/// A source of frames, read on a thread of its own.
pub trait FrameSource: Send {
    fn info(&self) -> &SourceInfo;
    /// The next frame, `None` at the end.
    fn next_frame(&mut self) -> Result<Option<Pixels>, SourceError>;
    /// Back to the first frame (file sources).
    fn rewind(&mut self) -> Result<(), SourceError>;
}

/// Opens the source `spec` names.
pub fn open_source(spec: &SourceSpec, config: &CameraConfig) -> Result<Box<dyn FrameSource>, SourceError> {
    Ok(match spec {
        SourceSpec::Video(p) => Box::new(VideoSource::open(p)?),
        SourceSpec::Mot(p) => Box::new(MotSource::open(p)?),
        SourceSpec::ImageFolder(p) => Box::new(ImageFolderSource::open(p, config.fps.unwrap_or(10.0))?),
        SourceSpec::V4l2(p) => Box::new(V4l2Source::open(p, config.v4l2_width, config.v4l2_height, config.fps.unwrap_or(30.0))?),
    })
}

/// Reads frames on a dedicated thread (decoding is blocking work) into a
/// small channel; the channel's bound makes a slow consumer slow the reader.
pub fn spawn_reader(
    mut source: Box<dyn FrameSource>,
    loop_playback: bool,
    max_frames: Option<u64>,
) -> tokio::sync::mpsc::Receiver<Result<SourceFrame, SourceError>> {
    let (tx, rx) = tokio::sync::mpsc::channel(2);
    std::thread::Builder::new()
        .name("camera-reader".into())
        .spawn(move || {
            let mut index = 0u64;
            let mut index_in_run = 0u64;
            while max_frames.is_none_or(|m| index_in_run < m) {
                let next = match source.next_frame() {
                    Ok(Some(p)) => Ok(p),
                    Ok(None) if loop_playback && index > 0 => {
                        if let Err(e) = source.rewind() {
                            let _ = tx.blocking_send(Err(e));
                            return;
                        }
                        index = 0;
                        continue;
                    }
                    Ok(None) => return,
                    Err(e) => Err(e),
                };
                let failed = next.is_err();
                let item = next.map(|pixels| SourceFrame { index, index_in_run, pixels });
                if tx.blocking_send(item).is_err() || failed {
                    return;
                }
                index += 1;
                index_in_run += 1;
            }
        })
        .expect("spawn camera reader thread");
    rx
}
