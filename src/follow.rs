//! `rpf eval follow` and `rpf eval pets09`: the whole pipeline in lock-step on a
//! recorded sequence, scored against the target's labels; outputs in a folder.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use rpf_camera::source::{open_source, Pixels, SourceSpec};
use rpf_evaluation::annotated_video::{annotate, Annotation, VideoWriter};
use rpf_evaluation::following_metrics::{score, FollowMetrics, FrameDecision, FrameRecord};
use rpf_evaluation::frame_state::FrameState;
use rpf_evaluation::lockstep::{FollowSetup, LockstepFollower, ReidMode, StageTimes};
use rpf_evaluation::plots;
use rpf_evaluation::same_person::{self, People};
use rpf_evaluation::target_labels::{self, LabelError, TargetLabels};
use rpf_perception::detection_file::DetectionFile;
use rpf_perception::image::RgbImage;

#[derive(Debug, Clone, clap::Args)]
pub struct MethodArgs {
    /// MOTChallenge detections to use instead of the detector (keypoints are still computed on them).
    #[arg(long)]
    pub detections: Option<PathBuf>,
    #[arg(long, value_enum)]
    pub tracker: Option<rpf_tracker::Algorithm>,
    /// ByteTrack settings (default: the config's).
    #[arg(long, value_enum)]
    pub preset: Option<rpf_tracker::Preset>,
    /// Sequence frame rate for the tracker (default: the config's).
    #[arg(long)]
    pub fps: Option<f64>,
    /// Consolidation strategy of the trainer (`--reid ocl`).
    #[arg(long, value_enum)]
    pub memory: Option<rpf_trainer::consolidation::Strategy>,
    /// Trainer steps per frame (`--reid ocl`; fractions accumulate).
    #[arg(long, default_value_t = 0.5)]
    pub steps_per_frame: f64,
    /// Frames between handing the trainer's weights to reid.
    #[arg(long, default_value_t = 5)]
    pub publish_every: u64,
    /// Stop after this many frames of the source.
    #[arg(long)]
    pub max_frames: Option<u64>,
    /// How the target is chosen: `first` (the labelled box of the first frame the target is
    /// present in), `FRAME` (the labelled box from that frame on) or `FRAME,X,Y,W,H` (this box
    /// at that frame). Scoring starts at that frame.
    #[arg(long, default_value = "first")]
    pub init: String,
    #[arg(long, default_value = "configs/rpf.toml")]
    pub config: PathBuf,
    /// Re-identification rule: `paper` (Algorithm 1 as published) or `rpf` (default: the config's `[reid] rule`).
    #[arg(long, value_parser = ["paper", "rpf"])]
    pub rule: Option<String>,
    /// Cache of perception, tracks and pretrained features per sequence (default
    /// `$RPF_EVAL_CACHE`, else `~/.cache/rpf/eval`); keyed on every input, so a change rebuilds it.
    #[arg(long)]
    pub cache_dir: Option<PathBuf>,
    /// Run perception and the extractor on every frame instead of reading the cache.
    #[arg(long)]
    pub no_cache: bool,
    /// BlazePose model instead of the config's `[perception] keypoint_model` (lite against full).
    #[arg(long)]
    pub keypoint_model: Option<PathBuf>,
    /// The trainer's seed instead of the config's `[trainer] seed` (heads, batch drawing,
    /// reservoir sampling: with `--reid ocl` a seed changes what is learned, nothing else).
    #[arg(long)]
    pub trainer_seed: Option<u64>,
}

rpf_proto::named_enum! {
    /// How `rpf eval follow` and `rpf eval pets09` run the pipeline: `--mode`.
    pub enum RunMode ("--mode") {
        /// Every stage in this process, in lock-step: deterministic.
        Lockstep = "lockstep",
        /// The services over zenoh at the recorded frame rate, the trainer asynchronous as deployed.
        Realtime = "realtime",
    }
}

#[derive(Debug, Clone, clap::Args)]
pub struct FollowArgs {
    /// A video file, a MOTChallenge folder or an image folder.
    #[arg(long)]
    pub source: String,
    /// Target labels: MOTChallenge gt (with --target-id), OCLReID labels.txt or TPT-Bench .json.
    #[arg(long)]
    pub labels: PathBuf,
    #[arg(long)]
    pub target_id: Option<u64>,
    #[arg(long, default_value = "ocl", value_parser = ["none", "fixed", "ocl"])]
    pub reid: String,
    #[command(flatten)]
    pub method: MethodArgs,
    /// `lockstep`: every stage in this process, deterministic; `realtime`: the services over zenoh at the recorded frame rate.
    #[arg(long, value_enum, default_value_t = RunMode::Lockstep)]
    pub mode: RunMode,
    /// Also write the annotated video (all tracks, the target, its state and confidence) here (.mp4).
    #[arg(long)]
    pub video_out: Option<PathBuf>,
    /// Run once per trainer seed (comma-separated), each into `--out`/seed-N, and report every
    /// run and their median in `--out`/seeds.json: one lock-step OCL run is one draw of the
    /// learning, and on a recording with look-alikes the draws differ (README, "The demo video, scored").
    #[arg(long, value_delimiter = ',', conflicts_with_all = ["trainer_seed", "video_out"])]
    pub seeds: Vec<u64>,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Debug, Clone, clap::Args)]
pub struct Pets09Args {
    /// The PETS09 S2L1 folder.
    #[arg(long, default_value = "../shared/data/pets09_s2l1")]
    pub sequence: PathBuf,
    /// Methods to run, comma-separated.
    #[arg(long, default_value = "none,fixed,ocl")]
    pub reid: String,
    /// Only these task ids (comma-separated; default: all 16).
    #[arg(long)]
    pub tasks: Option<String>,
    /// Do not run: score the `frames.jsonl` an earlier run left in `--out` again (with the
    /// current metrics; `--detections` tells which frames had a box on the target).
    #[arg(long)]
    pub rescore: bool,
    /// Skip the tasks whose results are already in `--out` (a `summary.json`, written last), and run
    /// the rest: an interrupted table goes on where it stopped. The kept tasks are not re-run, so
    /// `--out` must come from the same method and config.
    #[arg(long)]
    pub resume: bool,
    /// `lockstep`: every stage in this process, deterministic; `realtime`: each task through the
    /// services over zenoh at `--fps` (default: the sequence's), the trainer asynchronous as deployed.
    #[arg(long, value_enum, default_value_t = RunMode::Lockstep)]
    pub mode: RunMode,
    /// Score every task a second time with the person as the target: a file naming the
    /// ground-truth ids that are one person (`tests/data/pets09_s2l1_people.txt`; the ground
    /// truth gives a person who comes back into view a new id). Printed after the by-id table,
    /// and written to `tasks_by_person.csv`, `success_<method>_by_person.png` and
    /// `summary.json` (`by_person`); works with `--rescore`.
    #[arg(long)]
    pub people: Option<PathBuf>,
    #[command(flatten)]
    pub method: MethodArgs,
    /// Run the table once per trainer seed (comma-separated; `--reid ocl`, lock-step), each
    /// into `--out`/seed-N, and write `--out`/seeds.json with each seed's means and their
    /// median: on the tuning half one seed's mean moves by about 0.04 from the next
    /// (README, "The demo over trainer seeds"), as much as most changes measured there.
    #[arg(long, value_delimiter = ',', conflicts_with = "trainer_seed")]
    pub seeds: Vec<u64>,
    #[arg(long)]
    pub out: PathBuf,
}

pub fn setup(mode: ReidMode, m: &MethodArgs) -> anyhow::Result<FollowSetup> {
    let cfg = Some(m.config.as_path());
    let mut perception: rpf_perception::PerceptionConfig = rpf_runtime::load_section(cfg, "perception")?;
    if let Some(k) = &m.keypoint_model {
        perception.keypoint_model = k.display().to_string();
    }
    let mut tracker: rpf_tracker::TrackerConfig = rpf_runtime::load_section(cfg, "tracker")?;
    if let Some(t) = &m.tracker {
        tracker.algorithm = *t;
    }
    if let Some(p) = &m.preset {
        tracker.preset = *p;
    }
    if let Some(f) = m.fps {
        tracker.fps = f;
    }
    let mut trainer: rpf_trainer::TrainerConfig = rpf_runtime::load_section(cfg, "trainer")?;
    if let Some(mem) = m.memory {
        trainer.memory = mem;
    }
    if let Some(seed) = m.trainer_seed {
        trainer.seed = seed;
    }
    let mut reid: rpf_reid::ReidConfig = rpf_runtime::load_section(cfg, "reid")?;
    if let Some(r) = &m.rule {
        reid.rule = r.parse::<rpf_reid::lifecycle::Rule>().map_err(anyhow::Error::msg)?;
    }
    let cache_dir = (!m.no_cache).then(|| m.cache_dir.clone().unwrap_or_else(rpf_evaluation::sequence_cache::default_dir));
    Ok(FollowSetup { mode, tracker, perception, reid, trainer, steps_per_frame: m.steps_per_frame, publish_every: m.publish_every, cache_dir })
}

fn method_name(mode: ReidMode, s: &FollowSetup, m: &MethodArgs) -> String {
    let det = if m.detections.is_some() { "file detections" } else { "rpf detector" };
    let rule = s.reid.rule.name();
    match mode {
        ReidMode::None => format!("{} ({}) without ReID, {det}", s.tracker.algorithm, s.tracker.preset),
        ReidMode::Fixed => format!("{} + RPF-ReID (fixed extractor, {rule} rule), {det}", s.tracker.algorithm),
        ReidMode::Ocl => format!("{} + RPF-ReID + OCL ({}, {} steps/frame, {rule} rule), {det}", s.tracker.algorithm, s.trainer.memory, m.steps_per_frame),
    }
}

/// A person box on the target (IoU ≥ 0.5 with its labelled box).
fn detected(boxes: &[rpf_proto::BBox], gt: &rpf_proto::BBox) -> bool {
    boxes.iter().any(|b| b.iou(gt) >= 0.5)
}

pub fn rgb(p: Pixels) -> anyhow::Result<RgbImage> {
    Ok(match p {
        Pixels::Rgb { width, height, data } => RgbImage { width, height, data },
        Pixels::Jpeg { data, .. } => {
            let (width, height, data) = rpf_camera::encoding::decode_jpeg(&data)?;
            RgbImage { width, height, data }
        }
    })
}

/// Where the target is given to the pipeline: (frame, box) candidates tried in
/// order until one matches a track (the tracker may not have confirmed the
/// person yet in the first).
fn init_boxes(init: &str, labels: &TargetLabels) -> anyhow::Result<Vec<(u64, rpf_proto::BBox)>> {
    let from_labels =
        |start: u64| -> Vec<(u64, rpf_proto::BBox)> { (start as usize..labels.frames.len()).filter_map(|f| labels.get(f).map(|b| (f as u64, b))).collect() };
    let v: Vec<&str> = init.split(',').map(str::trim).collect();
    let boxes = match v.as_slice() {
        ["first"] => from_labels(labels.first_present().context("the labels never show the target")? as u64),
        [f] => from_labels(f.parse().with_context(|| format!("--init {init:?}: expected first, FRAME or FRAME,X,Y,W,H"))?),
        [f, x, y, w, h] => {
            let n = |s: &str| s.parse::<f32>().with_context(|| format!("--init {init:?}: {s:?} is not a number"));
            vec![(f.parse().with_context(|| format!("--init {init:?}: {f:?} is not a frame"))?, rpf_proto::BBox { x: n(x)?, y: n(y)?, w: n(w)?, h: n(h)? })]
        }
        _ => anyhow::bail!("--init {init:?}: expected first, FRAME or FRAME,X,Y,W,H"),
    };
    anyhow::ensure!(!boxes.is_empty(), "--init {init:?}: the labels show the target in no frame from there on");
    Ok(boxes)
}

/// One run: every frame from the start (the tracker needs the history), scored from the target's first labelled frame.
/// `video_out`: also write the annotated video there.
pub fn follow_once(
    source: &str,
    labels: &TargetLabels,
    mode: ReidMode,
    m: &MethodArgs,
    tag: &str,
    video_out: Option<&Path>,
) -> anyhow::Result<(Vec<FrameRecord>, StageTimes, String)> {
    let setup = setup(mode, m)?;
    let name = method_name(mode, &setup, m);
    let dets = match &m.detections {
        Some(p) => Some(DetectionFile::load(p).with_context(|| format!("--detections {}", p.display()))?),
        None => None,
    };
    let spec = SourceSpec::parse(source)?;
    let info = open_source(&spec, &Default::default()).with_context(|| format!("opening {source}"))?.info().clone();
    let last_det = dets.as_ref().and_then(|d| d.last_frame()).unwrap_or(0);
    let total = info.frames.unwrap_or((labels.frames.len() as u64).max(last_det + 1));
    let total = m.max_frames.map_or(total, |n| total.min(n));
    let key = sequence_key(source, &setup, m.detections.as_deref(), info.frames.unwrap_or(total))?;
    let mut follower = LockstepFollower::new(&setup, dets.is_none(), Some((key, total as usize)))?;
    let init_at: BTreeMap<u64, rpf_proto::BBox> = init_boxes(&m.init, labels)?.into_iter().collect();
    let first = *init_at.keys().next().expect("init_boxes is never empty");
    let mut src = if follower.needs_images() || video_out.is_some() {
        Some(open_source(&spec, &Default::default()).with_context(|| format!("opening {source}"))?)
    } else {
        None
    };
    let mut video = match (video_out, &src) {
        (Some(p), Some(s)) => Some(VideoWriter::create(p, s.info().width, s.info().height, s.info().fps)?),
        _ => None,
    };
    let mut records = Vec::new();
    let mut locked = false;
    let mut progress = rpf_runtime::progress::Progress::new(tag, total, "frames");
    for frame in 0..total {
        let image = match src.as_mut() {
            Some(s) => match s.next_frame()? {
                Some(p) => Some(rgb(p)?),
                None => break,
            },
            None => None,
        };
        let boxes = dets.as_ref().map(|d| d.boxes(frame));
        let init = if !locked { init_at.get(&frame).copied() } else { None };
        let out = follower.process(frame, image.as_ref(), boxes, init)?;
        if let (Some(v), Some(img)) = (video.as_mut(), image.as_ref()) {
            let mut data = img.data.clone();
            let scores: Vec<(u64, f32)> = out.decision.iter().flat_map(|d| d.tracks.iter().map(|t| (t.id, t.confidence))).collect();
            let a = Annotation {
                frame,
                tracks: &out.tracks,
                target_track: out.target_track,
                target_box: out.bbox,
                state: out.state,
                confidence: out.confidence,
                weights_version: out.weights_version,
                ground_truth: labels.get(frame as usize),
                scores: &scores,
            };
            annotate(&mut data, img.width, img.height, &a);
            v.write(&data)?;
        }
        locked |= out.target_track.is_some() || (out.state != FrameState::Initial);
        if frame >= first {
            let gt = labels.get(frame as usize);
            records.push(FrameRecord {
                frame,
                gt,
                output: out.bbox,
                output_track: out.target_track,
                state: out.state,
                confidence: out.confidence,
                target_detected: gt.map(|g| detected(&out.detections, &g)),
                decision: out.decision,
                ignored: labels.is_ignored(frame as usize),
            });
        }
        progress.set(frame + 1);
    }
    progress.finish();
    if let Some(v) = video {
        eprintln!("annotated video: {}", v.finish()?.display());
    }
    // Only a run over the whole source leaves a cache other runs can use.
    if info.frames.is_none_or(|n| n == total) {
        if let Some(p) = follower.save_cache(total as usize)? {
            tracing::info!(path = %p.display(), "wrote the sequence cache");
        }
    }
    Ok((records, follower.times.clone(), name))
}

/// The sequence cache's key: everything perception, the tracker and the pretrained features depend on.
pub fn sequence_key(source: &str, s: &FollowSetup, detections: Option<&Path>, frames: u64) -> anyhow::Result<u64> {
    let det = match detections {
        Some(p) => format!("{:016x}", xxhash_rust::xxh3::xxh3_64(&std::fs::read(p).with_context(|| format!("--detections {}", p.display()))?)),
        None => "detector".into(),
    };
    let src = std::fs::canonicalize(source).map_or(source.to_string(), |p| p.display().to_string());
    let r = &s.reid;
    let reid = format!("{} {} {} {} {}x{} {}", r.backbone, r.weights, r.engine, r.onnx_featuremap, r.patch_width, r.patch_height, r.part_pooling);
    // Tracks read from the cache get their orientation afresh (`LockstepFollower`): its settings are not part of the key.
    let tracker = rpf_tracker::TrackerConfig { orientation: Default::default(), ..s.tracker.clone() };
    // ONNX Runtime gives the same outputs, to the bit, whatever its thread count: a thread budget is not part of the key.
    let perception = rpf_perception::PerceptionConfig { intra_threads: 0, keypoint_threads: 0, ..s.perception.clone() };
    Ok(rpf_evaluation::sequence_cache::cache_key(&[&src, &det, &format!("{:?}", perception), &format!("{:?}", tracker), &reid, &frames.to_string()]))
}

/// The services over zenoh at the source's frame rate, the trainer asynchronous as deployed.
pub fn follow_realtime(
    source: &str,
    labels: &TargetLabels,
    mode: ReidMode,
    m: &MethodArgs,
    video_out: Option<&Path>,
    out: &Path,
) -> anyhow::Result<(Vec<FrameRecord>, StageTimes, String)> {
    let setup = setup(mode, m)?;
    let name = match mode {
        // Asynchronous as deployed: no steps-per-frame setting applies.
        ReidMode::Ocl => format!(
            "{} + RPF-ReID + OCL ({}, trainer asynchronous), {} (realtime)",
            setup.tracker.algorithm,
            setup.trainer.memory,
            if m.detections.is_some() { "file detections" } else { "rpf detector" }
        ),
        _ => format!("{} (realtime)", method_name(mode, &setup, m)),
    };
    let spec = SourceSpec::parse(source)?;
    let info = open_source(&spec, &Default::default()).with_context(|| format!("opening {source}"))?.info().clone();
    let fps = m.fps.unwrap_or(info.fps);
    let total = info.frames.unwrap_or(labels.frames.len() as u64);
    let total = m.max_frames.map_or(total, |n| total.min(n));
    let init_at = init_boxes(&m.init, labels)?;
    let first = init_at[0].0;
    let config = out.join("config.toml");
    let t = &setup.tracker;
    crate::realtime::write_config(
        &m.config,
        &[
            ("tracker", "algorithm", t.algorithm.name().into()),
            ("tracker", "preset", t.preset.name().into()),
            ("tracker", "fps", fps.into()),
            ("trainer", "memory", setup.trainer.memory.name().into()),
            ("trainer", "seed", toml::Value::Integer(setup.trainer.seed as i64)),
        ],
        &config,
    )?;
    let mut services: Vec<String> = vec!["perception".into(), "tracker".into()];
    let mut extra = Vec::new();
    if let Some(d) = &m.detections {
        extra.push(format!("perception=--detections {}", shlex::try_quote(&d.display().to_string())?));
    }
    if mode != ReidMode::None {
        services.push("reid".into());
        // The first of these boxes that matches a track picks the target (30 are plenty).
        let boxes: Vec<String> = init_at.iter().take(30).map(|(f, b)| format!("--target-box {f},{},{},{},{}", b.x, b.y, b.w, b.h)).collect();
        // A new session (nothing to continue from); a reid the launcher restarts continues.
        let reid_state = out.join("reid-state");
        let _ = std::fs::remove_dir_all(&reid_state);
        extra.push(format!("reid=--state-dir {} {}", shlex::try_quote(&reid_state.display().to_string())?, boxes.join(" ")));
    }
    if mode == ReidMode::Ocl {
        services.push("trainer".into());
        let state = out.join("trainer-state");
        let _ = std::fs::remove_dir_all(&state);
        extra.push(format!("trainer=--state-dir {}", shlex::try_quote(&state.display().to_string())?));
    }
    let run_spec = crate::realtime::RunSpec {
        robot: format!("eval{}", std::process::id()),
        router: crate::bench::free_tcp_endpoint()?,
        config: config.clone(),
        services,
        extra,
        camera: vec![
            "--source".into(),
            source.into(),
            "--pace".into(),
            "realtime".into(),
            "--fps".into(),
            fps.to_string(),
            "--max-frames".into(),
            total.to_string(),
        ],
        log: "warn".into(),
        monitor_every: None,
        record: None,
    };
    let record =
        tokio::task::block_in_place(|| tokio::runtime::Handle::current().block_on(crate::realtime::run(&run_spec, std::time::Duration::from_secs(20))))?;
    anyhow::ensure!(record.missing.is_empty(), "could not run: {}", record.missing.join(", "));
    let mut records = Vec::new();
    let mut locked: Option<u64> = None;
    let no_tracks = Vec::new();
    for frame in first..total {
        let gt = labels.get(frame as usize);
        let tracks = record.tracks.get(&frame).unwrap_or(&no_tracks);
        let r = if mode == ReidMode::None {
            if locked.is_none() {
                if let Some(b) = init_at.iter().find(|(f, _)| *f == frame).map(|(_, b)| *b) {
                    locked = rpf_reid::target_selection::best_overlap(tracks.iter().map(|(id, t)| (*id, t)), &b);
                }
            }
            let t = locked.and_then(|id| tracks.iter().find(|(tid, _)| *tid == id));
            FrameRecord {
                frame,
                gt,
                output: t.map(|t| t.1),
                output_track: t.map(|t| t.0),
                state: if locked.is_some() { FrameState::Locked } else { FrameState::Initial },
                confidence: t.map_or(0.0, |_| 1.0),
                target_detected: None,
                decision: None,
                ignored: false,
            }
        } else {
            match record.targets.get(&frame) {
                Some(s) => FrameRecord {
                    frame,
                    gt,
                    output: s.bbox,
                    output_track: s.target_id,
                    state: s.state.into(),
                    confidence: s.confidence,
                    target_detected: None,
                    decision: Some(FrameDecision::from_state(s, tracks)),
                    ignored: false,
                },
                // Dropped on the way (the frame path was busy): nothing was output for it.
                None => FrameRecord {
                    frame,
                    gt,
                    output: None,
                    output_track: None,
                    state: FrameState::NoOutput,
                    confidence: 0.0,
                    target_detected: None,
                    decision: None,
                    ignored: false,
                },
            }
        };
        let r = FrameRecord {
            target_detected: gt.and_then(|g| record.detections.get(&frame).map(|d| detected(d, &g))),
            ignored: labels.is_ignored(frame as usize),
            ..r
        };
        records.push(r);
    }
    let dropped = records.iter().filter(|r| r.state == FrameState::NoOutput).count();
    eprintln!("realtime: {} frames scored, {dropped} without a target state (dropped under load)", records.len());
    // Where frames were lost: each stage's input frames that it published nothing for.
    let drops = serde_json::to_value(record.stage_drops(total))?;
    eprintln!("realtime: frames dropped per stage (of the frames it was given), and those reid carried without deciding: {drops}");
    std::fs::create_dir_all(out)?;
    std::fs::write(out.join("drops.json"), serde_json::to_string_pretty(&drops)? + "\n")?;
    let stat = |s: &str| record.stats.get(s).map(|st| vec![st.processing_ms_p50]).unwrap_or_default();
    let steps = record.ocl_steps_per_s();
    let times = StageTimes {
        perception_ms: stat("perception"),
        tracking_ms: stat("tracker"),
        reid_ms: stat("reid"),
        ocl_step_ms: if steps > 0.0 { vec![1e3 / steps] } else { vec![] },
        ocl_steps: Some(record.trainer.last().map_or(0, |(_, s)| s.steps)),
    };
    if let Some(p) = video_out {
        let by_frame: BTreeMap<u64, &FrameRecord> = records.iter().map(|r| (r.frame, r)).collect();
        let path = crate::realtime::render_video(crate::realtime::VideoFrames::Source(source), p, total, &record.tracks, |f| match by_frame.get(&f) {
            Some(r) => crate::realtime::FrameView {
                target_track: r.output_track,
                target_box: r.output,
                state: r.state,
                confidence: r.confidence,
                weights_version: record.targets.get(&f).map_or(0, |t| t.weights_version),
                ground_truth: r.gt,
                scores: record.targets.get(&f).map_or(vec![], |t| t.scores.iter().map(|s| (s.track_id, s.score)).collect()),
            },
            None => crate::realtime::FrameView::default(),
        })?;
        eprintln!("annotated video: {}", path.display());
    }
    Ok((records, times, name))
}

fn read_json(path: &Path) -> anyhow::Result<serde_json::Value> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
}

/// An earlier run's records, with `target_detected` filled from a detection file where missing
/// and the labels' ignored frames marked again (runs older than that field have none).
fn rescored(dir: &Path, boxes: Option<&DetectionFile>, labels: &TargetLabels) -> anyhow::Result<(Vec<FrameRecord>, StageTimes, String)> {
    let path = dir.join("frames.jsonl");
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {} (run without --rescore first)", path.display()))?;
    let mut records = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let mut r: FrameRecord = serde_json::from_str(line).with_context(|| format!("{} line {}", path.display(), i + 1))?;
        if let (None, Some(g), Some(b)) = (r.target_detected, r.gt, boxes) {
            let persons: Vec<rpf_proto::BBox> = b.boxes(r.frame).iter().map(|p| rpf_proto::BBox { x: p.x1, y: p.y1, w: p.x2 - p.x1, h: p.y2 - p.y1 }).collect();
            r.target_detected = Some(detected(&persons, &g));
        }
        r.ignored = labels.is_ignored(r.frame as usize);
        records.push(r);
    }
    let name = read_json(&dir.join("summary.json"))?["method"].as_str().unwrap_or_default().to_string();
    Ok((records, StageTimes::default(), name))
}

fn median(v: &[f64]) -> f64 {
    crate::bench::median(v.to_vec())
}

fn timing(t: &StageTimes) -> serde_json::Value {
    serde_json::json!({
        "perception_ms": median(&t.perception_ms), "tracking_ms": median(&t.tracking_ms),
        "reid_ms": median(&t.reid_ms), "ocl_step_ms": median(&t.ocl_step_ms), "ocl_steps": t.ocl_steps.unwrap_or(t.ocl_step_ms.len() as u64),
    })
}

fn summary(m: &FollowMetrics, method: &str, t: &StageTimes) -> serde_json::Value {
    serde_json::json!({
        "method": method,
        "success_rate": m.success_rate, "success_iou50": m.success_iou50, "wrong_target_rate": m.wrong_target_rate,
        "frames": m.frames, "target_frames": m.target_frames, "wrong_target_frames": m.wrong_target_frames,
        "reacquisitions": m.reacquisitions, "id_switches": m.id_switches, "failures": m.failures,
        "timing": timing(t),
    })
}

/// One run's outputs; `summary.json` last (written through a temporary file), so its presence means the run is complete (`--resume`).
fn write_run(out: &Path, records: &[FrameRecord], summary: &serde_json::Value, thresholds: &[(&str, f32)]) -> anyhow::Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut f = std::io::BufWriter::new(std::fs::File::create(out.join("frames.jsonl"))?);
    for r in records {
        writeln!(f, "{}", serde_json::to_string(r)?)?;
    }
    f.flush()?;
    let title = summary["method"].as_str().unwrap_or_default();
    plots::confidence_timeline(records, thresholds, title, &out.join("confidence.png"))?;
    let tmp = out.join("summary.json.tmp");
    std::fs::write(&tmp, serde_json::to_string_pretty(summary)? + "\n")?;
    std::fs::rename(&tmp, out.join("summary.json"))?;
    Ok(())
}

fn thresholds(m: &MethodArgs) -> Vec<(&'static str, f32)> {
    let reid: rpf_reid::ReidConfig = rpf_runtime::load_section(Some(m.config.as_path()), "reid").unwrap_or_default();
    vec![("δ_sw", reid.delta_sw), ("δ_reid", reid.delta_reid)]
}

pub fn run_follow(a: FollowArgs) -> anyhow::Result<ExitCode> {
    let labels = target_labels::load(&a.labels, a.target_id)?;
    let mode = a.reid.parse::<ReidMode>().map_err(anyhow::Error::msg)?;
    if !a.seeds.is_empty() {
        return run_follow_seeds(&a, &labels, mode);
    }
    let (records, times, name) = match a.mode {
        RunMode::Realtime => follow_realtime(&a.source, &labels, mode, &a.method, a.video_out.as_deref(), &a.out)?,
        RunMode::Lockstep => follow_once(&a.source, &labels, mode, &a.method, &a.reid, a.video_out.as_deref())?,
    };
    let m = score(&records);
    let s = summary(&m, &name, &times);
    write_run(&a.out, &records, &s, &thresholds(&a.method))?;
    println!(
        "{name}: success {:.3} (IoU≥0.5: {:.3}), wrong target {:.3}, {} target frames of {}, {} id switches",
        m.success_rate, m.success_iou50, m.wrong_target_rate, m.target_frames, m.frames, m.id_switches
    );
    let f = &m.failures;
    println!(
        "failed frames: id switch {}, wrong re-identification {}, target not detected {}, not re-identified {}, output while absent {}",
        f.id_switch, f.wrong_reidentification, f.not_detected, f.not_reidentified, f.output_while_absent
    );
    println!("outputs in {}", a.out.display());
    Ok(ExitCode::SUCCESS)
}

/// `--seeds`: one run per trainer seed, each in `out/seed-N`, and `out/seeds.json` with every
/// run and the median of each figure over the seeds.
fn run_follow_seeds(a: &FollowArgs, labels: &TargetLabels, mode: ReidMode) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(mode == ReidMode::Ocl, "--seeds: only --reid ocl learns, so only its runs differ by the trainer's seed");
    // Realtime runs differ from one to the next whatever the seed: repeat them instead.
    anyhow::ensure!(a.mode == RunMode::Lockstep, "--seeds: lock-step only (realtime runs vary run to run: repeat them)");
    let mut runs = Vec::new();
    let mut name = String::new();
    for (k, &seed) in a.seeds.iter().enumerate() {
        let method = MethodArgs { trainer_seed: Some(seed), ..a.method.clone() };
        let (records, times, n) = follow_once(&a.source, labels, mode, &method, &format!("seed {seed} ({}/{})", k + 1, a.seeds.len()), None)?;
        let m = score(&records);
        write_run(&a.out.join(format!("seed-{seed}")), &records, &summary(&m, &n, &times), &thresholds(&method))?;
        println!("seed {seed}: success {:.3}, wrong target {:.3}", m.success_rate, m.wrong_target_rate);
        name = n;
        runs.push((seed, m));
    }
    let each: Vec<(u64, f64, f64)> = runs.iter().map(|(seed, m)| (*seed, m.success_rate, m.wrong_target_rate)).collect();
    let medians = SeedMedians::of(each);
    let s = serde_json::json!({
        "method": name,
        "seeds": a.seeds,
        "median_success_rate": medians.success,
        "median_wrong_target_rate": medians.wrong,
        "runs": runs.iter().map(|(seed, m)| serde_json::json!({
            "seed": seed, "success_rate": m.success_rate, "wrong_target_rate": m.wrong_target_rate, "failures": m.failures,
        })).collect::<Vec<_>>(),
    });
    std::fs::write(a.out.join("seeds.json"), serde_json::to_string_pretty(&s)? + "\n")?;
    println!("{name}, median over {} trainer seeds: {medians}", runs.len());
    println!("outputs in {}", a.out.display());
    Ok(ExitCode::SUCCESS)
}

pub fn run_pets09(a: Pets09Args) -> anyhow::Result<ExitCode> {
    if a.seeds.is_empty() {
        pets09_table(&a)?;
    } else {
        pets09_seeds(&a)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The table: every method on every task, printed and written to `a.out`; returns the means
/// per method, as written to `summary.json`.
fn pets09_table(a: &Pets09Args) -> anyhow::Result<serde_json::Map<String, serde_json::Value>> {
    let gt = a.sequence.join("gt/gt.txt");
    let mut tasks = target_labels::following_tasks(&gt, 100)?;
    if let Some(t) = &a.tasks {
        let only: Vec<u64> = t.split(',').map(|x| x.trim().parse()).collect::<Result<_, _>>().context("--tasks")?;
        tasks.retain(|id| only.contains(id));
    }
    // Each task's person, read before anything runs: a bad people file stops the table at once.
    let persons: Option<BTreeMap<u64, TargetLabels>> = match &a.people {
        Some(p) => {
            let people = People::load(p).context("--people")?;
            Some(tasks.iter().map(|id| Ok((*id, same_person::person_labels(&gt, &people, *id)?))).collect::<Result<_, LabelError>>().context("--people")?)
        }
        None => None,
    };
    let source = a.sequence.display().to_string();
    let mut table = Table::new();
    let mut by_person = Table::new();
    let file_boxes = match (&a.method.detections, a.rescore) {
        (Some(p), true) => Some(DetectionFile::load(p).with_context(|| format!("--detections {}", p.display()))?),
        _ => None,
    };
    let mut methods = Vec::new();
    let reids: Vec<&str> = a.reid.split(',').map(str::trim).collect();
    let mut all = rpf_runtime::progress::Progress::new("PETS09 tasks", (reids.len() * tasks.len()) as u64, "tasks");
    for reid in reids.iter().copied() {
        let mode = reid.parse::<ReidMode>().map_err(anyhow::Error::msg)?;
        let (mut bars, mut person_bars) = (Vec::new(), Vec::new());
        for (k, id) in tasks.iter().enumerate() {
            let labels = target_labels::mot_gt(&gt, *id)?;
            let dir = a.out.join(reid).join(format!("task{id:02}"));
            let resumed = a.resume && !a.rescore && dir.join("summary.json").is_file();
            if resumed {
                tracing::info!(task = id, method = reid, dir = %dir.display(), "--resume: results exist, task kept");
            }
            let (records, times, name) = if a.rescore || resumed {
                rescored(&dir, file_boxes.as_ref(), &labels)?
            } else if a.mode == RunMode::Realtime {
                tracing::info!(task = id, method = reid, "realtime: {} of {} tasks", k + 1, tasks.len());
                std::fs::create_dir_all(&dir)?;
                follow_realtime(&source, &labels, mode, &a.method, None, &dir)?
            } else {
                follow_once(&source, &labels, mode, &a.method, &format!("{reid} task {id} ({}/{})", k + 1, tasks.len()), None)?
            };
            let m = score(&records);
            // A kept task's files stay as they are; a rescored one keeps the run's own timing.
            if !resumed {
                let mut s = summary(&m, &name, &times);
                if a.rescore {
                    s["timing"] = read_json(&dir.join("summary.json"))?["timing"].clone();
                }
                write_run(&dir, &records, &s, &thresholds(&a.method))?;
            }
            bars.push((format!("{id}"), m.success_rate, m.wrong_target_rate));
            if !methods.iter().any(|(r, _)| r == reid) {
                methods.push((reid.to_string(), name));
            }
            table.entry(reid.to_string()).or_default().push((*id, m));
            if let Some(person) = persons.as_ref().map(|p| &p[id]) {
                let pm = score(&scored_by_person(&records, person));
                person_bars.push((format!("{id}"), pm.success_rate, pm.wrong_target_rate));
                by_person.entry(reid.to_string()).or_default().push((*id, pm));
            }
            all.inc();
        }
        plots::success_bars(&bars, &format!("PETS09 S2L1, {reid}: success and wrong-target rate per task"), &a.out.join(format!("success_{reid}.png")))?;
        if persons.is_some() {
            let title = format!("PETS09 S2L1, {reid}, by person: success and wrong-target rate per task");
            plots::success_bars(&person_bars, &title, &a.out.join(format!("success_{reid}_by_person.png")))?;
        }
    }
    all.finish();
    std::fs::create_dir_all(&a.out)?;
    std::fs::write(a.out.join("tasks.csv"), tasks_csv(&methods, &table))?;
    let mut means = print_table(&tasks, &methods, &table);
    if let Some(p) = &a.people {
        println!("\nby person (--people {}): the target is the task's person under every ground-truth id they have", p.display());
        std::fs::write(a.out.join("tasks_by_person.csv"), tasks_csv(&methods, &by_person))?;
        for (r, m) in print_table(&tasks, &methods, &by_person) {
            means[&r]["by_person"] = m;
        }
    }
    std::fs::write(a.out.join("summary.json"), serde_json::to_string_pretty(&means)? + "\n")?;
    println!(
        "table in {}{}, plots success_<method>.png",
        a.out.join("tasks.csv").display(),
        if a.people.is_some() { " and tasks_by_person.csv, success_<method>_by_person.png" } else { "" }
    );
    Ok(means)
}

/// `rpf eval pets09 --seeds`: the table once per trainer seed, each in `out/seed-N`, and
/// `out/seeds.json` with each seed's means (by id, and by person with `--people`) and the
/// median of each over the seeds.
fn pets09_seeds(a: &Pets09Args) -> anyhow::Result<()> {
    anyhow::ensure!(a.reid.trim() == "ocl", "--seeds: only --reid ocl learns, so only its runs differ by the trainer's seed (got --reid {})", a.reid);
    anyhow::ensure!(a.mode == RunMode::Lockstep, "--seeds: lock-step only (realtime runs vary run to run: repeat them)");
    let mut runs = Vec::new();
    for &seed in &a.seeds {
        let method = MethodArgs { trainer_seed: Some(seed), ..a.method.clone() };
        let args = Pets09Args { seeds: Vec::new(), method, out: a.out.join(format!("seed-{seed}")), ..a.clone() };
        runs.push((seed, pets09_table(&args)?["ocl"].clone()));
    }
    // Per view (by id: the means themselves; by person: their `by_person`); `None` where a
    // seed lacks the view.
    let view = |key: Option<&str>| -> Option<SeedMedians> {
        let each: Vec<(u64, f64, f64)> = runs
            .iter()
            .map(|(seed, m)| {
                let m = key.map_or(m, |k| &m[k]);
                Some((*seed, m["mean_success_rate"].as_f64()?, m["mean_wrong_target_rate"].as_f64()?))
            })
            .collect::<Option<_>>()?;
        Some(SeedMedians::of(each))
    };
    let (by_id, by_person) = (view(None), view(Some("by_person")));
    let (success, wrong) = (|v: &SeedMedians| v.success, |v: &SeedMedians| v.wrong);
    let s = serde_json::json!({
        "method": runs.first().map(|(_, m)| m["method"].clone()),
        "seeds": a.seeds,
        "median_success_rate": by_id.as_ref().map(success),
        "median_wrong_target_rate": by_id.as_ref().map(wrong),
        "by_person": {"median_success_rate": by_person.as_ref().map(success), "median_wrong_target_rate": by_person.as_ref().map(wrong)},
        "runs": runs.iter().map(|(seed, m)| serde_json::json!({"seed": seed, "means": m})).collect::<Vec<_>>(),
    });
    std::fs::write(a.out.join("seeds.json"), serde_json::to_string_pretty(&s)? + "\n")?;
    if let Some(v) = &by_id {
        println!("\nmedian over {} trainer seeds of each seed's mean: {v}", runs.len());
    }
    if let Some(v) = &by_person {
        println!("by person: {v}");
    }
    println!("seeds in {}", a.out.join("seeds.json").display());
    Ok(())
}

/// `--seeds` runs (of `eval follow`, or one view of `eval pets09`'s means): each seed's
/// (seed, success, wrong target) and the medians.
struct SeedMedians {
    each: Vec<(u64, f64, f64)>,
    success: f64,
    wrong: f64,
}

impl SeedMedians {
    fn of(each: Vec<(u64, f64, f64)>) -> SeedMedians {
        let median = |f: fn(&(u64, f64, f64)) -> f64| crate::bench::median(each.iter().map(f).collect());
        SeedMedians { success: median(|r| r.1), wrong: median(|r| r.2), each }
    }
}

impl std::fmt::Display for SeedMedians {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let each: Vec<String> = self.each.iter().map(|(seed, s, w)| format!("{seed}: {s:.3} / {w:.3}")).collect();
        write!(f, "success {:.3}, wrong target {:.3} (runs: {})", self.success, self.wrong, each.join(", "))
    }
}

/// Per method, each task's metrics in task order.
type Table = BTreeMap<String, Vec<(u64, FollowMetrics)>>;

/// A task's records scored with `person` as the target: frames where the person is
/// there under another id become target frames. A frame without output there counts
/// as "target not detected" when no track box covers the person (IoU >= 0.5); the
/// records keep whatever was recorded for the task's own id.
fn scored_by_person(records: &[FrameRecord], person: &TargetLabels) -> Vec<FrameRecord> {
    records
        .iter()
        .map(|r| {
            let mut r = r.clone();
            let g = person.get(r.frame as usize);
            if r.gt.is_none() {
                if let (Some(g), Some(d)) = (g, &r.decision) {
                    let boxes: Vec<rpf_proto::BBox> = d.tracks.iter().filter_map(|t| t.bbox).collect();
                    r.target_detected = Some(detected(&boxes, &g));
                }
            }
            r.gt = g;
            r.ignored = person.is_ignored(r.frame as usize);
            r
        })
        .collect()
}

fn tasks_csv(methods: &[(String, String)], table: &Table) -> String {
    let mut csv = String::from(
        "method,task,frames,target_frames,success_rate,success_iou50,wrong_target_rate,id_switches,reacquisitions,never_reacquired,\
         fail_id_switch,fail_wrong_reidentification,fail_not_detected,fail_not_reidentified,fail_output_while_absent\n",
    );
    for (reid, _) in methods {
        for (id, m) in &table[reid] {
            let never = m.reacquisitions.iter().filter(|r| r.frames.is_none()).count();
            let f = &m.failures;
            csv += &format!(
                "{reid},{id},{},{},{:.4},{:.4},{:.4},{},{},{never},{},{},{},{},{}\n",
                m.frames,
                m.target_frames,
                m.success_rate,
                m.success_iou50,
                m.wrong_target_rate,
                m.id_switches,
                m.reacquisitions.len(),
                f.id_switch,
                f.wrong_reidentification,
                f.not_detected,
                f.not_reidentified,
                f.output_while_absent
            );
        }
    }
    csv
}

/// Prints the per-task table, the means and the failed frames; returns the means per method.
fn print_table(tasks: &[u64], methods: &[(String, String)], table: &Table) -> serde_json::Map<String, serde_json::Value> {
    println!("{:<6} {}", "task", methods.iter().map(|(r, _)| format!("{:>22}", format!("{r} success/wrong"))).collect::<String>());
    for (i, id) in tasks.iter().enumerate() {
        let cells: String = methods
            .iter()
            .map(|(r, _)| {
                let m = &table[r][i].1;
                format!("{:>22}", format!("{:.3} / {:.3}", m.success_rate, m.wrong_target_rate))
            })
            .collect();
        println!("{id:<6} {cells}");
    }
    let mut means = serde_json::Map::new();
    let cells: String = methods
        .iter()
        .map(|(r, name)| {
            let rows = &table[r];
            let s = rows.iter().map(|(_, m)| m.success_rate).sum::<f64>() / rows.len() as f64;
            let w = rows.iter().map(|(_, m)| m.wrong_target_rate).sum::<f64>() / rows.len() as f64;
            let mut f = rpf_evaluation::following_metrics::FailureBreakdown::default();
            for (_, m) in rows {
                f.id_switch += m.failures.id_switch;
                f.wrong_reidentification += m.failures.wrong_reidentification;
                f.not_detected += m.failures.not_detected;
                f.not_reidentified += m.failures.not_reidentified;
                f.output_while_absent += m.failures.output_while_absent;
            }
            means.insert(
                r.clone(),
                serde_json::json!({"method": name, "mean_success_rate": s, "mean_wrong_target_rate": w, "tasks": rows.len(), "failed_frames": f}),
            );
            format!("{:>22}", format!("{s:.3} / {w:.3}"))
        })
        .collect();
    println!("{:<6} {cells}", "mean");
    for (r, _) in methods {
        let f = &means[r]["failed_frames"];
        println!(
            "{r}: failed frames over all tasks — id switch {}, wrong re-identification {}, target not detected {}, not re-identified {}, output while absent {}",
            f["id_switch"], f["wrong_reidentification"], f["not_detected"], f["not_reidentified"], f["output_while_absent"]
        );
    }
    means
}

#[cfg(test)]
mod tests {
    use super::*;
    use rpf_proto::BBox;

    #[test]
    fn init_picks_the_first_labelled_frame_a_given_frame_or_a_given_box() {
        let b = |x: f32| Some(BBox { x, y: 0.0, w: 10.0, h: 20.0 });
        let labels = TargetLabels { frames: vec![None, None, b(1.0), None, b(2.0), b(3.0)], ignored: Default::default() };
        let frames = |v: Vec<(u64, BBox)>| v.iter().map(|(f, _)| *f).collect::<Vec<_>>();
        assert_eq!(frames(init_boxes("first", &labels).unwrap()), vec![2, 4, 5]);
        assert_eq!(frames(init_boxes("3", &labels).unwrap()), vec![4, 5]);
        assert_eq!(init_boxes("7,1,2,3,4", &labels).unwrap(), vec![(7, BBox { x: 1.0, y: 2.0, w: 3.0, h: 4.0 })]);
        for bad in ["6", "x", "1,2", "1,2,3,4,y"] {
            let e = init_boxes(bad, &labels).unwrap_err().to_string();
            assert!(e.contains("--init"), "{bad}: {e}");
        }
    }
}
