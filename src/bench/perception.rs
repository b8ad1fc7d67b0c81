//! Perception speed on real frames: the demo video (640×360) and PETS09 (768×576).

use std::process::ExitCode;
use std::time::Instant;

use rpf_camera::CameraConfig;
use rpf_perception::{DetectorInput, Perception, PerceptionConfig, YoloxDetector};
use rpf_proto::stats::percentile;

#[derive(Debug, Clone, clap::Args)]
pub struct PerceptionBenchArgs {
    #[arg(long, default_value = "../shared/data/demo/zed_following.mp4")]
    pub video: String,
    #[arg(long, default_value = "../shared/data/pets09_s2l1")]
    pub mot: String,
    /// Frames per source.
    #[arg(long, default_value_t = 60)]
    pub frames: usize,
    /// ONNX Runtime intra-op threads.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// A second BlazePose model timed on the same persons, right after the default
    /// one (issue #15: lite against full), with the ratio.
    #[arg(long, default_value = "../shared/models/blazepose_landmark_lite_world.onnx")]
    pub peer_keypoint_model: String,
    /// Time the default keypoint model alone.
    #[arg(long)]
    pub no_peer: bool,
    /// Skip the whole-frame comparison of pose reuse off and on.
    #[arg(long)]
    pub no_reuse: bool,
    /// Pose reuse timed against none: a pose carried for at most this many frames…
    #[arg(long, default_value_t = 2)]
    pub reuse_frames: u32,
    /// …to a box overlapping the previous frame's by at least this IoU.
    #[arg(long, default_value_t = 0.7)]
    pub reuse_iou: f32,
    /// The size the detector runs frames at (default: the config default's). The other
    /// size is timed on the same frame right after it, with the ratio.
    #[arg(long, value_enum)]
    pub detector_input: Option<DetectorInput>,
    #[arg(long)]
    pub json: bool,
}

struct Row {
    source: String,
    size: (u32, u32),
    detect: Vec<f64>,
    /// The detector at the other input size, on the same frames.
    detect_other: Vec<f64>,
    /// The size the configured detector ran this source at.
    run_size: (usize, usize),
    keypoints: Vec<f64>,
    peer: Vec<f64>,
}

fn measure(
    p: &mut Perception,
    mut peer: Option<&mut rpf_perception::BlazePose>,
    other: &mut YoloxDetector,
    source: &str,
    frames: usize,
) -> anyhow::Result<Row> {
    let mut src = rpf_camera::open_configured_source(&CameraConfig { source: source.into(), ..CameraConfig::default() })?;
    let size = (src.info().width, src.info().height);
    let run_size = p.detector.run_size_for(size.0 as usize, size.1 as usize).0;
    let (mut detect, mut detect_other, mut keypoints, mut peer_ms) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    // One warm-up frame, then the measured ones.
    for i in 0..=frames {
        let Some(px) = src.next_frame()? else { break };
        let img = crate::detect::to_rgb(px)?;
        let t = Instant::now();
        let boxes = p.detector.detect(&img)?;
        let d = t.elapsed().as_secs_f64() * 1e3;
        let t = Instant::now();
        other.detect(&img)?;
        let d_other = t.elapsed().as_secs_f64() * 1e3;
        let (mut per_person, mut per_person_peer) = (Vec::new(), Vec::new());
        for b in boxes.iter().filter(|b| b.score >= p.config.keypoint_min_score && b.y2 - b.y1 >= p.config.keypoint_min_height) {
            let t = Instant::now();
            p.keypoints.landmarks(&img, b)?;
            per_person.push(t.elapsed().as_secs_f64() * 1e3);
            if let Some(q) = peer.as_deref_mut() {
                let t = Instant::now();
                q.landmarks(&img, b)?;
                per_person_peer.push(t.elapsed().as_secs_f64() * 1e3);
            }
        }
        if i > 0 {
            detect.push(d);
            detect_other.push(d_other);
            keypoints.extend(per_person);
            peer_ms.extend(per_person_peer);
        }
    }
    Ok(Row { source: source.into(), size, detect, detect_other, run_size, keypoints, peer: peer_ms })
}

/// Whole frames (detection, then keypoints, parts and orientation of every person), pose reuse
/// off against the config's reuse, the two alternating on the same decoded frame.
struct FrameRow {
    off: Vec<f64>,
    on: Vec<f64>,
    reused: usize,
    computed: usize,
}

fn measure_frames(off: &mut Perception, on: &mut Perception, source: &str, frames: usize) -> anyhow::Result<FrameRow> {
    let mut src = rpf_camera::open_configured_source(&CameraConfig { source: source.into(), ..CameraConfig::default() })?;
    let mut row = FrameRow { off: Vec::new(), on: Vec::new(), reused: 0, computed: 0 };
    for i in 0..=frames {
        let Some(px) = src.next_frame()? else { break };
        let img = crate::detect::to_rgb(px)?;
        let t = Instant::now();
        off.process(&img, i as u64)?;
        let a = t.elapsed().as_secs_f64() * 1e3;
        let t = Instant::now();
        let d = on.process(&img, i as u64)?;
        let b = t.elapsed().as_secs_f64() * 1e3;
        if i > 0 {
            row.off.push(a);
            row.on.push(b);
            row.reused += d.persons.iter().filter(|p| p.keypoint_status == rpf_proto::KeypointStatus::Reused).count();
            row.computed += d.persons.iter().filter(|p| p.keypoint_status == rpf_proto::KeypointStatus::Computed).count();
        }
    }
    Ok(row)
}

pub fn run(args: PerceptionBenchArgs) -> anyhow::Result<ExitCode> {
    let defaults = PerceptionConfig::default();
    let config = PerceptionConfig { intra_threads: args.threads, detector_input: args.detector_input.unwrap_or(defaults.detector_input), ..defaults };
    let mut p = Perception::load(&config)?;
    let other_input = match config.detector_input {
        DetectorInput::Model => DetectorInput::Fitted,
        DetectorInput::Fitted => DetectorInput::Model,
    };
    let mut other =
        YoloxDetector::load_with(std::path::Path::new(&config.detector_model), config.intra_threads, config.score_floor, config.nms_iou, other_input)?;
    let mut peer = (!args.no_peer).then(|| rpf_perception::BlazePose::load(std::path::Path::new(&args.peer_keypoint_model), args.threads)).transpose()?;
    if let Some(q) = peer.as_mut() {
        q.margin = config.keypoint_margin;
    }
    let rows = [measure(&mut p, peer.as_mut(), &mut other, &args.video, args.frames)?, measure(&mut p, peer.as_mut(), &mut other, &args.mot, args.frames)?];
    println!("perception, {} intra-op threads, {} frames per source, keypoints {}", args.threads, args.frames, config.keypoint_model);
    println!("{:<44} {:>9} {:>11} {:>11} {:>9} {:>13} {:>13}", "SOURCE", "SIZE", "DET p50 ms", "DET p99 ms", "PERSONS", "KP p50 ms/p", "KP p99 ms/p");
    for r in &rows {
        println!(
            "{:<44} {:>9} {:>11.1} {:>11.1} {:>9} {:>13.1} {:>13.1}",
            r.source,
            format!("{}x{}", r.size.0, r.size.1),
            percentile(r.detect.clone(), 50.0),
            percentile(r.detect.clone(), 99.0),
            r.keypoints.len(),
            percentile(r.keypoints.clone(), 50.0),
            percentile(r.keypoints.clone(), 99.0)
        );
    }
    println!("detector input {:?} against {:?} on the same frames, right after it:", config.detector_input, other_input);
    println!("{:<44} {:>9} {:>13} {:>13} {:>15}", "SOURCE", "RUN SIZE", "DET p50 ms", "OTHER p50 ms", "DET/OTHER med");
    for r in &rows {
        let ratios: Vec<f64> = r.detect.iter().zip(&r.detect_other).map(|(a, b)| a / b).collect();
        println!(
            "{:<44} {:>9} {:>13.1} {:>13.1} {:>15.2}",
            r.source,
            format!("{}x{}", r.run_size.0, r.run_size.1),
            percentile(r.detect.clone(), 50.0),
            percentile(r.detect_other.clone(), 50.0),
            percentile(ratios, 50.0)
        );
    }
    let mut frame_rows = Vec::new();
    if !args.no_reuse {
        let mut off = Perception::load(&PerceptionConfig { pose_reuse_frames: 0, ..config.clone() })?;
        let mut on = Perception::load(&PerceptionConfig { pose_reuse_frames: args.reuse_frames, pose_reuse_iou: args.reuse_iou, ..config.clone() })?;
        for source in [&args.video, &args.mot] {
            frame_rows.push((source.clone(), measure_frames(&mut off, &mut on, source, args.frames)?));
        }
        println!("whole frames, pose reuse off against on (at most {} frames, IoU ≥ {}), alternating per frame:", args.reuse_frames, args.reuse_iou);
        println!("{:<44} {:>13} {:>13} {:>15} {:>14}", "SOURCE", "OFF p50 ms", "ON p50 ms", "ON/OFF median", "POSES REUSED");
        for (source, r) in &frame_rows {
            let ratios: Vec<f64> = r.on.iter().zip(&r.off).map(|(a, b)| a / b).collect();
            println!(
                "{:<44} {:>13.1} {:>13.1} {:>15.2} {:>9} of {}",
                source,
                percentile(r.off.clone(), 50.0),
                percentile(r.on.clone(), 50.0),
                percentile(ratios, 50.0),
                r.reused,
                r.reused + r.computed
            );
        }
    }
    let all_peer: Vec<f64> = rows.iter().flat_map(|r| r.peer.clone()).collect();
    if !all_peer.is_empty() {
        let all_kp: Vec<f64> = rows.iter().flat_map(|r| r.keypoints.clone()).collect();
        let ratios: Vec<f64> = all_kp.iter().zip(&all_peer).map(|(a, b)| a / b).collect();
        println!(
            "peer keypoints {}: p50 {:.1} ms per person (default {:.1}); default / peer per person, median {:.2}",
            args.peer_keypoint_model,
            percentile(all_peer.clone(), 50.0),
            percentile(all_kp, 50.0),
            percentile(ratios, 50.0)
        );
    }
    if args.json {
        let all_kp: Vec<f64> = rows.iter().flat_map(|r| r.keypoints.clone()).collect();
        let all_det: Vec<f64> = rows.iter().flat_map(|r| r.detect.clone()).collect();
        let v = serde_json::json!({
            "detect_ms_p50": percentile(all_det.clone(), 50.0),
            "detect_ms_p99": percentile(all_det, 99.0),
            "keypoints_ms_per_person_p50": percentile(all_kp.clone(), 50.0),
            "keypoints_ms_per_person_p99": percentile(all_kp, 99.0),
            "detect_ms_p50_640x360": percentile(rows[0].detect.clone(), 50.0),
            "detect_ms_p50_768x576": percentile(rows[1].detect.clone(), 50.0),
            "detector_input": config.detector_input,
            "other_detector_input": other_input,
            "other_detect_ms_p50_640x360": percentile(rows[0].detect_other.clone(), 50.0),
            "other_detect_ms_p50_768x576": percentile(rows[1].detect_other.clone(), 50.0),
            "threads": args.threads,
            "peer_keypoints_ms_per_person_p50": (!all_peer.is_empty()).then(|| percentile(all_peer.clone(), 50.0)),
            "frame_ms_p50_reuse_off": frame_rows.iter().map(|(s, r)| (s.clone(), percentile(r.off.clone(), 50.0))).collect::<std::collections::BTreeMap<_, _>>(),
            "frame_ms_p50_reuse_on": frame_rows.iter().map(|(s, r)| (s.clone(), percentile(r.on.clone(), 50.0))).collect::<std::collections::BTreeMap<_, _>>(),
        });
        println!("{v}");
    }
    Ok(ExitCode::SUCCESS)
}
