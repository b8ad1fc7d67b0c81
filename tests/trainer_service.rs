//! The trainer as a process beside reid, on real PETS09 frames: reid's samples
//! train the extractor, the weights come back and reid uses them; the trainer
//! is killed with SIGKILL mid-run and restarted. Meanwhile reid publishes a
//! target state for every frame; after the restart the long-term memory is
//! what the journal held at the kill, the weight version continues and
//! training resumes.

mod common;

use std::collections::BTreeMap;
use std::process::Command;
use std::time::{Duration, Instant};

use common::*;
use rpf_proto::pubsub::{Delivery, Publisher, Subscriber};
use rpf_proto::stats::StatsRegistry;
use rpf_proto::topics::{FRAMES, SAMPLES, SAMPLES_ACK, TARGET, TRACKS, TRAINER_STATUS};
use rpf_proto::{Keys, Qos, Tracks, TrainerStatus};

#[tokio::test(flavor = "multi_thread")]
async fn trainer_survives_sigkill_and_resumes_from_its_journal() {
    let gt = pets_gt_tracks();
    let tmp = std::env::temp_dir().join(format!("rpf-trainer-kill-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).unwrap();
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
    assert!(tracks.wait_for_subscribers(Duration::from_secs(60)).await.unwrap(), "reid never subscribed");
    tokio::time::sleep(Duration::from_millis(1500)).await;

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
