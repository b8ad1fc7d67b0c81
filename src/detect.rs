//! `rpf detect`: the YOLOX person detector offline, as MOTChallenge detection lines
//! (`frame,-1,x,y,w,h,score,-1,-1,-1`, 1-based frames), for trackers and evaluations.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use rpf_camera::{CameraConfig, Pixels};
use rpf_perception::{DetectorInput, PerceptionConfig, RgbImage, YoloxDetector};

#[derive(Debug, Clone, clap::Args)]
pub struct DetectArgs {
    /// Video file, MOT folder or image folder.
    #[arg(long)]
    pub source: String,
    #[arg(long)]
    pub out: PathBuf,
    /// YOLOX-format ONNX model.
    #[arg(long, default_value_t = PerceptionConfig::default().detector_model)]
    pub model: String,
    #[arg(long, default_value_t = PerceptionConfig::default().score_floor)]
    pub score_floor: f32,
    #[arg(long, default_value_t = PerceptionConfig::default().nms_iou)]
    pub nms_iou: f32,
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// The size frames run at: the model's square or fitted to the frame (default: the config default's).
    #[arg(long, value_enum)]
    pub input: Option<DetectorInput>,
}

pub fn to_rgb(p: Pixels) -> anyhow::Result<RgbImage> {
    Ok(match p {
        Pixels::Rgb { width, height, data } => RgbImage { width, height, data },
        Pixels::Jpeg { data, .. } => {
            let (width, height, data) = rpf_camera::encoding::decode_jpeg(&data).context("decoding a JPEG frame")?;
            RgbImage { width, height, data }
        }
    })
}

pub fn run(args: DetectArgs) -> anyhow::Result<ExitCode> {
    let input = args.input.unwrap_or(PerceptionConfig::default().detector_input);
    let mut detector = YoloxDetector::load_with(std::path::Path::new(&args.model), args.threads, args.score_floor, args.nms_iou, input)?;
    let config = CameraConfig { source: args.source.clone(), ..CameraConfig::default() };
    let mut source = rpf_camera::open_configured_source(&config)?;
    let total = source.info().frames;
    let mut out = std::io::BufWriter::new(std::fs::File::create(&args.out).with_context(|| format!("creating {}", args.out.display()))?);
    let (start, mut frame, mut boxes) = (Instant::now(), 0u64, 0usize);
    while let Some(pixels) = source.next_frame()? {
        frame += 1;
        let img = to_rgb(pixels)?;
        for b in detector.detect(&img)? {
            boxes += 1;
            writeln!(out, "{frame},-1,{:.3},{:.3},{:.3},{:.3},{:.6},-1,-1,-1", b.x1, b.y1, b.x2 - b.x1, b.y2 - b.y1, b.score)?;
        }
        if frame % 50 == 0 {
            let rate = frame as f64 / start.elapsed().as_secs_f64();
            match total {
                Some(t) => eprintln!("[detect] {frame}/{t} frames, {rate:.1} frames/s"),
                None => eprintln!("[detect] {frame} frames, {rate:.1} frames/s"),
            }
        }
    }
    out.flush()?;
    eprintln!("[detect] {boxes} boxes in {frame} frames written to {}", args.out.display());
    Ok(ExitCode::SUCCESS)
}
