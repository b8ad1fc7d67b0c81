//! Faults on loopback, with real PETS09 frames and their ground-truth tracks
//! (so "the same target" is the labelled person, id 9, present in frames
//! 0–518): reid killed with SIGKILL and restarted; the link between the
//! robot's and the base station's routers cut for 10 s; two robots on one
//! router; reid killed while no trainer could take its samples, and at 20
//! random points while one did; a slow link to the trainer. (The trainer's SIGKILL is in trainer_service.rs.) Recovery times
//! are printed. The tests take turns: each needs both cores.

// The tests take a lock that runs them one at a time, and hold it across awaits on purpose.
#![allow(clippy::await_holding_lock)]

use std::collections::{BTreeMap, BTreeSet};
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::common::*;
use rpf_proto::pubsub::{Delivery, Publisher, Subscriber};
use rpf_proto::stats::StatsRegistry;
use rpf_proto::topics::{CMD_VEL, FRAMES, SAMPLES, SAMPLES_ACK, TARGET, TRACKS, TRAINER_STATUS};
use rpf_proto::{Keys, LifecycleState, Qos, TargetState, Tracks};

const TARGET_ID: u64 = 9;
/// Frames are sent at 5 fps.
const FRAME_PERIOD: Duration = Duration::from_millis(200);

/// The kill tests' own turn, so that they run one after another (and beside the
/// common heavy-test turn). `bench_transport` takes it too.
pub(crate) static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn temp(tag: &str) -> TestDir {
    TestDir::new(&format!("rpf-fault-{tag}"))
}

fn reid(ep: &str, robot: &str, config: &std::path::Path, state: &std::path::Path) -> Command {
    let mut c = Command::new(bin("rpf-reid"));
    c.args(["--robot", robot, "--connect", ep, "--log", "warn", "--target-id", &TARGET_ID.to_string()])
        .arg("--config")
        .arg(config)
        .arg("--state-dir")
        .arg(state)
        .current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

/// The test's camera and tracker: PETS09 frames with their ground-truth tracks.
struct Feed {
    frames: Publisher<rpf_proto::Frame>,
    tracks: Publisher<Tracks>,
    gt: BTreeMap<u64, Vec<rpf_proto::Track>>,
}

impl Feed {
    async fn new(session: &zenoh::Session, keys: &Keys, stats: &StatsRegistry) -> Feed {
        Self::from(session, session, keys, stats).await
    }

    /// Frames from `camera`, tracks from `tracker` (two logins where access control applies).
    async fn from(camera: &zenoh::Session, tracker: &zenoh::Session, keys: &Keys, stats: &StatsRegistry) -> Feed {
        Feed {
            frames: Publisher::declare_with_qos(camera, keys, FRAMES, Qos::Reliable, stats).await.unwrap(),
            tracks: Publisher::declare_with_qos(tracker, keys, TRACKS, Qos::Reliable, stats).await.unwrap(),
            gt: pets_gt_tracks(),
        }
    }

    async fn send(&self, seq: u64) {
        self.frames.put_with_seq(&pets_frame(seq), seq, rpf_proto::now_ns()).await.unwrap();
        let t = Tracks { frame_seq: seq, image_width: 768, image_height: 576, tracks: self.gt.get(&seq).cloned().unwrap_or_default() };
        self.tracks.put_with_seq(&t, seq, rpf_proto::now_ns()).await.unwrap();
    }
}

/// A target state and when it arrived.
#[derive(Clone)]
struct Answer {
    state: TargetState,
    at: Instant,
}

/// Sends `range` at 5 fps; collects the target states that arrive meanwhile.
async fn play(feed: &Feed, range: std::ops::Range<u64>, targets: &Subscriber<TargetState>, answers: &mut Vec<Answer>) {
    for seq in range {
        feed.send(seq).await;
        let until = Instant::now() + FRAME_PERIOD;
        while let Some(r) = targets.recv_timeout(until.saturating_duration_since(Instant::now())).await.unwrap() {
            answers.push(Answer { state: r.msg, at: Instant::now() });
        }
    }
}

/// A restarted reid's first frames: sends from `from` on, a frame at a time,
/// until an answer came (before frame 200); returns the next frame to send.
async fn play_until_answered(feed: &Feed, from: u64, targets: &Subscriber<TargetState>, answers: &mut Vec<Answer>) -> u64 {
    let mut seq = from;
    while answers.is_empty() {
        assert!(seq < 200, "the restarted reid never answered");
        play(feed, seq..seq + 1, targets, answers).await;
        seq += 1;
    }
    seq
}

/// After the last frame: waits (at most 5 s) for the answer to `last`, which a
/// loaded host may deliver after its frame period.
async fn await_answer(last: u64, targets: &Subscriber<TargetState>, answers: &mut Vec<Answer>) {
    let until = Instant::now() + Duration::from_secs(5);
    while !answers.iter().any(|a| a.state.frame_seq == last) {
        match targets.recv_timeout(until.saturating_duration_since(Instant::now())).await.unwrap() {
            Some(r) => answers.push(Answer { state: r.msg, at: Instant::now() }),
            None => return,
        }
    }
}

/// A [`Bus`] with the feed on its session, and a temp dir with `config` for reid.
struct OneRouter {
    bus: Bus,
    tmp: TestDir,
    config: std::path::PathBuf,
    state: std::path::PathBuf,
    feed: Feed,
}

impl OneRouter {
    async fn new(tag: &str, config: &str) -> OneRouter {
        let tmp = temp(tag);
        let config_path = tmp.join("rpf.toml");
        std::fs::write(&config_path, config).unwrap();
        let bus = Bus::new(tag).await;
        let feed = Feed::new(&bus.session, &bus.keys, &bus.stats).await;
        OneRouter { state: tmp.join("reid-state"), tmp, config: config_path, bus, feed }
    }

    fn reid(&self) -> Command {
        reid(&self.bus.ep, &self.bus.robot, &self.config, &self.state)
    }
}

/// Reid started with no trainer, given PETS09's frames 0–24: every learning
/// frame's samples wait in its outbox, unacknowledged. Returns a subscriber of
/// the samples topic (declared before reid started), reid, its answers and the
/// frames it learned from.
async fn learn_without_a_trainer(bench: &OneRouter) -> (Subscriber<rpf_proto::TrainingSamples>, Guard, Vec<Answer>, BTreeSet<u64>) {
    let OneRouter { feed, bus: Bus { keys, session, stats, targets, .. }, .. } = bench;
    let samples = Subscriber::declare(session, keys, SAMPLES, Delivery::All(1024), stats).await.unwrap();
    let reid = Guard::spawn(&mut bench.reid());
    // Reid subscribes to tracks last: subscribed means ready.
    assert!(feed.tracks.wait_for_subscribers(Duration::from_secs(60)).await.unwrap(), "reid never subscribed");
    let mut answers = Vec::new();
    play(feed, 0..25, targets, &mut answers).await;
    await_answer(24, targets, &mut answers).await;
    let learned = answers.iter().filter(|a| a.state.learned).map(|a| a.state.frame_seq).collect();
    (samples, reid, answers, learned)
}

/// A trainer appears (its liveliness token, kept alive by the caller): reid's
/// samples messages that come then (seq → frame, producer), until every frame of
/// `learned` is among them or 30 s have passed.
async fn samples_for_a_trainer(
    session: &zenoh::Session,
    keys: &Keys,
    samples: &Subscriber<rpf_proto::TrainingSamples>,
    learned: &BTreeSet<u64>,
    trainer_id: u64,
) -> (zenoh::liveliness::LivelinessToken, BTreeMap<u64, (u64, u64)>) {
    let token = session.liveliness().declare_token(keys.liveliness("trainer", trainer_id)).await.unwrap();
    let mut got: BTreeMap<u64, (u64, u64)> = BTreeMap::new();
    let until = Instant::now() + Duration::from_secs(30);
    while !learned.iter().all(|f| got.values().any(|(frame, _)| frame == f)) {
        let Some(m) = samples.recv_timeout(until.saturating_duration_since(Instant::now())).await.unwrap() else { break };
        got.insert(m.msg.seq, (m.msg.frame_seq, m.header.producer));
    }
    (token, got)
}

/// The learning frames none of whose samples came.
fn lost(got: &BTreeMap<u64, (u64, u64)>, learned: &BTreeSet<u64>) -> Vec<u64> {
    let frames: BTreeSet<u64> = got.values().map(|(f, _)| *f).collect();
    learned.difference(&frames).copied().collect()
}

/// Every learning frame's samples came, in one chain under one producer, numbered 1, 2, … without a gap.
fn assert_one_unbroken_chain(got: &BTreeMap<u64, (u64, u64)>, learned: &BTreeSet<u64>) {
    let lost = lost(got, learned);
    assert!(lost.is_empty(), "samples of the killed reid's learning frames {lost:?} never reached the trainer");
    let producers: BTreeSet<u64> = got.values().map(|(_, p)| *p).collect();
    assert_eq!(producers.len(), 1, "one chain, continued under the killed reid's producer id: {producers:x?}");
    let seqs: Vec<u64> = got.keys().copied().collect();
    assert_eq!(seqs, (1..=seqs.len() as u64).collect::<Vec<_>>(), "numbered 1, 2, … without a gap");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_reid_continues_on_the_same_target_from_its_snapshot() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let bench = OneRouter::new("reidkill", "[reid]\nsnapshot_interval_ms = 500\n[trainer]\npublish_interval_ms = 500\nbatch_size = 32\n").await;
    let OneRouter { tmp, config, state, feed, bus: Bus { ep, robot, targets, session, keys, .. } } = &bench;
    let mut reid1 = Guard::spawn(&mut bench.reid());
    // The trainer runs too, so the snapshot holds trainer weights that the restarted reid must rebuild.
    let _trainer = Guard::spawn(&mut trainer(ep, robot, config, &tmp.join("trainer-state")));
    // Each subscribes to its input last: subscribed means ready.
    assert!(feed.tracks.wait_for_subscribers(Duration::from_secs(60)).await.unwrap(), "reid never subscribed");
    wait_subscribed(session, keys, SAMPLES, "the trainer").await;

    let mut before = Vec::new();
    play(feed, 0..60, targets, &mut before).await;
    // The kill comes on a frame where reid tracks the labelled person with trainer
    // weights, and its snapshot on disk says so too: what a restart continues from
    // is under test here, not whether the online learning keeps the target through
    // frame 60 (on a loaded host it re-identified there for a few frames, and the
    // snapshot, up to one period older than the kill, was taken then).
    let mut seq = 60;
    let tracking = |a: Option<&Answer>| {
        a.is_some_and(|a| (a.state.state, a.state.target_id) == (LifecycleState::Tracking, Some(TARGET_ID)) && a.state.weights_version > 0)
    };
    let snapshot_tracks = || {
        rpf_reid::snapshot::load(state)
            .is_some_and(|(_, s)| (s.lifecycle.state, s.lifecycle.target) == (LifecycleState::Tracking, Some(TARGET_ID)) && s.weights.is_some())
    };
    while !(tracking(before.last()) && snapshot_tracks()) {
        let last = before.last().map(|a| (a.state.frame_seq, a.state.state, a.state.target_id, a.state.weights_version));
        assert!(
            seq < 120,
            "tracking the labelled person with trainer weights, in the answers and the snapshot, before the kill; last answer (frame, state, target, weights) {last:?}"
        );
        play(feed, seq..seq + 1, targets, &mut before).await;
        seq += 1;
    }
    let last = before.last().unwrap().state.clone();
    if seq > 60 {
        println!("reid tracked the target with trainer weights again at frame {} (the kill waited {} frames)", last.frame_seq, seq - 60);
    }
    sigkill(&mut reid1);
    let killed = Instant::now();

    // Frames go on while reid is down; it is restarted at once (what systemd's Restart=always does).
    let restarted = Instant::now();
    let mut reid2 = Guard::spawn(&mut bench.reid());
    let mut after = Vec::new();
    seq = play_until_answered(feed, seq, targets, &mut after).await;
    play(feed, seq..seq + 25, targets, &mut after).await;
    await_answer(seq + 24, targets, &mut after).await;
    let first = &after[0];
    // The snapshot's trainer weights (at most one snapshot period older than the
    // kill), then the trainer's newest as soon as the latched topic answers.
    assert!(first.state.weights_version > 0, "the restarted reid answers with its snapshot's trainer weights, not the pretrained ones");
    assert!(after.iter().any(|a| a.state.weights_version >= last.weights_version), "the restarted reid gets the trainer's newest weights again");
    let up = first.at.duration_since(restarted);
    let first_frame = first.state.frame_seq;
    let back =
        after.iter().find(|a| a.state.state == LifecycleState::Tracking && a.state.target_id == Some(TARGET_ID)).expect("back in tracking on the target");
    let frames_to_tracking = back.state.frame_seq - first_frame;
    println!(
        "reid killed at v{} weights; restarted {:.2} s later answered frame {first_frame} ({}, target {:?}, v{}); tracking the target again at frame {} = {} frames = {:.1} s of frames after its first answer; down {:.2} s in all",
        last.weights_version, up.as_secs_f64(), rpf_evaluation::frame_state::FrameState::from(first.state.state), first.state.target_id, first.state.weights_version,
        back.state.frame_seq, frames_to_tracking, frames_to_tracking as f64 * FRAME_PERIOD.as_secs_f64(), back.at.duration_since(killed).as_secs_f64()
    );
    assert_eq!(
        (first.state.state, first.state.target_id),
        (LifecycleState::Tracking, Some(TARGET_ID)),
        "the restarted reid continues from its snapshot (a new session would start in initial training)"
    );
    assert!(frames_to_tracking as f64 * FRAME_PERIOD.as_secs_f64() <= 1.0, "back in tracking within 1 s of frames: {frames_to_tracking} frames");
    let wrong: Vec<(u64, Option<u64>)> =
        after.iter().filter(|a| a.state.target_id.is_some_and(|t| t != TARGET_ID)).map(|a| (a.state.frame_seq, a.state.target_id)).collect();
    assert!(wrong.is_empty(), "no wrong-target frame after the restart: {wrong:?}");
    let answered: BTreeSet<u64> = after.iter().map(|a| a.state.frame_seq).collect();
    assert_eq!(answered.len() as u64, seq + 25 - first_frame, "every frame from its first answer on is answered");
    // A clean stop (SIGTERM) writes the snapshot of the last frame answered.
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(reid2.pid() as i32), nix::sys::signal::Signal::SIGTERM).unwrap();
    assert!(reid2.wait_timeout(Duration::from_secs(20)).expect("reid stops on SIGTERM").success());
    let (_, snap) = rpf_reid::snapshot::load(state).expect("a snapshot after the stop");
    let last_answer = after.last().unwrap().state.clone();
    assert_eq!(
        (snap.frame_seq, snap.lifecycle.target, snap.robot.as_str()),
        (last_answer.frame_seq, last_answer.target_id, robot.as_str()),
        "the shutdown snapshot is of the last frame"
    );
    assert!(!snap.memory.is_empty() && snap.weights.is_some(), "it holds the memory and the trainer weights");
    std::fs::remove_dir_all(tmp).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_reid_still_sends_the_samples_no_trainer_had_acknowledged() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let bench = OneRouter::new("reidoutbox", "[reid]\nsnapshot_interval_ms = 500\n").await;
    let OneRouter { tmp, bus: Bus { keys, session, .. }, .. } = &bench;
    let (samples, mut reid1, _, learned) = learn_without_a_trainer(&bench).await;
    assert!(learned.len() >= 10, "reid learned from its first frames (initial training): {learned:?}");
    tokio::time::sleep(Duration::from_millis(700)).await;
    sigkill(&mut reid1);
    assert!(samples.try_recv().is_none(), "nothing was sent while no trainer was reachable");

    // Restarted, it continues its session; then a trainer appears.
    let _reid2 = Guard::spawn(&mut bench.reid());
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let (_trainer, got) = samples_for_a_trainer(session, keys, &samples, &learned, 77).await;
    println!(
        "killed reid learned from {} frames with no trainer; after its restart {} samples messages came, lost {:?}",
        learned.len(),
        got.len(),
        lost(&got, &learned)
    );
    assert_one_unbroken_chain(&got, &learned);
    std::fs::remove_dir_all(tmp).ok();
}

/// A reid that is alive while no frames come keeps its session current: killed
/// after an outage longer than `snapshot_max_age_s` (the camera or the tracker
/// down; in the whole-stack kill test, several services restarting in a row on a
/// loaded host), it continues on the same target and the same sample chain, as
/// it would after a short one. Before, the snapshot was written only after a
/// frame, so the restarted reid took it for a past session and began a new chain.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_reid_killed_after_an_outage_longer_than_the_snapshot_age_continues_its_session() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let bench = OneRouter::new("reidoutage", "[reid]\nsnapshot_interval_ms = 500\nsnapshot_max_age_s = 3\n").await;
    let OneRouter { tmp, state, feed, bus: Bus { keys, session, targets, .. }, .. } = &bench;
    let (samples, mut reid1, before, learned) = learn_without_a_trainer(&bench).await;
    let last = before.last().expect("answers before the outage").state.clone();
    assert_eq!((last.state, last.target_id), (LifecycleState::Tracking, Some(TARGET_ID)), "tracking the labelled person before the outage");
    assert!(!learned.is_empty(), "reid learned before the outage");
    // The outage: no frames for twice the snapshot's age limit.
    tokio::time::sleep(Duration::from_secs(6)).await;
    let age = rpf_reid::snapshot::load(state).expect("a snapshot").1.age();
    assert!(age < Duration::from_secs(3), "the idle reid keeps its snapshot current: {:.1} s old after 6 s without frames", age.as_secs_f64());
    sigkill(&mut reid1);

    let _reid2 = Guard::spawn(&mut bench.reid());
    let mut after = Vec::new();
    play_until_answered(feed, 25, targets, &mut after).await;
    // Continued, it is where the killed one was: tracking the labelled person or, as
    // the same reid unkilled is a few frames on (PETS09 frame 28, pretrained weights
    // only), looking for them again. A new session starts in initial training.
    let first = after[0].state.clone();
    assert!(
        matches!(first.state, LifecycleState::Tracking | LifecycleState::Reidentifying) && first.target_id.is_none_or(|t| t == TARGET_ID),
        "the restarted reid continues the session: its first answer (frame {}) is {:?} on {:?}",
        first.frame_seq,
        first.state,
        first.target_id
    );
    // A trainer appears: what the killed reid learned comes, in its one chain.
    let (_trainer, got) = samples_for_a_trainer(session, keys, &samples, &learned, 78).await;
    println!(
        "after 6 s without frames the snapshot was {:.1} s old; the restarted reid answered frame {} ({:?}, target {:?}); {} samples messages, lost {:?}",
        age.as_secs_f64(),
        first.frame_seq,
        first.state,
        first.target_id,
        got.len(),
        lost(&got, &learned)
    );
    assert_one_unbroken_chain(&got, &learned);
    std::fs::remove_dir_all(tmp).ok();
}

/// issue #17, "counts of every drop": with no trainer reachable, reid keeps only
/// `sample_buffer` messages; what it drops beyond that is counted in its stats and
/// shown by `rpf monitor` (the DROPPED column, and the samples topic in `--json`).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn samples_reid_drops_beyond_its_outbox_show_in_its_stats_and_rpf_monitor() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let bench = OneRouter::new("reiddrops", "[reid]\nsample_buffer = 4\n").await;
    let OneRouter { tmp, bus: Bus { ep, robot, .. }, .. } = &bench;
    let (_, _reid, answers, _) = learn_without_a_trainer(&bench).await;
    let learned = answers.iter().filter(|a| a.state.learned).count() as u64;
    assert!(learned > 4, "reid learned from more frames than its outbox holds: {learned}");
    let monitor = |json: bool| {
        let mut c = Command::new(bin("rpf"));
        c.args(["--log", "warn", "monitor", "--robot", robot, "--mode", "client", "--connect", ep, "--duration", "1.5", "--interval", "1.5"]);
        if json {
            c.arg("--json");
        }
        let out = c.output().unwrap();
        assert!(out.status.success(), "rpf monitor: {}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8(out.stdout).unwrap()
    };
    let snap: serde_json::Value = serde_json::from_str(monitor(true).lines().last().expect("a snapshot")).unwrap();
    let reid = snap["services"].as_array().unwrap().iter().find(|s| s["service"] == "reid").expect("reid in the snapshot");
    let topics = reid["stats"]["topics"].as_array().expect("reid answered its stats query");
    let dropped = topics.iter().find(|t| t["key"].as_str().unwrap().ends_with("/reid/samples")).map(|t| t["dropped"].as_u64().unwrap());
    assert_eq!(dropped, Some(learned - 4), "reid's stats count the samples messages beyond its outbox of 4");
    let table = monitor(false);
    let row = table.lines().find(|l| l.starts_with("reid ")).unwrap_or_else(|| panic!("a reid row in\n{table}"));
    assert!(table.contains("DROPPED") && row.split_whitespace().last() == Some((learned - 4).to_string().as_str()), "the table shows them:\n{table}");
    println!("{learned} learning frames, outbox of 4, no trainer: {} dropped, counted; rpf monitor:\n{table}", learned - 4);
    std::fs::remove_dir_all(tmp).ok();
}

/// The test as the trainer: takes samples messages in chain order (as the
/// trainer's `sample_intake` does: the one before it taken, or none named) and
/// acknowledges the last taken; the frames taken.
struct AckingTrainer {
    samples: Subscriber<rpf_proto::TrainingSamples>,
    acks: Publisher<rpf_proto::SamplesAck>,
    last: BTreeMap<u64, u64>,
    taken: BTreeSet<u64>,
    alive: Option<zenoh::liveliness::LivelinessToken>,
    session: zenoh::Session,
    token: String,
}

impl AckingTrainer {
    async fn new(bus: &Bus) -> AckingTrainer {
        AckingTrainer {
            samples: Subscriber::declare(&bus.session, &bus.keys, SAMPLES, Delivery::All(4096), &bus.stats).await.unwrap(),
            acks: Publisher::declare(&bus.session, &bus.keys, SAMPLES_ACK, &bus.stats).await.unwrap(),
            last: BTreeMap::new(),
            taken: BTreeSet::new(),
            alive: None,
            session: bus.session.clone(),
            token: bus.keys.liveliness("trainer", 79),
        }
    }

    /// Holds its liveliness token or not: reid sends samples only to a trainer it sees alive.
    async fn set_alive(&mut self, alive: bool) {
        match (alive, self.alive.take()) {
            (true, None) => self.alive = Some(self.session.liveliness().declare_token(self.token.clone()).await.unwrap()),
            (true, Some(t)) => self.alive = Some(t),
            (false, Some(t)) => t.undeclare().await.unwrap(),
            (false, None) => {}
        }
    }

    /// Takes and acknowledges what has arrived.
    async fn take(&mut self) {
        while let Some(m) = self.samples.try_recv() {
            let producer = m.header.producer;
            let last = self.last.get(&producer).copied();
            if last.is_none_or(|l| m.msg.seq > l && m.msg.previous_seq.is_none_or(|p| p <= l)) {
                self.last.insert(producer, m.msg.seq);
                self.taken.insert(m.msg.frame_seq);
            }
            if let Some(&seq) = self.last.get(&producer) {
                self.acks.put(&rpf_proto::SamplesAck { producer, seq }, rpf_proto::now_ns()).await.unwrap();
            }
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reid_killed_at_20_random_points_loses_no_sample() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let bench = OneRouter::new("reidkills", "[reid]\nsnapshot_interval_ms = 300\n").await;
    let OneRouter { tmp, feed, state, bus, .. } = &bench;
    let mut trainer = AckingTrainer::new(bus).await;
    trainer.set_alive(true).await;
    let mut reid = Guard::spawn(&mut bench.reid());
    // Reid subscribes to tracks last: subscribed means ready.
    assert!(feed.tracks.wait_for_subscribers(Duration::from_secs(60)).await.unwrap(), "reid never subscribed");
    let mut answers: Vec<TargetState> = Vec::new();
    let mut frame = 0;
    // Frames at 5 fps; the test takes samples between them.
    let mut play = async |frames: u64, trainer: &mut AckingTrainer, answers: &mut Vec<TargetState>| {
        for _ in 0..frames {
            feed.send(frame).await;
            frame += 1;
            let until = Instant::now() + FRAME_PERIOD;
            while let Some(r) = bus.targets.recv_timeout(until.saturating_duration_since(Instant::now()).min(Duration::from_millis(20))).await.unwrap() {
                answers.push(r.msg);
            }
            trainer.take().await;
            tokio::time::sleep(until.saturating_duration_since(Instant::now())).await;
        }
    };
    // A session to continue first: its first snapshot.
    play(10, &mut trainer, &mut answers).await;
    while rpf_reid::snapshot::load(state).is_none() {
        play(1, &mut trainer, &mut answers).await;
    }
    // Each kill once this life of reid has answered 1–8 frames: counted in
    // answers, not frames sent, so every life does some work however long its
    // start takes on a loaded machine (counted in frames sent, a CI run's lives
    // answered 42–49 of 120 frames, and one alone 51). Before each kill the
    // trainer is reachable or not (a base station coming and going), so some
    // kills find samples waiting.
    let mut lcg: u64 = 0x5eed;
    let mut waiting_at_kill = 0;
    for kill in 0..20 {
        lcg = lcg.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        trainer.set_alive((lcg >> 62) & 1 == 1).await;
        let (before, wanted) = (answers.len(), 1 + (lcg >> 33) as usize % 8);
        let mut sent = 0;
        while answers.len() - before < wanted {
            assert!(sent < 150, "life {kill} of reid answered {} of the {sent} frames since its start", answers.len() - before);
            play(1, &mut trainer, &mut answers).await;
            sent += 1;
        }
        waiting_at_kill += usize::from(trainer.alive.is_none());
        sigkill(&mut reid);
        reid = Guard::spawn(&mut bench.reid());
    }
    trainer.set_alive(true).await;
    play(15, &mut trainer, &mut answers).await;
    let learned: BTreeSet<u64> = answers.iter().filter(|a| a.learned).map(|a| a.frame_seq).collect();
    let settle = Instant::now() + Duration::from_secs(30);
    while !learned.is_subset(&trainer.taken) && Instant::now() < settle {
        tokio::time::sleep(Duration::from_millis(100)).await;
        trainer.take().await;
    }
    let lost: Vec<&u64> = learned.difference(&trainer.taken).collect();
    println!(
        "reid killed 20 times in {frame} frames, {waiting_at_kill} times with no trainer reachable: {} answers, {} of them learned from; the trainer took samples of {} frames; lost {lost:?}",
        answers.len(), learned.len(), trainer.taken.len()
    );
    assert!(learned.len() >= 20, "reid learned between the kills: {}", learned.len());
    assert!(waiting_at_kill >= 5, "some kills found samples waiting for a trainer: {waiting_at_kill}");
    assert!(lost.is_empty(), "samples of answered learning frames {lost:?} never reached the trainer");
    drop(reid);
    std::fs::remove_dir_all(tmp).ok();
}

/// A TCP relay between two routers that the test can cut: while cut, every
/// connection through it is closed and new ones are refused.
struct Link {
    cut: Arc<AtomicBool>,
    pub endpoint: String,
}

impl Link {
    async fn new(to: &str) -> Link {
        Self::with_rate(to, None).await
    }

    /// As [`Link::new`], carrying at most `bytes_per_s` in each direction (a slow radio link).
    async fn with_rate(to: &str, bytes_per_s: Option<u64>) -> Link {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let endpoint = format!("tcp/{}", listener.local_addr().unwrap());
        let cut = Arc::new(AtomicBool::new(false));
        let to = to.trim_start_matches("tcp/").to_string();
        let flag = cut.clone();
        tokio::spawn(async move {
            loop {
                let Ok((mut inbound, _)) = listener.accept().await else { return };
                if flag.load(Ordering::SeqCst) {
                    continue; // dropped: refused while cut
                }
                let to = to.clone();
                let flag = flag.clone();
                tokio::spawn(async move {
                    let Ok(mut outbound) = tokio::net::TcpStream::connect(&to).await else { return };
                    let relay = async {
                        match bytes_per_s {
                            None => drop(tokio::io::copy_bidirectional(&mut inbound, &mut outbound).await),
                            Some(rate) => {
                                let (mut ir, mut iw) = inbound.split();
                                let (mut or, mut ow) = outbound.split();
                                tokio::join!(throttled_copy(&mut ir, &mut ow, rate), throttled_copy(&mut or, &mut iw, rate));
                            }
                        }
                    };
                    let cut = async {
                        while !flag.load(Ordering::SeqCst) {
                            tokio::time::sleep(Duration::from_millis(20)).await;
                        }
                    };
                    tokio::select! { _ = relay => {}, _ = cut => {} }
                });
            }
        });
        Link { cut, endpoint }
    }

    fn set_cut(&self, cut: bool) {
        self.cut.store(cut, Ordering::SeqCst);
    }
}

/// Copies `from` to `to` at no more than `rate` bytes per second.
async fn throttled_copy(from: &mut (impl tokio::io::AsyncRead + Unpin), to: &mut (impl tokio::io::AsyncWrite + Unpin), rate: u64) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut buf = vec![0u8; 4096];
    loop {
        let n = match from.read(&mut buf).await {
            Ok(0) | Err(_) => return,
            Ok(n) => n,
        };
        if to.write_all(&buf[..n]).await.is_err() {
            return;
        }
        tokio::time::sleep(Duration::from_secs_f64(n as f64 / rate as f64)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_slow_link_to_the_trainer_does_not_hold_up_reids_frames() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = temp("slowlink");
    let config = tmp.join("rpf.toml");
    std::fs::write(&config, "[reid]\nsnapshot_interval_ms = 0\n").unwrap();
    // Reid, the test's camera and tracker on the robot's router; a trainer
    // that takes samples across a 200 kB/s link (a radio link to the base
    // station): a learning frame's samples (256×128 patches, about 100 kB
    // each) take seconds to cross it, frames come every 200 ms.
    let (_robot_router, robot_ep) = router();
    let link = Link::with_rate(&robot_ep, Some(200_000)).await;
    let robot = robot("slowlink");
    let keys = Keys::new(&robot).unwrap();
    // Without shared memory: on one host zenoh would pass the patches through it, not the link.
    let no_shm =
        rpf_proto::session::ZenohArgs { cfg: vec!["transport/shared_memory/enabled:false".into()], ..rpf_proto::session::ZenohArgs::client_of(&link.endpoint) };
    let (on_robot, on_base) = (client(&robot_ep).await, no_shm.open().await.unwrap());
    let stats = StatsRegistry::new("test", 7);
    let targets = Subscriber::declare(&on_robot, &keys, TARGET, Delivery::All(1024), &stats).await.unwrap();
    let crossed = Subscriber::declare(&on_base, &keys, SAMPLES, Delivery::All(1024), &stats).await.unwrap();
    let _trainer = on_base.liveliness().declare_token(keys.liveliness("trainer", 78)).await.unwrap();
    let feed = Feed::new(&on_robot, &keys, &stats).await;
    let _reid = Guard::spawn(&mut reid(&robot_ep, &robot, &config, &tmp.join("reid-state")));
    // Reid subscribes to tracks last: subscribed means ready.
    assert!(feed.tracks.wait_for_subscribers(Duration::from_secs(60)).await.unwrap(), "reid never subscribed");
    // Frames sent at 5 fps; when each was sent and when its answer came.
    let mut sent_at: BTreeMap<u64, Instant> = BTreeMap::new();
    let mut answers = Vec::new();
    for seq in 0..60 {
        sent_at.insert(seq, Instant::now());
        play(&feed, seq..seq + 1, &targets, &mut answers).await;
    }
    await_answer(59, &targets, &mut answers).await;
    let mut delays: Vec<f64> = answers.iter().filter_map(|a| sent_at.get(&a.state.frame_seq).map(|t| a.at.duration_since(*t).as_secs_f64())).collect();
    delays.sort_by(f64::total_cmp);
    let learned = answers.iter().filter(|a| a.state.learned).count();
    let (mut arrived, mut bytes) = (0, 0);
    while let Ok(Some(m)) = crossed.recv_timeout(Duration::ZERO).await {
        arrived += 1;
        bytes += m.msg.samples.iter().map(|s| s.patch.rgb.len()).sum::<usize>();
    }
    let p = |q: f64| delays.get(((delays.len() as f64 - 1.0) * q).round() as usize).copied().unwrap_or(f64::NAN);
    println!(
        "slow link: {} of 60 frames answered, {learned} learned from; {arrived} samples messages ({:.1} MB of patches) crossed meanwhile; answer delay p50 {:.3} s, p95 {:.3} s, max {:.3} s",
        delays.len(), bytes as f64 / 1e6, p(0.5), p(0.95), p(1.0)
    );
    assert!(learned >= 30, "reid learned from most frames (initial training, then tracking): {learned}");
    assert!(arrived > 0 && arrived < learned, "samples kept crossing, and the link was the bottleneck: {arrived} of {learned} crossed during the frames");
    assert_eq!(delays.len(), 60, "every frame answered");
    assert!(p(0.95) < 0.5, "reid's answers wait behind the samples it sends: p95 {:.3} s", p(0.95));
    std::fs::remove_dir_all(&tmp).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cut_link_to_the_base_station_loses_no_samples_and_the_weights_converge() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = temp("link");
    // deploy/'s secured configs: the robot's router (reid, the test's camera and
    // tracker) and the base station's (the trainer), over mutual TLS through the
    // relay, every session logged in, access control on; the trainer signs its
    // weights with a key made by deploy/make-weights-key.sh, and reid checks them.
    script("make-weights-key.sh", &[tmp.join("keys").to_str().unwrap()]);
    let config = tmp.join("rpf.toml");
    std::fs::write(
        &config,
        format!(
            "[trainer]\npublish_interval_ms = 500\nbatch_size = 32\nweights_signing_key = {:?}\n[reid]\nsample_buffer = 256\nweights_verify_key = {:?}\n",
            tmp.join("keys/weights-signing.pem"),
            tmp.join("keys/weights-verify.pem")
        ),
    )
    .unwrap();
    let secrets = Secrets::make("linkcut");
    let pw = |u: &str| secrets.password(u);
    let robot_ep = free_endpoint();
    let tls_port = free_endpoint().rsplit(':').next().unwrap().to_string();
    let _robot_router = secure_router("robot-router.json5", &[&robot_ep, &format!("tls/localhost:{tls_port}")], &[], &secrets.router_cfg("robot"), None);
    let link = Link::new(&format!("tcp/127.0.0.1:{tls_port}")).await;
    let relay_port = link.endpoint.rsplit(':').next().unwrap().to_string();
    let base_ep = free_endpoint();
    let _base_router = secure_router(
        "base-station-router.json5",
        &[&base_ep],
        &[&format!("tls/localhost:{relay_port}")],
        &secrets.router_cfg("base-station"),
        Some(("base-station", &pw("base-station"))),
    );
    let robot = robot("linkcut");
    let keys = Keys::new(&robot).unwrap();
    let as_user = |ep: &str, user: &'static str| {
        let (ep, password) = (ep.to_string(), pw(user));
        async move { login(&ep, Some((user, &password))).await.unwrap_or_else(|e| panic!("{user} logs in: {e}")) }
    };
    let (camera, tracker) = (as_user(&robot_ep, "camera").await, as_user(&robot_ep, "tracker").await);
    let (on_robot, on_base) = (as_user(&robot_ep, "monitor").await, as_user(&base_ep, "monitor").await);
    let stats = StatsRegistry::new("test", 5);
    let targets = Subscriber::declare(&on_robot, &keys, TARGET, Delivery::All(2048), &stats).await.unwrap();
    let sent = Subscriber::declare(&on_robot, &keys, SAMPLES, Delivery::All(2048), &stats).await.unwrap();
    let acks = Subscriber::declare(&on_robot, &keys, SAMPLES_ACK, Delivery::All(2048), &stats).await.unwrap();
    let crossed = Subscriber::declare(&on_base, &keys, SAMPLES, Delivery::All(2048), &stats).await.unwrap();
    let status = Subscriber::declare(&on_base, &keys, TRAINER_STATUS, Delivery::All(256), &stats).await.unwrap();
    // The trainer's version over time.
    let trainer_versions: Arc<Mutex<Vec<(Instant, u64)>>> = Arc::default();
    let tv = trainer_versions.clone();
    tokio::spawn(async move {
        while let Ok(s) = status.recv().await {
            tv.lock().unwrap().push((Instant::now(), s.msg.weights_version));
        }
    });
    let version_at = |t: Instant| trainer_versions.lock().unwrap().iter().filter(|(at, _)| *at <= t).map(|(_, v)| *v).max().unwrap_or(0);
    let feed = Feed::from(&camera, &tracker, &keys, &stats).await;
    let _reid = Guard::spawn(reid(&robot_ep, &robot, &config, &tmp.join("reid-state")).args(["--zenoh-user", "reid"]).env("RPF_ZENOH_PASSWORD", pw("reid")));
    let _trainer =
        Guard::spawn(trainer(&base_ep, &robot, &config, &tmp.join("trainer-state")).args(["--zenoh-user", "trainer"]).env("RPF_ZENOH_PASSWORD", pw("trainer")));
    assert!(feed.tracks.wait_for_subscribers(Duration::from_secs(60)).await.unwrap(), "reid never subscribed");
    tokio::time::sleep(Duration::from_millis(2000)).await;

    let mut answers = Vec::new();
    play(&feed, 0..50, &targets, &mut answers).await;
    link.set_cut(true);
    let cut_at = Instant::now();
    play(&feed, 50..100, &targets, &mut answers).await; // 10 s of frames
    link.set_cut(false);
    let restored = Instant::now();
    println!("link cut for {:.1} s", restored.duration_since(cut_at).as_secs_f64());
    let trainer_version_at_restore = version_at(restored);
    play(&feed, 100..175, &targets, &mut answers).await;
    // Settle: what is left in the outbox goes out and is acknowledged (resends
    // after 2 s without progress, backing off to 16 s; a trainer still working
    // through the backlog refuses what its queue cannot take).
    let mut published: BTreeMap<u64, u32> = BTreeMap::new();
    let mut arrived: BTreeSet<u64> = BTreeSet::new();
    let (mut last_ack, mut last_sent) = (None, None);
    let settle = Instant::now();
    loop {
        while let Ok(Some(m)) = sent.recv_timeout(Duration::ZERO).await {
            *published.entry(m.msg.frame_seq).or_default() += 1;
            last_sent = last_sent.max(Some(m.msg.seq));
        }
        while let Ok(Some(m)) = crossed.recv_timeout(Duration::ZERO).await {
            arrived.insert(m.msg.frame_seq);
        }
        while let Ok(Some(a)) = acks.recv_timeout(Duration::ZERO).await {
            last_ack = Some(a.msg.seq);
        }
        if last_ack.is_some() && last_ack == last_sent || settle.elapsed() > Duration::from_secs(60) {
            break;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    println!("outbox acknowledged {:.1} s after the last frame", settle.elapsed().as_secs_f64());
    // A few more frames: the weights reid answers with now, against the trainer's a moment ago.
    play(&feed, 175..185, &targets, &mut answers).await;
    await_answer(184, &targets, &mut answers).await;
    let learning: BTreeSet<u64> = published.keys().copied().collect();
    let lost: Vec<u64> = learning.iter().copied().filter(|s| !arrived.contains(s)).collect();
    let resent = published.values().filter(|n| **n > 1).count();
    let during_cut = learning.iter().filter(|s| (50..100).contains(*s)).count();
    println!(
        "samples: {} learning frames, {during_cut} of them during the cut (bound 256), {resent} sent more than once; {} crossed the link; last acknowledged message {last_ack:?} of {last_sent:?}",
        learning.len(), arrived.len()
    );
    assert!(during_cut > 0, "reid kept learning while the link was cut");
    assert!(lost.is_empty(), "samples lost beyond the buffer bound: {lost:?}");
    assert_eq!(last_ack, last_sent, "the trainer took every samples message, in order");

    // Weights: reid reaches the version the trainer had when the link came back,
    // and at the end answers with the trainer's version of 3 s before (training
    // never stops, so reid trails it by a publish interval and a session build).
    let caught_up = answers.iter().find(|a| a.at > restored && a.state.weights_version >= trainer_version_at_restore.max(1));
    let last = answers.last().unwrap();
    let trainer_before_last = version_at(last.at - Duration::from_secs(3));
    println!(
        "weights: trainer at v{trainer_version_at_restore} when the link came back; reid had it {:.2} s later; at the end reid v{}, trainer v{trainer_before_last} 3 s earlier, v{} now",
        caught_up.map_or(f64::NAN, |a| a.at.duration_since(restored).as_secs_f64()), last.state.weights_version, version_at(Instant::now())
    );
    assert!(caught_up.is_some(), "reid never reached the trainer's version after the link came back");
    assert!(last.state.weights_version >= trainer_before_last, "reid's weights follow the trainer's");
    let answered: BTreeSet<u64> = answers.iter().map(|a| a.state.frame_seq).collect();
    assert_eq!(answered.len(), 185, "reid answered every frame, also while the link was cut");
    std::fs::remove_dir_all(&tmp).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_robots_on_one_router_do_not_interfere() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (_router, ep) = router();
    let (a, b) = (robot("alpha"), robot("beta"));
    let (ka, kb) = (Keys::new(&a).unwrap(), Keys::new(&b).unwrap());
    let session = client(&ep).await;
    let stats = StatsRegistry::new("test", 6);
    let follower = |robot: &str| Guard::spawn(Command::new(bin("rpf-follower")).args(["--robot", robot, "--connect", &ep, "--log", "warn"]));
    let (_fa, _fb) = (follower(&a), follower(&b));
    let cmd_a = Subscriber::declare(&session, &ka, CMD_VEL, Delivery::All(1024), &stats).await.unwrap();
    let cmd_b = Subscriber::declare(&session, &kb, CMD_VEL, Delivery::All(1024), &stats).await.unwrap();
    let everything_b = session.declare_subscriber(format!("rpf/{b}/**")).await.unwrap();
    let target_a = Publisher::declare(&session, &ka, TARGET, &stats).await.unwrap();
    assert!(target_a.wait_for_subscribers(Duration::from_secs(20)).await.unwrap(), "robot a's follower never subscribed");
    // Robot a's target walks away and to the right: its follower drives; robot b's hears nothing of it.
    for seq in 0..30u64 {
        let h = 300.0 - 4.0 * seq as f32;
        let s = TargetState {
            frame_seq: seq,
            state: LifecycleState::Tracking,
            target_id: Some(1),
            bbox: Some(rpf_proto::BBox { x: 500.0, y: 100.0, w: h / 3.0, h }),
            confidence: 0.9,
            image_width: 768,
            image_height: 576,
            scores: vec![],
            weights_version: 0,
            ..Default::default()
        };
        target_a.put_with_seq(&s, seq, rpf_proto::now_ns()).await.unwrap();
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let mut a_moving = 0;
    while let Ok(Some(c)) = cmd_a.recv_timeout(Duration::ZERO).await {
        a_moving += (c.msg.stop.is_none() && (c.msg.linear_x > 0.0 || c.msg.angular_z != 0.0)) as u32;
    }
    let mut b_commands = Vec::new();
    while let Ok(Some(c)) = cmd_b.recv_timeout(Duration::ZERO).await {
        b_commands.push(c.msg);
    }
    let mut b_keys = BTreeSet::new();
    while let Ok(Ok(s)) = tokio::time::timeout(Duration::from_millis(10), everything_b.recv_async()).await {
        b_keys.insert(s.key_expr().to_string());
    }
    println!("robot a: {a_moving} moving commands; robot b: {} commands, keys {b_keys:?}", b_commands.len());
    assert!(a_moving >= 20, "robot a follows its target: {a_moving} moving commands of 30");
    assert!(b_commands.iter().all(|c| c.stop.is_some() && c.linear_x == 0.0 && c.angular_z == 0.0), "robot b never moves: {b_commands:?}");
    assert!(b_keys.iter().all(|k| !k.contains("/reid/")), "nothing of robot a's reaches robot b's keys: {b_keys:?}");
}
