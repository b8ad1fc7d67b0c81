//! The annotated video of a run: every track's box with its id (white), the
//! target's box thick in its lifecycle state's colour (the colours of
//! `confidence.png`), the ground truth (if known) as a thin cyan box, and a
//! header line with frame, state, confidence and weight version. Frames are
//! piped as raw RGB into ffmpeg and encoded as H.264.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};

use rpf_proto::BBox;

use crate::frame_state::FrameState;
use crate::plots::state_colour;

#[derive(Debug, thiserror::Error)]
pub enum VideoError {
    #[error("creating the folder of {path}")]
    Folder {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("starting ffmpeg for {path} (install ffmpeg: scripts/setup.sh does)")]
    Spawn {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("writing {path} (ffmpeg exit {exit:?})")]
    Write {
        path: PathBuf,
        exit: Option<std::process::ExitStatus>,
        #[source]
        source: std::io::Error,
    },
    #[error("waiting for ffmpeg on {path}")]
    Wait {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("ffmpeg failed on {path}: {stderr}")]
    Ffmpeg { path: PathBuf, stderr: String },
    #[error("{path}: frame is {got} bytes, {width}x{height} RGB is {want}")]
    FrameSize { path: PathBuf, got: usize, want: usize, width: u32, height: u32 },
}

/// What to draw on one frame.
#[derive(Debug, Clone, Default)]
pub struct Annotation<'a> {
    pub frame: u64,
    /// Every track: (id, box).
    pub tracks: &'a [(u64, BBox)],
    pub target_track: Option<u64>,
    pub target_box: Option<BBox>,
    pub state: FrameState,
    pub confidence: f32,
    pub weights_version: u64,
    pub ground_truth: Option<BBox>,
    /// Each track's target confidence, drawn beside its id (empty: ids only).
    pub scores: &'a [(u64, f32)],
}

const WHITE: [u8; 3] = [255, 255, 255];
const CYAN: [u8; 3] = [0, 220, 255];
const HEADER: [u8; 3] = [20, 20, 20];

/// An RGB frame being drawn on.
struct Canvas<'a> {
    width: i64,
    height: i64,
    data: &'a mut [u8],
}

impl Canvas<'_> {
    fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && x < self.width && y < self.height {
            let i = ((y * self.width + x) * 3) as usize;
            self.data[i..i + 3].copy_from_slice(&c);
        }
    }

    fn fill(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: [u8; 3]) {
        for y in y0.max(0)..y1.min(self.height) {
            for x in x0.max(0)..x1.min(self.width) {
                self.put(x, y, c);
            }
        }
    }

    fn rect(&mut self, b: &BBox, thickness: i64, c: [u8; 3]) {
        let (x0, y0) = (b.x.round() as i64, b.y.round() as i64);
        let (x1, y1) = ((b.x + b.w).round() as i64, (b.y + b.h).round() as i64);
        self.fill(x0, y0, x1, y0 + thickness, c);
        self.fill(x0, y1 - thickness, x1, y1, c);
        self.fill(x0, y0, x0 + thickness, y1, c);
        self.fill(x1 - thickness, y0, x1, y1, c);
    }

    /// 8×8 bitmap text (ASCII), `scale` pixels per font pixel, on a dark background.
    fn text(&mut self, x: i64, y: i64, s: &str, scale: i64, c: [u8; 3]) {
        let w = 8 * scale * s.chars().count() as i64;
        self.fill(x - 1, y - 1, x + w + 1, y + 8 * scale + 1, HEADER);
        for (i, ch) in s.chars().enumerate() {
            let glyph = font8x8::legacy::BASIC_LEGACY.get(ch as usize).copied().unwrap_or(font8x8::legacy::NOTHING_TO_DISPLAY);
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..8 {
                    if bits >> col & 1 == 1 {
                        let (px, py) = (x + (i as i64 * 8 + col) * scale, y + row as i64 * scale);
                        self.fill(px, py, px + scale, py + scale, c);
                    }
                }
            }
        }
    }
}

/// A track's id, with its confidence when known.
fn track_label(id: u64, scores: &[(u64, f32)]) -> String {
    match scores.iter().find(|(t, _)| *t == id) {
        Some((_, s)) => format!("{id} {s:.2}"),
        None => id.to_string(),
    }
}

/// Draw `a` onto an RGB frame of `width`×`height`.
pub fn annotate(data: &mut [u8], width: u32, height: u32, a: &Annotation) {
    let mut c = Canvas { width: width as i64, height: height as i64, data };
    let scale = if width >= 1000 { 2 } else { 1 };
    if let Some(gt) = &a.ground_truth {
        c.rect(gt, 1, CYAN);
    }
    for (id, b) in a.tracks {
        if Some(*id) == a.target_track {
            continue;
        }
        c.rect(b, 1, WHITE);
        c.text(b.x as i64 + 2, b.y as i64 + 2, &track_label(*id, a.scores), scale, WHITE);
    }
    let colour = state_colour(a.state).0;
    if let Some(b) = a.target_box.or_else(|| a.tracks.iter().find(|(id, _)| Some(*id) == a.target_track).map(|(_, b)| *b)) {
        c.rect(&b, 3, colour);
        let label = match a.target_track {
            Some(id) => format!("TARGET {}", track_label(id, a.scores)),
            None => "TARGET".into(),
        };
        c.text(b.x as i64 + 4, (b.y as i64 - 10 * scale).max(0), &label, scale, colour);
    }
    let header = format!("frame {}  {}  conf {:.2}  weights v{}", a.frame, a.state, a.confidence, a.weights_version);
    let big = (header.len() as i64 * 16 + 8) <= width as i64;
    c.text(4, 4, &header, if big { 2 } else { 1 }, colour);
}

/// Frames in, an H.264 file out (ffmpeg on a pipe).
pub struct VideoWriter {
    child: Child,
    stdin: Option<ChildStdin>,
    path: PathBuf,
    width: u32,
    height: u32,
    pub frames: u64,
}

impl VideoWriter {
    pub fn create(path: &Path, width: u32, height: u32, fps: f64) -> Result<VideoWriter, VideoError> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| VideoError::Folder { path: path.into(), source })?;
        }
        let mut child = Command::new("ffmpeg")
            .args(["-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", &format!("{width}x{height}")])
            .args(["-r", &format!("{fps}"), "-i", "-", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2"])
            .args(["-c:v", "libx264", "-preset", "veryfast", "-crf", "23", "-pix_fmt", "yuv420p", "-movflags", "+faststart"])
            .arg(path)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|source| VideoError::Spawn { path: path.into(), source })?;
        let stdin = child.stdin.take();
        Ok(VideoWriter { child, stdin, path: path.into(), width, height, frames: 0 })
    }

    pub fn write(&mut self, rgb: &[u8]) -> Result<(), VideoError> {
        let want = (self.width * self.height * 3) as usize;
        if rgb.len() != want {
            return Err(VideoError::FrameSize { path: self.path.clone(), got: rgb.len(), want, width: self.width, height: self.height });
        }
        let stdin = self.stdin.as_mut().expect("open until finish");
        if let Err(source) = stdin.write_all(rgb) {
            // ffmpeg died: its stderr says why.
            drop(self.stdin.take());
            let exit = self.child.try_wait().ok().flatten();
            return Err(VideoError::Write { path: self.path.clone(), exit, source });
        }
        self.frames += 1;
        Ok(())
    }

    /// Close the pipe and wait for ffmpeg to write the file.
    pub fn finish(mut self) -> Result<PathBuf, VideoError> {
        drop(self.stdin.take());
        let out = self.child.wait_with_output().map_err(|source| VideoError::Wait { path: self.path.clone(), source })?;
        if !out.status.success() {
            return Err(VideoError::Ffmpeg { path: self.path.clone(), stderr: String::from_utf8_lossy(&out.stderr).trim().to_string() });
        }
        Ok(self.path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boxes_and_text_land_where_asked() {
        let (w, h) = (200u32, 120u32);
        let mut data = vec![0u8; (w * h * 3) as usize];
        let tracks = [(3u64, BBox { x: 20.0, y: 40.0, w: 30.0, h: 60.0 }), (7, BBox { x: 120.0, y: 40.0, w: 30.0, h: 60.0 })];
        let a = Annotation { frame: 5, tracks: &tracks, target_track: Some(7), state: FrameState::Tracking, confidence: 0.8, ..Default::default() };
        annotate(&mut data, w, h, &a);
        let px = |x: u32, y: u32| -> [u8; 3] {
            let i = ((y * w + x) * 3) as usize;
            [data[i], data[i + 1], data[i + 2]]
        };
        // Target box: thick, tracking green; other track: thin white; inside untouched.
        assert_eq!(px(121, 99), state_colour(FrameState::Tracking).0);
        assert_eq!(px(20, 70), WHITE);
        assert_eq!(px(35, 90), [0, 0, 0]);
        // The header has lit pixels in the state's colour.
        let lit = (4..20).flat_map(|y| (4..200).map(move |x| (x, y))).filter(|&(x, y)| px(x, y) == state_colour(FrameState::Tracking).0).count();
        assert!(lit > 50, "{lit} header pixels");
    }
}
