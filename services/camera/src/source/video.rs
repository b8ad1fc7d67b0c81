//! Video files, decoded by an `ffmpeg` child process into raw RGB on a pipe.
//! (The ffmpeg command line is the most portable decoder on a robot: every
//! codec Debian's ffmpeg has, no build-time bindings.)

use std::io::Read;
use std::path::Path;
use std::process::{Child, ChildStdout, Command, Stdio};

use super::{FrameSource, Pixels, SourceError, SourceInfo};

/// An ffmpeg child writing `width * height * 3`-byte RGB frames to stdout.
pub(crate) struct FfmpegPipe {
    args: Vec<String>,
    description: String,
    frame_bytes: usize,
    width: u32,
    height: u32,
    child: Option<(Child, ChildStdout)>,
    read: u64,
}

impl FfmpegPipe {
    /// `input_args` go before the output options (`-f rawvideo -pix_fmt rgb24 pipe:1`).
    pub(crate) fn new(description: String, input_args: Vec<String>, width: u32, height: u32) -> Self {
        FfmpegPipe { args: input_args, description, frame_bytes: width as usize * height as usize * 3, width, height, child: None, read: 0 }
    }

    pub(crate) fn start(&mut self) -> Result<(), SourceError> {
        self.stop();
        let mut cmd = Command::new("ffmpeg");
        cmd.args(["-nostdin", "-hide_banner", "-loglevel", "error"])
            .args(&self.args)
            .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "pipe:1"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        let mut child = cmd.spawn().map_err(|e| SourceError::open_because(&self.description, "cannot run ffmpeg (scripts/setup.sh installs it)", e))?;
        let stdout = child.stdout.take().expect("piped stdout");
        self.child = Some((child, stdout));
        self.read = 0;
        Ok(())
    }

    fn stop(&mut self) {
        if let Some((mut child, _)) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }

    /// The ffmpeg's error output after it exits, for error messages.
    fn finish(&mut self) -> Result<(), String> {
        let Some((mut child, _)) = self.child.take() else { return Ok(()) };
        let mut err = String::new();
        if let Some(mut stderr) = child.stderr.take() {
            let _ = stderr.read_to_string(&mut err);
        }
        let status = child.wait().map_err(|e| format!("waiting for ffmpeg: {e}"))?;
        if status.success() {
            Ok(())
        } else {
            Err(format!("ffmpeg exited with {status}: {}", err.trim()))
        }
    }

    pub(crate) fn next(&mut self) -> Result<Option<Pixels>, SourceError> {
        if self.child.is_none() {
            self.start()?;
        }
        let index = self.read;
        let (_, stdout) = self.child.as_mut().expect("started");
        let mut data = vec![0u8; self.frame_bytes];
        let mut filled = 0;
        while filled < data.len() {
            match stdout.read(&mut data[filled..]) {
                Ok(0) => break,
                Ok(n) => filled += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(SourceError::read_because(&self.description, index, "reading ffmpeg's output", e)),
            }
        }
        if filled == 0 {
            // End of stream: clean only if ffmpeg says so.
            return match self.finish() {
                Ok(()) if index > 0 => Ok(None),
                Ok(()) => Err(SourceError::open(&self.description, "ffmpeg decoded no frames")),
                Err(reason) => Err(SourceError::read(&self.description, index, reason)),
            };
        }
        if filled < data.len() {
            let reason = self.finish().err().unwrap_or_default();
            return Err(SourceError::read(&self.description, index, format!("truncated frame ({filled} of {} bytes) {reason}", data.len())));
        }
        self.read += 1;
        Ok(Some(Pixels::Rgb { width: self.width, height: self.height, data }))
    }
}

impl Drop for FfmpegPipe {
    fn drop(&mut self) {
        self.stop();
    }
}

pub struct VideoSource {
    info: SourceInfo,
    pipe: FfmpegPipe,
}

#[derive(serde::Deserialize)]
struct Probe {
    #[serde(default)]
    streams: Vec<ProbeStream>,
}

#[derive(serde::Deserialize)]
struct ProbeStream {
    width: Option<u32>,
    height: Option<u32>,
    r_frame_rate: Option<String>,
    avg_frame_rate: Option<String>,
    nb_frames: Option<String>,
}

fn parse_rate(r: &str) -> Option<f64> {
    let (n, d) = r.split_once('/').unwrap_or((r, "1"));
    let (n, d): (f64, f64) = (n.parse().ok()?, d.parse().ok()?);
    (d > 0.0 && n > 0.0).then_some(n / d)
}

impl VideoSource {
    pub fn open(path: &Path) -> Result<VideoSource, SourceError> {
        let desc = path.display().to_string();
        let out = Command::new("ffprobe")
            .args(["-v", "error", "-select_streams", "v:0", "-show_entries"])
            .arg("stream=width,height,r_frame_rate,avg_frame_rate,nb_frames")
            .args(["-of", "json"])
            .arg(path)
            .output()
            .map_err(|e| SourceError::open_because(&desc, "cannot run ffprobe (scripts/setup.sh installs it)", e))?;
        if !out.status.success() {
            return Err(SourceError::open(&desc, format!("not a readable video: {}", String::from_utf8_lossy(&out.stderr).trim())));
        }
        let probe: Probe = serde_json::from_slice(&out.stdout).map_err(|e| SourceError::open_because(&desc, "unexpected ffprobe output", e))?;
        let s = probe.streams.first().ok_or_else(|| SourceError::open(&desc, "no video stream"))?;
        let (Some(width), Some(height)) = (s.width, s.height) else {
            return Err(SourceError::open(&desc, "video stream without a frame size"));
        };
        let fps = [&s.avg_frame_rate, &s.r_frame_rate]
            .into_iter()
            .flatten()
            .find_map(|r| parse_rate(r))
            .ok_or_else(|| SourceError::open(&desc, "video stream without a frame rate"))?;
        let frames = s.nb_frames.as_deref().and_then(|n| n.parse().ok());
        let pipe = FfmpegPipe::new(desc.clone(), vec!["-i".into(), path.display().to_string()], width, height);
        Ok(VideoSource { info: SourceInfo { description: desc, width, height, fps, frames, live: false }, pipe })
    }
}

impl FrameSource for VideoSource {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn next_frame(&mut self) -> Result<Option<Pixels>, SourceError> {
        self.pipe.next()
    }

    fn rewind(&mut self) -> Result<(), SourceError> {
        self.pipe.start()
    }
}

#[cfg(test)]
mod tests {
    use super::parse_rate;

    #[test]
    fn frame_rates_parse() {
        assert_eq!(parse_rate("10/1"), Some(10.0));
        assert_eq!(parse_rate("30000/1001").map(|r| (r * 1000.0).round()), Some(29970.0));
        assert_eq!(parse_rate("0/0"), None);
        assert_eq!(parse_rate("25"), Some(25.0));
    }
}
