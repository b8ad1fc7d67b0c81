//! The services as deployed, on a recorded source: a router and the services as
//! child processes (`rpf launch`), the camera started once every other service
//! is up, and a collector here that records every `TargetState` and `Tracks`
//! message, polls each service's stats and peak memory, and follows the
//! trainer's status. `rpf eval follow --mode realtime` scores what it
//! recorded; `rpf bench pipeline` reports its rates and timings.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use rpf_proto::pubsub::{Delivery, Subscriber};
use rpf_proto::topics::{CMD_VEL, DETECTIONS, TARGET, TRACKS, TRAINER_STATUS};
use rpf_proto::{BBox, Keys, ServiceStatus, TargetState, TrainerStatus, VelocityCommand};
use tokio::sync::{mpsc, watch};

use crate::launch::{self, LaunchArgs};

/// What to run.
#[derive(Debug, Clone)]
pub struct RunSpec {
    pub robot: String,
    /// The run's own router (a free loopback port).
    pub router: String,
    pub config: PathBuf,
    /// Every service but the camera, which starts once these are up.
    pub services: Vec<String>,
    /// `service=ARGS` as for `rpf launch --args`.
    pub extra: Vec<String>,
    /// The camera's arguments.
    pub camera: Vec<String>,
    pub log: String,
    /// Print the monitor's table this often (the demo) instead of a progress line.
    pub monitor_every: Option<Duration>,
    /// Record every topic into this MCAP file, from before the camera starts.
    pub record: Option<PathBuf>,
}

/// What the collector saw.
#[derive(Debug, Default)]
pub struct RunRecord {
    pub targets: BTreeMap<u64, TargetState>,
    /// Seconds since the camera started, per `TargetState`, in arrival order.
    pub target_arrivals: Vec<f64>,
    pub tracks: BTreeMap<u64, Vec<(u64, BBox)>>,
    /// The follower's command for each frame (the last one given for it).
    pub commands: BTreeMap<u64, VelocityCommand>,
    /// Person boxes perception published, per frame.
    pub detections: BTreeMap<u64, Vec<BBox>>,
    /// The last stats answer of each service.
    pub stats: BTreeMap<String, ServiceStatus>,
    /// Peak resident memory (VmHWM, KiB) of each service's process.
    pub peak_rss_kib: BTreeMap<String, u64>,
    /// (seconds since the camera started, status).
    pub trainer: Vec<(f64, TrainerStatus)>,
    /// Seconds from the camera's start to its end.
    pub camera_s: f64,
    /// Services that could not run (not implemented, or not startable).
    pub missing: Vec<String>,
    /// Frames the camera published (from its stats).
    pub frames_published: u64,
}

/// Where frames were lost in a run (see [`RunRecord::stage_drops`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct StageDrops {
    pub perception: u64,
    pub tracker: u64,
    pub reid: u64,
    pub reid_carried: u64,
}

impl RunRecord {
    /// Target states per second while they flowed (first to last).
    pub fn target_hz(&self) -> f64 {
        match (self.target_arrivals.first(), self.target_arrivals.last()) {
            (Some(a), Some(b)) if b > a => (self.target_arrivals.len() - 1) as f64 / (b - a),
            _ => 0.0,
        }
    }

    /// The camera's frames: its count from its last stats answer, which may
    /// predate its last frames, or more where later frames were seen downstream.
    pub fn camera_frames(&self) -> u64 {
        let last_seen = self.targets.keys().chain(self.tracks.keys()).max().map_or(0, |f| f + 1);
        self.frames_published.max(last_seen)
    }

    /// Frames each stage was given and published nothing for, of the camera's
    /// frames `0..camera_frames`: perception (frames without detections), the
    /// tracker (detections without tracks), reid (tracks without a target
    /// state); and the target states reid carried from the tracker's ids
    /// without deciding (no pixels, or behind: `TargetReid::carry`).
    pub fn stage_drops(&self, camera_frames: u64) -> StageDrops {
        let lost = |inputs: &mut dyn Iterator<Item = u64>, outputs: &dyn Fn(u64) -> bool| inputs.filter(|f| !outputs(*f)).count() as u64;
        StageDrops {
            perception: lost(&mut (0..camera_frames), &|f| self.detections.contains_key(&f)),
            tracker: lost(&mut self.detections.keys().copied(), &|f| self.tracks.contains_key(&f)),
            reid: lost(&mut self.tracks.keys().copied(), &|f| self.targets.contains_key(&f)),
            reid_carried: self.targets.values().filter(|s| s.carried).count() as u64,
        }
    }

    /// Trainer steps per second between its first and last status with steps.
    pub fn ocl_steps_per_s(&self) -> f64 {
        let stepping: Vec<&(f64, TrainerStatus)> = self.trainer.iter().filter(|(_, s)| s.steps > 0).collect();
        match (stepping.first(), stepping.last()) {
            (Some(a), Some(b)) if b.0 > a.0 => (b.1.steps - a.1.steps) as f64 / (b.0 - a.0),
            _ => 0.0,
        }
    }

    /// What a recording says about the run, as the collector would have recorded it
    /// live: target states, tracks, commands, detections and trainer statuses by
    /// frame, the frames the camera published (from its frames). Times are from the
    /// first camera frame's arrival.
    pub fn from_recording(reader: &rpf_recording::RecordingReader) -> anyhow::Result<RunRecord> {
        use rpf_proto::topics::FRAMES;
        let mut r = RunRecord::default();
        let mut start: Option<u64> = None;
        let mut last = 0u64;
        for m in reader.messages()? {
            let m = m?;
            let since = |start: Option<u64>| start.map_or(0.0, |s| m.log_time_ns.saturating_sub(s) as f64 / 1e9);
            if is_topic(&m.key, FRAMES) {
                start.get_or_insert(m.log_time_ns);
                last = m.log_time_ns;
                r.frames_published += 1;
            } else if is_topic(&m.key, TARGET) {
                let (_, t) = rpf_proto::decode::<TargetState>(&m.envelope)?;
                r.target_arrivals.push(since(start));
                r.targets.insert(t.frame_seq, t);
            } else if is_topic(&m.key, TRACKS) {
                let (_, t) = rpf_proto::decode::<rpf_proto::Tracks>(&m.envelope)?;
                r.tracks.insert(t.frame_seq, t.tracks.iter().map(|t| (t.id, t.bbox)).collect());
            } else if is_topic(&m.key, CMD_VEL) {
                let (_, c) = rpf_proto::decode::<VelocityCommand>(&m.envelope)?;
                r.commands.insert(c.frame_seq, c);
            } else if is_topic(&m.key, DETECTIONS) {
                let (_, d) = rpf_proto::decode::<rpf_proto::Detections>(&m.envelope)?;
                r.detections.insert(d.frame_seq, d.persons.iter().map(|p| p.bbox).collect());
            } else if is_topic(&m.key, TRAINER_STATUS) {
                let (_, s) = rpf_proto::decode::<TrainerStatus>(&m.envelope)?;
                r.trainer.push((since(start), s));
            }
        }
        r.camera_s = start.map_or(0.0, |s| (last - s) as f64 / 1e9);
        Ok(r)
    }
}

/// VmHWM of a process on this host, KiB.
fn peak_rss_kib(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines().find(|l| l.starts_with("VmHWM:"))?.split_whitespace().nth(1)?.parse().ok()
}

async fn poll_stats(session: &zenoh::Session, keys: &Keys, record: &Mutex<RunRecord>) {
    let Ok(replies) = session.get(keys.all_stats()).timeout(Duration::from_millis(500)).await else { return };
    while let Ok(reply) = replies.recv_async().await {
        let Ok(sample) = reply.result() else { continue };
        let Ok((_, st)) = rpf_proto::decode::<ServiceStatus>(&sample.payload().to_bytes()) else { continue };
        let mut r = record.lock().expect("record lock");
        if let Some(kib) = peak_rss_kib(st.pid) {
            let e = r.peak_rss_kib.entry(st.service.clone()).or_default();
            *e = (*e).max(kib);
        }
        r.stats.insert(st.service.clone(), st);
    }
}

/// The services that answer on their stats key now.
async fn alive_services(session: &zenoh::Session, keys: &Keys) -> Vec<String> {
    let mut out = Vec::new();
    if let Ok(replies) = session.liveliness().get(keys.all_liveliness()).timeout(Duration::from_millis(500)).await {
        while let Ok(reply) = replies.recv_async().await {
            if let Ok(sample) = reply.result() {
                if let Some((service, _)) = keys.parse_liveliness(sample.key_expr().as_str()) {
                    out.push(service);
                }
            }
        }
    }
    out
}

/// Run it: services up, then the camera to its end, then a drain of at most `drain`.
pub async fn run(spec: &RunSpec, drain: Duration) -> anyhow::Result<RunRecord> {
    let keys = Keys::new(&spec.robot)?;
    let (stop_tx, stop_rx) = watch::channel(false);
    let signal = launch::stop_on_signal();
    {
        let stop_tx = stop_tx.clone();
        let mut signal = signal.clone();
        tokio::spawn(async move {
            if signal.wait_for(|s| *s).await.is_ok() {
                let _ = stop_tx.send(true);
            }
        });
    }
    // Events go to the console; services that ended (e.g. not implemented) are noted so nobody waits for them.
    let (tx, mut rx) = mpsc::unbounded_channel::<launch::Event>();
    let (print_tx, print_rx) = mpsc::unbounded_channel();
    let printer = launch::print_events(print_rx);
    let ended: Arc<Mutex<Vec<String>>> = Arc::default();
    let ended_w = ended.clone();
    tokio::spawn(async move {
        while let Some(e) = rx.recv().await {
            if let launch::Event::Done { name, .. } = &e {
                ended_w.lock().expect("ended lock").push(name.clone());
            }
            let _ = print_tx.send(e);
        }
    });
    let services = launch::plan(
        &LaunchArgs {
            services: spec.services.clone(),
            robot: spec.robot.clone(),
            config: spec.config.clone(),
            router: spec.router.clone(),
            no_router: false,
            extra: spec.extra.clone(),
        },
        &spec.log,
    )?;
    // A run is meaningless without every service (and the camera): say which binary is missing
    // now, instead of waiting for services that will never announce themselves.
    launch::ensure_binaries(spec.services.iter().map(String::as_str).chain(["camera"]))?;
    let pipeline = tokio::spawn(launch::run_plan(services, Some(spec.router.clone()), stop_rx.clone(), tx.clone(), None));
    let result = collect(spec, &keys, stop_rx, tx, drain, &ended).await;
    let _ = stop_tx.send(true);
    let report = pipeline.await??;
    let mut record = result?;
    let _ = tokio::time::timeout(Duration::from_secs(1), printer).await;
    record.missing = report.missing().into_iter().map(String::from).collect();
    Ok(record)
}

async fn collect(
    spec: &RunSpec,
    keys: &Keys,
    stop: watch::Receiver<bool>,
    events: mpsc::UnboundedSender<launch::Event>,
    drain: Duration,
    ended: &Mutex<Vec<String>>,
) -> anyhow::Result<RunRecord> {
    launch::wait_for_tcp(&spec.router, Duration::from_secs(15)).await?;
    let session = rpf_proto::session::ZenohArgs::client_of(&spec.router).open().await?;
    let stats = rpf_proto::stats::StatsRegistry::new("collector", 0);
    let targets = Subscriber::declare(&session, keys, TARGET, Delivery::All(4096), &stats).await?;
    let tracks = Subscriber::declare(&session, keys, TRACKS, Delivery::All(4096), &stats).await?;
    let trainer = Subscriber::declare(&session, keys, TRAINER_STATUS, Delivery::All(256), &stats).await?;
    let detections = Subscriber::declare(&session, keys, DETECTIONS, Delivery::All(4096), &stats).await?;
    let commands = Subscriber::declare(&session, keys, CMD_VEL, Delivery::All(4096), &stats).await?;
    // Models load before a service announces itself; wait for all of them.
    let up_since = Instant::now();
    loop {
        let alive = alive_services(&session, keys).await;
        let ended = ended.lock().expect("ended lock").clone();
        if spec.services.iter().all(|s| alive.contains(s) || ended.contains(s)) {
            break;
        }
        anyhow::ensure!(!*stop.borrow(), "stopped while waiting for the services");
        anyhow::ensure!(up_since.elapsed() < Duration::from_secs(180), "services not up after 180 s (alive: {alive:?})");
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
    // Their subscribers are declared right after the announcement.
    tokio::time::sleep(Duration::from_millis(500)).await;
    eprintln!("[realtime] {} up after {:.1} s; camera starts", spec.services.join(", "), up_since.elapsed().as_secs_f64());
    let camera = launch::plan(
        &LaunchArgs {
            services: vec!["camera".into()],
            robot: spec.robot.clone(),
            config: spec.config.clone(),
            router: spec.router.clone(),
            no_router: true,
            extra: vec![format!("camera={}", shlex::try_join(spec.camera.iter().map(String::as_str))?)],
        },
        &spec.log,
    )?;
    let monitor = match spec.monitor_every {
        Some(_) => Some(crate::monitor::Monitor::start(&session, keys.clone()).await?),
        None => None,
    };
    let recorder = match &spec.record {
        Some(path) => Some(rpf_recording::Recorder::start(&session, keys, path).await?),
        None => None,
    };
    let mut poll = tokio::time::interval(spec.monitor_every.unwrap_or(Duration::from_secs(1)));
    let started = Instant::now();
    let mut next_line_s = 10;
    let mut camera = tokio::spawn(launch::run_plan(camera, None, stop.clone(), events, Some("camera".into())));
    let record = Arc::new(Mutex::new(RunRecord::default()));
    let mut camera_done: Option<Instant> = None;
    let mut last_target = Instant::now();
    loop {
        if let Some(done) = camera_done {
            if last_target.elapsed() > Duration::from_secs(2) || done.elapsed() > drain || *stop.borrow() {
                break;
            }
        }
        tokio::select! {
            r = &mut camera, if camera_done.is_none() => {
                r??;
                record.lock().expect("record lock").camera_s = started.elapsed().as_secs_f64();
                camera_done = Some(Instant::now());
                // Stats while every service still runs.
                poll_stats(&session, keys, &record).await;
            }
            m = targets.recv() => {
                let m = m?;
                last_target = Instant::now();
                let mut r = record.lock().expect("record lock");
                r.target_arrivals.push(started.elapsed().as_secs_f64());
                r.targets.insert(m.msg.frame_seq, m.msg);
            }
            m = tracks.recv() => {
                let m = m?;
                let boxes = m.msg.tracks.iter().map(|t| (t.id, t.bbox)).collect();
                record.lock().expect("record lock").tracks.insert(m.msg.frame_seq, boxes);
            }
            m = commands.recv() => {
                let m = m?;
                record.lock().expect("record lock").commands.insert(m.msg.frame_seq, m.msg);
            }
            m = detections.recv() => {
                let m = m?;
                let boxes = m.msg.persons.iter().map(|p| p.bbox).collect();
                record.lock().expect("record lock").detections.insert(m.msg.frame_seq, boxes);
            }
            m = trainer.recv() => {
                let m = m?;
                record.lock().expect("record lock").trainer.push((started.elapsed().as_secs_f64(), m.msg));
            }
            _ = poll.tick() => {
                poll_stats(&session, keys, &record).await;
                if let Some(m) = &monitor {
                    println!("{}", crate::monitor::render(&m.snapshot(&session).await));
                    continue;
                }
                let r = record.lock().expect("record lock");
                let s = started.elapsed().as_secs();
                if s >= next_line_s {
                    // No end is known while the run goes: a line every 10 s.
                    next_line_s = s + 10;
                    tracing::info!("[realtime] {s} s: {} target states, {} track frames", r.targets.len(), r.tracks.len());
                }
            }
        }
    }
    eprintln!();
    poll_stats(&session, keys, &record).await;
    drop(monitor);
    if let Some(r) = recorder {
        let report = r.finish().await?;
        tracing::info!(messages = report.messages, skipped = report.skipped, "recording written");
    }
    let _ = session.close().await;
    let mut record = std::mem::take(&mut *record.lock().expect("record lock"));
    record.frames_published = record.stats.get("camera").and_then(|st| st.topics.iter().find(|t| t.key.ends_with("/camera/frames"))).map_or(0, |t| t.messages);
    Ok(record)
}

/// `configs/rpf.toml` with some keys replaced, written to `path` (the run's own config).
pub fn write_config(base: &Path, overrides: &[(&str, &str, toml::Value)], path: &Path) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(base).with_context(|| format!("reading {}", base.display()))?;
    let mut doc: toml::Table = text.parse().with_context(|| format!("parsing {}", base.display()))?;
    for (section, key, value) in overrides {
        let t = doc.entry(section.to_string()).or_insert_with(|| toml::Value::Table(Default::default()));
        t.as_table_mut().with_context(|| format!("{}: [{section}] is not a table", base.display()))?.insert(key.to_string(), value.clone());
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(path, toml::to_string(&doc)?).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// What the annotated video shows of one frame besides the tracks.
#[derive(Debug, Clone, Default)]
pub struct FrameView {
    pub target_track: Option<u64>,
    pub target_box: Option<BBox>,
    pub state: rpf_evaluation::frame_state::FrameState,
    pub confidence: f32,
    pub weights_version: u64,
    pub ground_truth: Option<BBox>,
    /// Each track's target confidence.
    pub scores: Vec<(u64, f32)>,
}

/// Where the annotated video's pictures come from.
#[derive(Clone, Copy)]
pub enum VideoFrames<'a> {
    /// The source file again (replayed if it is shorter than the run, as the camera's `--loop` does).
    Source(&'a str),
    /// The camera frames of a recording, by sequence number.
    Recording(&'a rpf_recording::RecordingReader),
}

/// The annotated video of a run, drawn afterwards from what was recorded
/// (so drawing and encoding never compete with the pipeline while it runs).
pub fn render_video(
    frames_from: VideoFrames<'_>,
    path: &Path,
    frames: u64,
    tracks: &BTreeMap<u64, Vec<(u64, BBox)>>,
    view: impl Fn(u64) -> FrameView,
) -> anyhow::Result<PathBuf> {
    use rpf_evaluation::annotated_video::{annotate, Annotation, VideoWriter};
    let mut pictures = Pictures::open(frames_from)?;
    let mut video: Option<VideoWriter> = None;
    let none = Vec::new();
    let mut progress = rpf_runtime::progress::Progress::new("annotated video", frames, "frames");
    for frame in 0..frames {
        let Some(mut img) = pictures.get(frame)? else { break };
        if video.is_none() {
            video = Some(VideoWriter::create(path, img.width, img.height, pictures.fps)?);
        }
        let v = view(frame);
        let a = Annotation {
            frame,
            tracks: tracks.get(&frame).unwrap_or(&none),
            target_track: v.target_track,
            target_box: v.target_box,
            state: v.state,
            confidence: v.confidence,
            weights_version: v.weights_version,
            ground_truth: v.ground_truth,
            scores: &v.scores,
        };
        annotate(&mut img.data, img.width, img.height, &a);
        video.as_mut().expect("created above").write(&img.data)?;
        progress.set(frame + 1);
    }
    progress.finish();
    let video = video.with_context(|| format!("no pictures for the annotated video {}", path.display()))?;
    Ok(video.finish()?)
}

type FrameIter<'a> = Box<dyn Iterator<Item = anyhow::Result<(u64, rpf_perception::image::RgbImage)>> + 'a>;

/// The run's pictures, frame by frame.
struct Pictures<'a> {
    fps: f64,
    source: Option<(rpf_camera::source::SourceSpec, Box<dyn rpf_camera::source::FrameSource>)>,
    recorded: Option<std::iter::Peekable<FrameIter<'a>>>,
    last: Option<rpf_perception::image::RgbImage>,
}

impl<'a> Pictures<'a> {
    fn open(from: VideoFrames<'a>) -> anyhow::Result<Pictures<'a>> {
        use rpf_camera::source::{open_source, SourceSpec};
        match from {
            VideoFrames::Source(source) => {
                let spec = SourceSpec::parse(source)?;
                let src = open_source(&spec, &Default::default()).with_context(|| format!("opening {source}"))?;
                let fps = src.info().fps;
                Ok(Pictures { fps, source: Some((spec, src)), recorded: None, last: None })
            }
            VideoFrames::Recording(reader) => {
                let frames = recorded_frames(reader)?;
                let fps = recorded_fps(reader)?;
                Ok(Pictures { fps, source: None, recorded: Some(frames.peekable()), last: None })
            }
        }
    }

    fn get(&mut self, frame: u64) -> anyhow::Result<Option<rpf_perception::image::RgbImage>> {
        use rpf_camera::source::open_source;
        if let Some((spec, src)) = &mut self.source {
            let pixels = match src.next_frame()? {
                Some(p) => p,
                None => {
                    *src = open_source(spec, &Default::default())?;
                    match src.next_frame()? {
                        Some(p) => p,
                        None => return Ok(None),
                    }
                }
            };
            return Ok(Some(crate::detect::to_rgb(pixels)?));
        }
        let frames = self.recorded.as_mut().expect("a source or a recording");
        // A frame the recording lacks shows the one before it.
        while let Some(next) = frames.peek() {
            match next {
                Ok((seq, _)) if *seq < frame => {
                    frames.next();
                }
                Ok((seq, _)) if *seq == frame => {
                    let (_, img) = frames.next().expect("peeked")?;
                    self.last = Some(img);
                    break;
                }
                Ok(_) => break,
                Err(_) => return Err(frames.next().expect("peeked").expect_err("peeked an error")),
            }
        }
        Ok(self.last.clone())
    }
}

/// The camera frames of a recording, in recorded order, as pictures.
fn recorded_frames(reader: &rpf_recording::RecordingReader) -> anyhow::Result<FrameIter<'_>> {
    Ok(Box::new(reader.messages_on(|key| is_topic(key, rpf_proto::topics::FRAMES))?.map(|m| {
        let (_, f) = rpf_proto::decode::<rpf_proto::Frame>(&m?.envelope)?;
        let data = rpf_camera::encoding::frame_rgb(&f).with_context(|| format!("recorded frame {}", f.seq))?;
        Ok((f.seq, rpf_perception::image::RgbImage { width: f.width, height: f.height, data }))
    })))
}

/// Frames per second of a recording's camera: the median gap between capture times.
fn recorded_fps(reader: &rpf_recording::RecordingReader) -> anyhow::Result<f64> {
    let mut captures = Vec::new();
    for m in reader.messages_on(|key| is_topic(key, rpf_proto::topics::FRAMES))? {
        captures.push(rpf_proto::decode_header(&m?.envelope)?.capture_ns);
    }
    let mut gaps: Vec<u64> = captures.windows(2).filter_map(|w| w[1].checked_sub(w[0])).filter(|g| *g > 0).collect();
    gaps.sort_unstable();
    Ok(gaps.get(gaps.len() / 2).map_or(10.0, |g| 1e9 / *g as f64))
}

/// Whether a recorded key is `topic`'s, for any robot.
fn is_topic<M: rpf_proto::Message>(key: &str, topic: rpf_proto::Topic<M>) -> bool {
    rpf_proto::keys::split_topic_key(key).is_some_and(|(_, service, name)| (service, name) == (topic.service, topic.name))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn status(steps: u64) -> TrainerStatus {
        TrainerStatus { steps, ..Default::default() }
    }

    #[test]
    fn rates_count_from_the_first_to_the_last_message_that_flowed() {
        let mut r = RunRecord { target_arrivals: vec![1.0, 1.5, 2.0, 3.0], ..Default::default() };
        // Four states over 2 s: three intervals.
        assert!((r.target_hz() - 1.5).abs() < 1e-9);
        // Statuses before the first step do not count; 30 steps in 10 s.
        r.trainer = vec![(0.0, status(0)), (5.0, status(10)), (10.0, status(25)), (15.0, status(40))];
        assert!((r.ocl_steps_per_s() - 3.0).abs() < 1e-9);
        assert_eq!(RunRecord::default().target_hz(), 0.0);
        assert_eq!(RunRecord { trainer: vec![(2.0, status(5))], ..Default::default() }.ocl_steps_per_s(), 0.0);
    }

    #[test]
    fn a_runs_config_is_the_base_config_with_its_overrides() {
        let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/rpf.toml");
        let out = std::env::temp_dir().join(format!("rpf-realtime-config-{}", std::process::id())).join("run.toml");
        write_config(&base, &[("trainer", "memory", "mir".into()), ("newsection", "key", 3.into())], &out).unwrap();
        let written: toml::Table = std::fs::read_to_string(&out).unwrap().parse().unwrap();
        let original: toml::Table = std::fs::read_to_string(&base).unwrap().parse().unwrap();
        std::fs::remove_dir_all(out.parent().unwrap()).unwrap();
        assert_eq!(written["trainer"]["memory"].as_str(), Some("mir"));
        assert_eq!(written["newsection"]["key"].as_integer(), Some(3));
        // Everything else as it was.
        assert_eq!(written["reid"], original["reid"]);
        assert_eq!(
            written["trainer"].as_table().unwrap().len(),
            original["trainer"].as_table().unwrap().len() + original["trainer"].get("memory").is_none() as usize
        );
        let bad = write_config(Path::new("/nonexistent/rpf.toml"), &[], &out).unwrap_err();
        assert!(format!("{bad:#}").contains("/nonexistent/rpf.toml"), "{bad:#}");
    }
}
