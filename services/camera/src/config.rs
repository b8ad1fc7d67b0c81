//! `[camera]` section of the service config.

use serde::{Deserialize, Serialize};

rpf_proto::named_enum! {
    /// How fast frames are published.
    pub enum Pace ("pace") {
        /// At the source's frame rate (a live camera paces itself); old frames may be dropped downstream.
        Realtime = "realtime",
        /// As fast as subscribers take frames: the publisher blocks, nothing is dropped.
        Max = "max",
    }
}

rpf_proto::named_enum! {
    /// Pixel encoding on the wire.
    pub enum FrameEncoding ("encoding") {
        Jpeg = "jpeg",
        Raw = "raw",
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// Video file, MOTChallenge folder, image folder, or V4L2 device (`/dev/video0`).
    pub source: String,
    pub pace: Pace,
    /// Frame rate override; image folders without one play at 10 fps.
    pub fps: Option<f64>,
    /// Start again from the first frame at the end of a file source.
    #[serde(rename = "loop")]
    pub loop_playback: bool,
    pub encoding: FrameEncoding,
    /// Quality of JPEG encoding (pass-through JPEG files keep theirs).
    pub jpeg_quality: u8,
    /// Capture size requested from a V4L2 camera.
    pub v4l2_width: u32,
    pub v4l2_height: u32,
    /// Wait up to this long for a first subscriber before publishing (0 = do not wait).
    pub wait_for_subscribers_s: f64,
    /// Stop after this many frames.
    pub max_frames: Option<u64>,
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            source: "../shared/data/demo/zed_following.mp4".into(),
            pace: Pace::Realtime,
            fps: None,
            loop_playback: false,
            encoding: FrameEncoding::Jpeg,
            jpeg_quality: 90,
            v4l2_width: 640,
            v4l2_height: 480,
            wait_for_subscribers_s: 0.0,
            max_frames: None,
        }
    }
}

/// Command-line overrides of the `[camera]` section.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct CameraOverrides {
    /// Video file, MOT folder, image folder or /dev/videoN.
    #[arg(long)]
    pub source: Option<String>,
    #[arg(long, value_enum)]
    pub pace: Option<Pace>,
    #[arg(long)]
    pub fps: Option<f64>,
    /// Loop file sources.
    #[arg(long = "loop")]
    pub loop_playback: bool,
    #[arg(long, value_enum)]
    pub encoding: Option<FrameEncoding>,
    /// Seconds to wait for a first subscriber.
    #[arg(long, value_name = "SECONDS")]
    pub wait_for_subscribers: Option<f64>,
    #[arg(long)]
    pub max_frames: Option<u64>,
}

impl CameraConfig {
    pub fn apply(&mut self, o: &CameraOverrides) {
        if let Some(s) = &o.source {
            self.source = s.clone();
        }
        if let Some(p) = o.pace {
            self.pace = p;
        }
        if o.fps.is_some() {
            self.fps = o.fps;
        }
        if o.loop_playback {
            self.loop_playback = true;
        }
        if let Some(e) = o.encoding {
            self.encoding = e;
        }
        if let Some(w) = o.wait_for_subscribers {
            self.wait_for_subscribers_s = w;
        }
        if o.max_frames.is_some() {
            self.max_frames = o.max_frames;
        }
    }
}
