//! A V4L2 camera (`/dev/videoN`), captured by ffmpeg's v4l2 input.

use std::path::Path;

use super::video::FfmpegPipe;
use super::{FrameSource, Pixels, SourceError, SourceInfo};

pub struct V4l2Source {
    info: SourceInfo,
    pipe: FfmpegPipe,
}

impl V4l2Source {
    pub fn open(device: &Path, width: u32, height: u32, fps: f64) -> Result<V4l2Source, SourceError> {
        let desc = device.display().to_string();
        if let Err(e) = std::fs::metadata(device) {
            return Err(SourceError::open_because(&desc, "camera device not available", e));
        }
        let args = vec![
            "-f".into(),
            "v4l2".into(),
            "-framerate".into(),
            format!("{fps}"),
            "-video_size".into(),
            format!("{width}x{height}"),
            "-i".into(),
            desc.clone(),
        ];
        let mut pipe = FfmpegPipe::new(desc.clone(), args, width, height);
        // Start now so an unusable device fails at open, not at the first frame.
        pipe.start()?;
        Ok(V4l2Source { info: SourceInfo { description: desc, width, height, fps, frames: None, live: true }, pipe })
    }
}

impl FrameSource for V4l2Source {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn next_frame(&mut self) -> Result<Option<Pixels>, SourceError> {
        self.pipe.next()
    }

    fn rewind(&mut self) -> Result<(), SourceError> {
        Ok(())
    }
}
