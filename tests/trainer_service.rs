//! The trainer as a process beside reid, on real PETS09 frames: reid's samples
//! train the extractor, the weights come back and reid uses them; the trainer
//! is killed with SIGKILL mid-run and restarted. Meanwhile reid publishes a
//! target state for every frame; after the restart the long-term memory is
//! what the journal held at the kill, the weight version continues and
//! training resumes. And durability (issue #17): a trainer killed at 20
//! random points, or stopped by a full disk, has every samples message it
//! acknowledged on disk.

// The tests take a lock that runs them one at a time (each runs libtorch processes), and hold it across awaits on purpose.
#![allow(clippy::await_holding_lock)]

use std::collections::BTreeMap;
use std::process::Command;
use std::time::{Duration, Instant};

use crate::common::*;
use rpf_proto::pubsub::{Delivery, Publisher, Subscriber};
use rpf_proto::stats::StatsRegistry;
use rpf_proto::topics::{FRAMES, SAMPLES, SAMPLES_ACK, TARGET, TRACKS, TRAINER_STATUS};
use rpf_proto::{Keys, Qos, Tracks, TrainerStatus};

#[tokio::test(flavor = "multi_thread")]
async fn trainer_survives_sigkill_and_resumes_from_its_journal() {
    let _turn = one_at_a_time();
    let gt = pets_gt_tracks();
    let tmp = TestDir::new("rpf-trainer-kill");
    let config = tmp.join("rpf.toml");
    std::fs::write(&config, "[trainer]\npublish_interval_ms = 500\njournal_flush_ms = 200\nbatch_size = 32\n").unwrap();
    let state = tmp.join("state");

    let (_router, ep) = router();
    let robot = robot("trainer");
    let keys = Keys::new(&robot).unwrap();
    let session = client(&ep).await;
    let stats = StatsRegistry::new("test", 3);
    let targets = Subscriber::declare(&session, &keys, TARGET, Delivery::All(1024), &stats).await.unwrap();
    let status = Subscriber::declare(&session, &keys, TRAINER_STATUS, Delivery::All(64), &stats).await.unwrap();
    let samples = Subscriber::declare(&session, &keys, SAMPLES, Delivery::All(1024), &stats).await.unwrap();
    let acks = Subscriber::declare(&session, &keys, SAMPLES_ACK, Delivery::All(1024), &stats).await.unwrap();
    let target_id = gt[&0][0].id.to_string();
    let _reid = Guard::spawn(
        Command::new(bin("rpf-reid"))
            .args(["--robot", &robot, "--connect", &ep, "--log", "warn", "--target-id", &target_id])
            .current_dir(env!("CARGO_MANIFEST_DIR")),
    );
    let mut trainer_proc = Guard::spawn(&mut trainer(&ep, &robot, &config, &state));
    let frames = Publisher::declare_with_qos(&session, &keys, FRAMES, Qos::Reliable, &stats).await.unwrap();
    let tracks = Publisher::declare_with_qos(&session, &keys, TRACKS, Qos::Reliable, &stats).await.unwrap();
    // Each subscribes to its input last: subscribed means ready.
    assert!(tracks.wait_for_subscribers(Duration::from_secs(60)).await.unwrap(), "reid never subscribed");
    wait_subscribed(&session, &keys, SAMPLES, "the trainer").await;

    let mut versions: BTreeMap<u64, u64> = BTreeMap::new();
    let mut last_status: Option<TrainerStatus> = None;
    #[allow(unused_assignments)]
    // Sends frames `range` at 5 fps, collecting target states and trainer status as they come.
    macro_rules! run_frames {
        ($range:expr) => {
            for seq in $range {
                frames.put_with_seq(&pets_frame(seq), seq, rpf_proto::now_ns()).await.unwrap();
                let t = Tracks { frame_seq: seq, image_width: 768, image_height: 576, tracks: gt.get(&seq).cloned().unwrap_or_default() };
                tracks.put_with_seq(&t, seq, rpf_proto::now_ns()).await.unwrap();
                let until = Instant::now() + Duration::from_millis(200);
                while let Some(r) = targets.recv_timeout(until.saturating_duration_since(Instant::now())).await.unwrap() {
                    versions.insert(r.msg.frame_seq, r.msg.weights_version);
                }
                while let Ok(Some(s)) = status.recv_timeout(Duration::ZERO).await {
                    last_status = Some(s.msg);
                }
                if seq % 10 == 0 {
                    eprintln!("frame {seq}: {} target states so far", versions.len());
                }
            }
        };
    }
    // Phase 1: learning with the trainer up.
    run_frames!(0..60u64);
    // Quiet: every samples message reid sent is acknowledged (a trainer with
    // a full queue refuses some, and reid sends them again later), and then L
    // stays still for 2 s (the worker takes what it was handed before its next
    // step; the journal is flushed every 200 ms).
    let (mut last_sent, mut last_acked) = (None, None);
    let mut still_since = (None, Instant::now());
    let quiet_deadline = Instant::now() + Duration::from_secs(60);
    loop {
        while let Ok(Some(m)) = samples.recv_timeout(Duration::ZERO).await {
            last_sent = last_sent.max(Some(m.msg.seq));
        }
        while let Ok(Some(a)) = acks.recv_timeout(Duration::ZERO).await {
            last_acked = Some(a.msg.seq);
        }
        while let Ok(Some(s)) = status.recv_timeout(Duration::ZERO).await {
            if still_since.0 != Some(s.msg.long_term_digest) || last_acked != last_sent {
                still_since = (Some(s.msg.long_term_digest), Instant::now());
            }
            last_status = Some(s.msg);
        }
        if last_sent.is_some() && last_acked == last_sent && still_since.1.elapsed() >= Duration::from_secs(2) {
            break;
        }
        assert!(Instant::now() < quiet_deadline, "reid's samples never all acknowledged (sent up to {last_sent:?}, acknowledged {last_acked:?})");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let before = last_status.clone().expect("the trainer publishes its status");
    println!(
        "before the kill: version {}, {} steps, {:.2} steps/s, keyframe acceptance {:.2}, memory {:?}",
        before.weights_version,
        before.steps,
        before.steps_per_s,
        before.keyframe_acceptance,
        before.memory.iter().map(|b| format!("{} {}/{}", b.name, b.len, b.capacity)).collect::<Vec<_>>()
    );
    assert!(before.steps > 0 && before.weights_version > 0, "trained and published: {before:?}");
    let reid_version_before = *versions.values().max().unwrap();
    assert!(reid_version_before > 0, "reid applied trainer weights");
    let long_before: u32 = before.memory.iter().filter(|b| b.name.starts_with("long/")).map(|b| b.len).sum();
    assert!(long_before > 0, "the long-term memory holds samples");

    sigkill(&mut trainer_proc);
    let killed_at = Instant::now();
    // What the files hold now, through the trainer's own recovery.
    let out = trainer(&ep, &robot, &config, &state).arg("--inspect").output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let inspect: serde_json::Value = serde_json::from_slice(out.stdout.rsplit(|b| *b == b'\n').find(|l| !l.is_empty()).unwrap()).unwrap();
    println!("recovered: {}", inspect["resumed_from"]);
    assert_eq!(inspect["long_term_digest"].as_u64().unwrap(), before.long_term_digest, "L after the kill = L the trainer reported: {inspect}");
    assert_eq!(inspect["long_term_ids"].as_array().unwrap().len() as u32, long_before);
    assert!(inspect["weights_version"].as_u64().unwrap() >= before.weights_version, "version continues: {inspect}");

    // Phase 2: the trainer is down; reid goes on.
    run_frames!(60..80u64);
    let restarted_at = Instant::now();
    let _trainer2 = Guard::spawn(&mut trainer(&ep, &robot, &config, &state));
    // Phase 3: restarted.
    let mut back_after = None;
    for seq in 80..130u64 {
        run_frames!(seq..seq + 1);
        if back_after.is_none() && last_status.as_ref().is_some_and(|s| s.resumed_from.starts_with("checkpoint")) {
            back_after = Some(restarted_at.elapsed());
        }
    }
    println!("restarted trainer's first status {:.2} s after its start", back_after.expect("the restarted trainer reports").as_secs_f64());
    let deadline = Instant::now() + Duration::from_secs(5);
    while let Some(r) = targets.recv_timeout(deadline.saturating_duration_since(Instant::now())).await.unwrap() {
        versions.insert(r.msg.frame_seq, r.msg.weights_version);
        if versions.len() == 130 {
            break;
        }
    }
    let until = Instant::now() + Duration::from_millis(1500);
    while let Some(s) = status.recv_timeout(until.saturating_duration_since(Instant::now())).await.unwrap() {
        last_status = Some(s.msg);
    }
    let after = last_status.unwrap();
    println!(
        "after the restart ({:.1} s after the kill): {}; version {}, {} steps",
        killed_at.elapsed().as_secs_f64(),
        after.resumed_from,
        after.weights_version,
        after.steps
    );
    let missing: Vec<u64> = (0..130).filter(|s| !versions.contains_key(s)).collect();
    assert!(missing.is_empty(), "a target state for every frame, also while the trainer was down: missing {missing:?}");
    assert!(after.resumed_from.contains("checkpoint") && after.resumed_from.contains("journal"), "{}", after.resumed_from);
    assert!(after.weights_version > before.weights_version, "version continues: {} → {}", before.weights_version, after.weights_version);
    assert!(after.steps > before.steps, "training resumed: {} → {} steps", before.steps, after.steps);
    let reid_final = versions[&129];
    assert!(reid_final > reid_version_before, "reid took weights from the restarted trainer: {reid_version_before} → {reid_final}");
    std::fs::remove_dir_all(&tmp).ok();
}

/// The crops of one PETS09 identity (`reid_crops/<id>`), 128×256 RGB.
fn crops(id: u32) -> Vec<Vec<u8>> {
    let dir = shared().join(format!("data/pets09_s2l1/reid_crops/{id:03}"));
    let mut files: Vec<_> = std::fs::read_dir(&dir).unwrap().flatten().map(|e| e.path()).collect();
    files.sort();
    files.iter().map(|f| image::open(f).unwrap().resize_exact(128, 256, image::imageops::FilterType::Triangle).into_rgb8().into_raw()).collect()
}

/// Learning frames as reid sends them: real crops (PETS09 id 9 the target, id 1 another
/// person), numbered and resent until acknowledged by reid's own outbox.
struct LearningFrames {
    outbox: rpf_reid::sample_outbox::SampleOutbox,
    frame: u64,
    acked: u64,
    targets: Vec<Vec<u8>>,
    others: Vec<Vec<u8>>,
}

impl LearningFrames {
    fn new() -> LearningFrames {
        LearningFrames {
            outbox: rpf_reid::sample_outbox::SampleOutbox::new(256, Duration::from_millis(500)),
            frame: 0,
            acked: 0,
            targets: crops(9),
            others: crops(1),
        }
    }

    /// One more learning frame (a target and an other sample); sends what is due.
    async fn send_next(&mut self, samples: &Publisher<rpf_proto::TrainingSamples>) {
        use rpf_proto::{Patch, SampleLabel, TrainingSample, TrainingSamples};
        let (frame, i) = (self.frame, self.frame as usize);
        let sample = |label, rgb: &Vec<u8>| TrainingSample {
            sample_id: frame * 2 + (label == SampleLabel::Other) as u64,
            frame_seq: frame,
            track_id: 1 + (label == SampleLabel::Other) as u64,
            label,
            orientation: rpf_proto::Orientation::Unknown,
            parts: full_body(),
            patch: Patch { width: 128, height: 256, rgb: rgb.clone() },
        };
        let msg = TrainingSamples {
            frame_seq: frame,
            samples: vec![sample(SampleLabel::Target, &self.targets[i % self.targets.len()]), sample(SampleLabel::Other, &self.others[i % self.others.len()])],
            ..Default::default()
        };
        self.outbox.push(msg);
        self.frame += 1;
        for m in self.outbox.due(Instant::now(), true) {
            samples.put(&m, rpf_proto::now_ns()).await.unwrap();
        }
    }

    /// Takes the acknowledgements that come within `wait`.
    async fn take_acks(&mut self, acks: &Subscriber<rpf_proto::SamplesAck>, producer: u64, wait: Duration) {
        while let Some(a) = acks.recv_timeout(wait).await.unwrap() {
            if a.msg.producer == producer {
                self.outbox.ack(a.msg.seq, Instant::now());
                self.acked = self.acked.max(a.msg.seq);
            }
        }
    }
}

/// Waits for the first status of a trainer instance other than `previous`; returns its instance.
async fn trainer_up(status: &Subscriber<TrainerStatus>, previous: Option<u64>) -> u64 {
    let up = Instant::now() + Duration::from_secs(60);
    loop {
        let s = status.recv_timeout(up.saturating_duration_since(Instant::now())).await.unwrap();
        let s = s.expect("the trainer never came up");
        if Some(s.header.producer) != previous {
            return s.header.producer;
        }
    }
}

/// issue #17: the trainer acknowledges a samples message only once it is on
/// disk, so SIGKILL at any point loses no acknowledged sample. Samples of real
/// PETS09 crops stream in through reid's own outbox (resent until acknowledged,
/// all again when the trainer is back); the trainer is killed at 20 random
/// points (seeded), with checkpoints every 2 s in between, and after each kill
/// `rpf-trainer --inspect` shows what a restart recovers: every message it had
/// acknowledged, and the samples in S.
#[tokio::test(flavor = "multi_thread")]
async fn no_acknowledged_sample_is_lost_when_the_trainer_is_killed_at_twenty_random_points() {
    let _turn = one_at_a_time();
    use rand::{Rng, SeedableRng};

    let tmp = TestDir::new("rpf-trainer-durable");
    let config = tmp.join("rpf.toml");
    std::fs::write(&config, "[trainer]\npublish_interval_ms = 1000\ncheckpoint_interval_s = 2\njournal_flush_ms = 200\nbatch_size = 16\n").unwrap();
    let state = tmp.join("state");
    let (_router, ep) = router();
    let robot = robot("durable");
    let keys = Keys::new(&robot).unwrap();
    let session = client(&ep).await;
    const PRODUCER: u64 = 41;
    let stats = StatsRegistry::new("test", PRODUCER);
    let samples = Publisher::declare(&session, &keys, SAMPLES, &stats).await.unwrap();
    let acks = Subscriber::declare(&session, &keys, SAMPLES_ACK, Delivery::All(4096), &stats).await.unwrap();
    let status = Subscriber::declare(&session, &keys, TRAINER_STATUS, Delivery::All(64), &stats).await.unwrap();
    let mut frames = LearningFrames::new();
    let mut rng = rand::rngs::StdRng::seed_from_u64(17);
    let mut instance = None;
    let mut rounds = Vec::new();
    for round in 0..20 {
        let mut trainer = Guard::spawn(&mut trainer(&ep, &robot, &config, &state));
        instance = Some(trainer_up(&status, instance).await);
        frames.outbox.rewind();
        // A random point 0.3–2.5 s into this run; a learning frame every 100 ms.
        let kill_at = Instant::now() + Duration::from_millis(rng.random_range(300..2500));
        while Instant::now() < kill_at {
            frames.send_next(&samples).await;
            frames.take_acks(&acks, PRODUCER, Duration::from_millis(100)).await;
        }
        sigkill(&mut trainer);
        let recovered = inspect(&robot, &config, &state);
        let (chain, short) = (recovered_chain(&recovered, PRODUCER), recovered["short_term_ids"].as_array().unwrap().len());
        println!("round {round}: sent up to message {}, acknowledged {}, recovered up to {chain} ({short} samples in S)", frames.frame, frames.acked);
        assert!(chain >= frames.acked, "round {round}: the trainer acknowledged message {} but a restart recovers only up to {chain}", frames.acked);
        rounds.push((frames.acked, chain, short));
    }
    assert!(frames.acked >= 40, "messages were acknowledged across the kills: {rounds:?}");
    assert!(rounds.iter().all(|(_, _, short)| *short > 0), "S survives each kill: {rounds:?}");
    std::fs::remove_dir_all(&tmp).ok();
}

/// A small tmpfs, unmounted when dropped (the tests run as root, as CI does).
struct Tmpfs(std::path::PathBuf);

impl Tmpfs {
    fn mount(at: &std::path::Path, size: &str) -> Tmpfs {
        std::fs::create_dir_all(at).unwrap();
        let out = Command::new("mount").args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"]).arg(at).output().unwrap();
        assert!(out.status.success(), "this test mounts a {size} tmpfs for the trainer's state (it needs root): {}", String::from_utf8_lossy(&out.stderr));
        Tmpfs(at.to_path_buf())
    }

    fn resize(&self, size: &str) {
        let out = Command::new("mount").args(["-o", &format!("remount,size={size}")]).arg(&self.0).output().unwrap();
        assert!(out.status.success(), "remount {}: {}", self.0.display(), String::from_utf8_lossy(&out.stderr));
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

/// issue #17: the trainer's disk fills up. Writing its journal fails: the trainer
/// says so (the file and the reason) and stops, having acknowledged nothing it
/// could not write, so reid's outbox still holds it; with space again, the
/// restarted trainer takes what it has not got and acknowledges the rest.
#[tokio::test(flavor = "multi_thread")]
async fn a_full_disk_stops_the_trainer_without_acknowledging_what_it_could_not_write() {
    let _turn = one_at_a_time();
    let tmp = TestDir::new("rpf-trainer-full");
    let config = tmp.join("rpf.toml");
    std::fs::write(
        &config,
        "[trainer]\npublish_interval_ms = 1000\ncheckpoint_interval_s = 600\njournal_flush_ms = 200\nbatch_size = 8\nlong_term_size = 8\nshort_term_size = 8\n",
    )
    .unwrap();
    let state = tmp.join("state");
    let disk = Tmpfs::mount(&state, "8m");
    let (_router, ep) = router();
    let robot = robot("diskfull");
    let keys = Keys::new(&robot).unwrap();
    let session = client(&ep).await;
    const PRODUCER: u64 = 43;
    let stats = StatsRegistry::new("test", PRODUCER);
    let samples = Publisher::declare(&session, &keys, SAMPLES, &stats).await.unwrap();
    let acks = Subscriber::declare(&session, &keys, SAMPLES_ACK, Delivery::All(4096), &stats).await.unwrap();
    let status = Subscriber::declare(&session, &keys, TRAINER_STATUS, Delivery::All(64), &stats).await.unwrap();
    let log = tmp.join("trainer.log");
    let mut first = Guard::spawn(trainer(&ep, &robot, &config, &state).stderr(std::fs::File::create(&log).unwrap()));
    let instance = trainer_up(&status, None).await;

    // Two crops (~200 kB) per learning frame, every 50 ms: the 8 MiB fill within seconds.
    let mut frames = LearningFrames::new();
    let deadline = Instant::now() + Duration::from_secs(60);
    let exit = loop {
        frames.send_next(&samples).await;
        frames.take_acks(&acks, PRODUCER, Duration::from_millis(50)).await;
        if let Ok(Some(exit)) = first.0.try_wait() {
            break exit;
        }
        assert!(Instant::now() < deadline, "the trainer kept going on a full disk ({} messages sent, {} acknowledged)", frames.frame, frames.acked);
    };
    let text = std::fs::read_to_string(&log).unwrap();
    println!("trainer exited ({exit}) after {} messages sent, {} acknowledged", frames.frame, frames.acked);
    assert!(!exit.success(), "a trainer that cannot write its state does not exit as if all were well");
    assert!(text.contains("No space left on device") && text.contains(&state.display().to_string()), "the trainer names the file and the reason:\n{text}");
    assert!(frames.acked > 0 && frames.outbox.unacknowledged() > 0, "some were acknowledged before the disk filled, and reid still holds the rest");
    let chain = recovered_chain(&inspect(&robot, &config, &state), PRODUCER);
    assert!(chain >= frames.acked, "acknowledged {} but on disk only up to {chain}", frames.acked);

    // Space again: the restarted trainer takes what it has not got, and reid's outbox drains.
    disk.resize("256m");
    let _second = Guard::spawn(&mut trainer(&ep, &robot, &config, &state));
    trainer_up(&status, Some(instance)).await;
    frames.outbox.rewind();
    let before = frames.acked;
    let deadline = Instant::now() + Duration::from_secs(60);
    while frames.outbox.unacknowledged() > 1 || frames.acked <= before {
        frames.send_next(&samples).await;
        frames.take_acks(&acks, PRODUCER, Duration::from_millis(100)).await;
        assert!(
            Instant::now() < deadline,
            "after the disk had space again: {} unacknowledged, acknowledged {} (before {before})",
            frames.outbox.unacknowledged(),
            frames.acked
        );
    }
    println!("with space again: acknowledged up to {} of {}", frames.acked, frames.frame);
    drop(disk);
    std::fs::remove_dir_all(&tmp).ok();
}
