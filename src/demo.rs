//! `rpf demo`: the whole system on the demo video — router, camera,
//! perception, tracker, reid ⇄ trainer, follower — as child processes, with a
//! live monitor; the reid service picks the person nearest the image centre
//! once tracked. Afterwards it writes what the pipeline said about every frame
//! (`frames.jsonl`), the annotated video, one annotated frame as a PNG and the
//! confidence timeline, with the follower's velocity command per frame.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use rpf_evaluation::following_metrics::FrameRecord;
use rpf_evaluation::frame_state::FrameState;

use crate::realtime::{self, FrameView, RunSpec, VideoFrames};

#[derive(Debug, Clone, clap::Args)]
pub struct DemoArgs {
    /// Input video.
    #[arg(long, default_value = "../shared/data/demo/zed_following.mp4")]
    pub video: PathBuf,
    #[arg(long, default_value = "demo")]
    pub robot: String,
    /// Endpoint of the demo's own router.
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    pub router: String,
    /// Service config file.
    #[arg(long, default_value = "configs/rpf.toml")]
    pub config: PathBuf,
    /// Loop the video until Ctrl-C.
    #[arg(long = "loop")]
    pub loop_playback: bool,
    /// Stop the camera after this many frames.
    #[arg(long)]
    pub max_frames: Option<u64>,
    /// Seconds between monitor tables.
    #[arg(long, default_value_t = 2.0)]
    pub interval: f64,
    /// Where the annotated video, frames.jsonl and pictures go.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Skip the annotated video.
    #[arg(long)]
    pub no_video: bool,
    /// The target's labels (OCLReID labels.txt): the run is scored like `rpf eval follow`.
    /// Default: the demo video's labels in tests/data when the video is the default one.
    #[arg(long)]
    pub labels: Option<PathBuf>,
    /// Also record every topic of the run into this MCAP file (as `rpf record` does).
    #[arg(long)]
    pub record: Option<PathBuf>,
}

/// The demo video's hand-made labels (see tests/data/demo_zed_following_labels.md).
pub const DEMO_LABELS: &str = "tests/data/demo_zed_following_labels.txt";

pub async fn run(args: DemoArgs, log: &str) -> anyhow::Result<ExitCode> {
    if !args.video.is_file() {
        anyhow::bail!("demo video {} not found (is ../shared beside the repo? or pass --video)", args.video.display());
    }
    crate::launch::check_config(&args.config)?;
    let video = args.video.display().to_string();
    let mut camera = vec!["--source".to_string(), video.clone(), "--pace".into(), "realtime".into()];
    if args.loop_playback {
        camera.push("--loop".into());
    }
    if let Some(n) = args.max_frames {
        camera.extend(["--max-frames".into(), n.to_string()]);
    }
    // Fresh state directories: a new session, which a service the launcher restarts continues.
    let reid_state = std::path::PathBuf::from(".rpf/state/demo/reid");
    let trainer_state = std::path::PathBuf::from(".rpf/state/demo/trainer");
    let _ = std::fs::remove_dir_all(".rpf/state/demo");
    let spec = RunSpec {
        robot: args.robot.clone(),
        router: args.router.clone(),
        config: args.config.clone(),
        services: rpf_proto::topics::SERVICES.iter().filter(|s| **s != "camera").map(|s| s.to_string()).collect(),
        // A demo is a new following session: the trainer starts from the pretrained
        // weights, reid from no target (a crashed one restarted by the launcher continues).
        extra: vec![
            format!("trainer=--state-dir {}", shlex::try_quote(&trainer_state.display().to_string())?),
            format!("reid=--state-dir {}", shlex::try_quote(&reid_state.display().to_string())?),
        ],
        camera,
        log: log.to_string(),
        monitor_every: Some(Duration::from_secs_f64(args.interval.max(0.2))),
        record: args.record.clone(),
    };
    let record = realtime::run(&spec, Duration::from_secs(10)).await?;
    let frames = record.camera_frames();
    println!(
        "demo: {frames} frames of {video} went through the pipeline at {:.1} Hz (target states per second); reid said where the target is in {} of them ({} carried from the tracker's ids while reid was behind); the follower commanded {} of them ({} moving)",
        record.target_hz(),
        record.targets.len(),
        record.targets.values().filter(|t| t.carried).count(),
        record.commands.len(),
        record.commands.values().filter(|c| c.stop.is_none() && (c.linear_x != 0.0 || c.angular_z != 0.0)).count()
    );
    if !record.missing.is_empty() {
        println!("demo: could not start, so not in this run: {}", record.missing.join(", "));
    }

    let labels = args.labels.clone().or_else(|| {
        (args.video == std::path::Path::new("../shared/data/demo/zed_following.mp4") && std::path::Path::new(DEMO_LABELS).is_file()).then(|| DEMO_LABELS.into())
    });
    let outputs = Outputs {
        what: "demo",
        title: format!("rpf demo: {}", args.video.display()),
        labels,
        out: &args.out,
        config: &args.config,
        video: (!args.no_video).then_some(VideoFrames::Source(&video)),
    };
    write_outputs(&record, frames, &outputs)?;
    if let Some(r) = &args.record {
        println!("demo: recording in {} (`rpf eval recording --recording {}` scores it again, `rpf replay` publishes it)", r.display(), r.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// What a run's outputs are and where they go.
pub struct Outputs<'a> {
    /// Prefix of the printed lines (`demo`, `recording`).
    pub what: &'a str,
    /// The confidence plot's title.
    pub title: String,
    /// The target's labels (OCLReID labels.txt): the run is scored like `rpf eval follow`.
    pub labels: Option<PathBuf>,
    pub out: &'a std::path::Path,
    /// The service config (δ_sw, δ_reid for the plot).
    pub config: &'a std::path::Path,
    /// Where the annotated video's pictures come from; none: no video.
    pub video: Option<VideoFrames<'a>>,
}

/// `frames.jsonl` (one line per camera frame; a frame reid never answered says so),
/// `summary.json` with labels, `confidence.png`, and the annotated video with a still.
pub fn write_outputs(record: &realtime::RunRecord, frames: u64, o: &Outputs<'_>) -> anyhow::Result<()> {
    let what = o.what;
    std::fs::create_dir_all(o.out).with_context(|| format!("creating {}", o.out.display()))?;
    let labels_path = o.labels.clone();
    let labels = labels_path.as_ref().map(|p| rpf_evaluation::target_labels::load(p, None)).transpose()?;
    let gt = |f: u64| labels.as_ref().and_then(|l| l.get(f as usize));
    let detected = |f: u64| gt(f).and_then(|g| record.detections.get(&f).map(|d| d.iter().any(|b| b.iou(&g) >= 0.5)));
    let lines: Vec<FrameRecord> = (0..frames)
        .map(|f| match record.targets.get(&f) {
            Some(t) => FrameRecord {
                frame: f,
                gt: gt(f),
                output: t.bbox,
                output_track: t.target_id,
                state: t.state.into(),
                confidence: t.confidence,
                target_detected: detected(f),
                decision: None,
                ignored: labels.as_ref().is_some_and(|l| l.is_ignored(f as usize)),
            },
            None => FrameRecord {
                frame: f,
                gt: gt(f),
                output: None,
                output_track: None,
                state: FrameState::NoOutput,
                confidence: 0.0,
                target_detected: detected(f),
                decision: None,
                ignored: labels.as_ref().is_some_and(|l| l.is_ignored(f as usize)),
            },
        })
        .collect();
    if let (Some(p), true) = (&labels_path, frames > 0) {
        let m = rpf_evaluation::following_metrics::score(&lines);
        let f = &m.failures;
        println!(
            "{what}: against {}: success {:.3}, wrong target {:.3} ({} target frames of {}); failed frames: id switch {}, wrong re-identification {}, not detected {}, not re-identified {}, output while absent {}",
            p.display(), m.success_rate, m.wrong_target_rate, m.target_frames, m.frames, f.id_switch, f.wrong_reidentification, f.not_detected, f.not_reidentified, f.output_while_absent
        );
        std::fs::create_dir_all(o.out)?;
        std::fs::write(o.out.join("summary.json"), serde_json::to_string_pretty(&serde_json::json!({"labels": p, "metrics": m}))? + "\n")?;
    }
    let mut out = std::io::BufWriter::new(std::fs::File::create(o.out.join("frames.jsonl"))?);
    for (r, f) in lines.iter().zip(0u64..) {
        let t = record.targets.get(&f);
        let line = serde_json::json!({
            "frame": f, "gt": r.gt, "state": r.state, "target_track": r.output_track, "bbox": r.output, "confidence": r.confidence,
            "weights_version": t.map_or(0, |t| t.weights_version), "tracks": record.tracks.get(&f).map_or(0, |t| t.len()),
            "cmd_vel": record.commands.get(&f),
            "decision": t.map(|t| rpf_evaluation::following_metrics::FrameDecision::from_state(t, record.tracks.get(&f).map_or(&[][..], |v| v.as_slice()))),
        });
        writeln!(out, "{line}")?;
    }
    out.flush()?;
    let reid: rpf_reid::ReidConfig = rpf_runtime::load_section(Some(o.config), "reid")?;
    rpf_evaluation::plots::confidence_timeline(&lines, &[("δ_sw", reid.delta_sw), ("δ_reid", reid.delta_reid)], &o.title, &o.out.join("confidence.png"))?;
    if let (Some(frames_from), true) = (&o.video, frames > 0) {
        let view = |f: u64| match record.targets.get(&f) {
            Some(t) => FrameView {
                target_track: t.target_id,
                target_box: t.bbox,
                state: t.state.into(),
                confidence: t.confidence,
                weights_version: t.weights_version,
                ground_truth: gt(f),
                scores: t.scores.iter().map(|s| (s.track_id, s.score)).collect(),
            },
            None => FrameView { state: FrameState::NoOutput, ..Default::default() },
        };
        let path = realtime::render_video(*frames_from, &o.out.join("annotated.mp4"), frames, &record.tracks, view)?;
        // A still for the README: the frame in the middle of the longest tracking stretch.
        if let Some(f) = middle_of_longest_tracking(&lines) {
            still(&path, f, &o.out.join("frame.png"))?;
        }
    }
    println!(
        "{what}: outputs in {} (frames.jsonl, confidence.png{}{})",
        o.out.display(),
        if labels_path.is_some() { ", summary.json" } else { "" },
        if o.video.is_none() { "" } else { ", annotated.mp4, frame.png" }
    );
    Ok(())
}

fn middle_of_longest_tracking(lines: &[FrameRecord]) -> Option<u64> {
    let (mut best, mut start) = (None::<(u64, u64)>, None::<u64>);
    for (i, r) in lines.iter().enumerate() {
        let i = i as u64;
        match (r.state == FrameState::Tracking, start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                if best.is_none_or(|(a, b)| i - s > b - a) {
                    best = Some((s, i));
                }
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        let end = lines.len() as u64;
        if best.is_none_or(|(a, b)| end - s > b - a) {
            best = Some((s, end));
        }
    }
    best.map(|(a, b)| (a + b) / 2)
}

/// One frame of the annotated video as a PNG (ffmpeg picks it out).
fn still(video: &std::path::Path, frame: u64, png: &std::path::Path) -> anyhow::Result<()> {
    let out = std::process::Command::new("ffmpeg")
        .args(["-y", "-loglevel", "error", "-i"])
        .arg(video)
        .args(["-vf", &format!("select=eq(n\\,{frame})"), "-frames:v", "1"])
        .arg(png)
        .output()
        .context("running ffmpeg")?;
    anyhow::ensure!(out.status.success(), "ffmpeg could not take frame {frame} of {}: {}", video.display(), String::from_utf8_lossy(&out.stderr));
    Ok(())
}
