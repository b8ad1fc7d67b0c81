//! The reid service over zenoh on real PETS09 frames: a `TargetState` for every
//! frame, samples for the trainer while learning, and trainer weights swapped
//! in between frames — the version changes, bad updates are refused, and no
//! frame waits for a swap longer than a frame time.

// The tests take a lock that runs them one at a time, and hold it across awaits on purpose.
#![allow(clippy::await_holding_lock)]

use std::collections::BTreeMap;
use std::process::Command;
use std::time::{Duration, Instant};

use crate::common::*;
use rpf_proto::pubsub::{Delivery, Publisher, Subscriber};
use rpf_proto::topics::{FRAMES, SAMPLES, TRACKS, WEIGHTS};
use rpf_proto::{Qos, Tracks};

impl Bus {
    /// Starts rpf-reid on the target's track id; returns it and the frames and tracks
    /// publishers once reid takes tracks (and half a second more for its frames subscriber).
    async fn start_reid(&self, target: u64) -> (Guard, Publisher<rpf_proto::Frame>, Publisher<Tracks>) {
        let reid = Guard::spawn(
            Command::new(bin("rpf-reid"))
                .args(["--robot", &self.robot, "--connect", &self.ep, "--log", "warn", "--target-id", &target.to_string()])
                .current_dir(env!("CARGO_MANIFEST_DIR")),
        );
        let frames = Publisher::declare_with_qos(&self.session, &self.keys, FRAMES, Qos::Reliable, &self.stats).await.unwrap();
        let tracks = Publisher::declare_with_qos(&self.session, &self.keys, TRACKS, Qos::Reliable, &self.stats).await.unwrap();
        // Reid subscribes to tracks last: subscribed means ready.
        assert!(tracks.wait_for_subscribers(Duration::from_secs(60)).await.unwrap(), "reid never subscribed");
        (reid, frames, tracks)
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn weights_swap_between_frames_and_bad_ones_are_refused() {
    // Two reid processes on 2 cores miss the 5 fps pace this test keeps.
    let _turn = one_at_a_time();
    let gt = pets_gt_tracks();
    let bus = Bus::new("reid").await;
    let (session, keys, stats, targets) = (&bus.session, &bus.keys, &bus.stats, &bus.targets);
    let samples = Subscriber::declare(session, keys, SAMPLES, Delivery::All(256), stats).await.unwrap();
    // The test stands in for the trainer: reid sends samples only while a trainer's token is alive.
    let _trainer = session.liveliness().declare_token(keys.liveliness("trainer", 77)).await.unwrap();
    let (_reid, frames, tracks) = bus.start_reid(gt[&0][0].id).await;
    let weights = Publisher::declare(session, keys, WEIGHTS, stats).await.unwrap();

    // Updates from an in-process copy of the model: valid, corrupted, wrong shape.
    let config = rpf_reid::ReidConfig {
        weights: shared().join("models/osnet_x0_25_market1501.safetensors").display().to_string(),
        engine: rpf_reid::Engine::Libtorch,
        ..Default::default()
    };
    let model = rpf_reid::target_reid::TargetReid::new(&config, rpf_reid::target_selection::InitialTarget::TrackId(0), tch::Device::Cpu).unwrap();
    let good = model.export_weights("conv5", 1);
    let mut corrupt = model.export_weights("conv5", 2);
    corrupt.tensors[0].data[0] ^= 0x40;
    let mut wrong_shape = model.export_weights("conv5", 3);
    let conv = wrong_shape.tensors.iter_mut().find(|t| t.shape.len() == 4).expect("a conv weight");
    conv.shape = vec![conv.shape.iter().product::<i64>()];
    wrong_shape.checksum = wrong_shape.compute_checksum();

    let n = 60u64;
    let mut sent_at = BTreeMap::new();
    let mut latency = BTreeMap::new();
    let mut versions = BTreeMap::new();
    for seq in 0..n {
        match seq {
            20 => weights.put(&good, rpf_proto::now_ns()).await.unwrap(),
            35 => weights.put(&corrupt, rpf_proto::now_ns()).await.unwrap(),
            45 => weights.put(&wrong_shape, rpf_proto::now_ns()).await.unwrap(),
            _ => 0,
        };
        frames.put_with_seq(&pets_frame(seq), seq, rpf_proto::now_ns()).await.unwrap();
        let t = Tracks { frame_seq: seq, image_width: 768, image_height: 576, tracks: gt.get(&seq).cloned().unwrap_or_default() };
        sent_at.insert(seq, Instant::now());
        tracks.put_with_seq(&t, seq, rpf_proto::now_ns()).await.unwrap();
        // Collect what has come back, at the pace of a 5 fps camera.
        let until = Instant::now() + Duration::from_millis(200);
        while let Some(r) = targets.recv_timeout(until.saturating_duration_since(Instant::now())).await.unwrap() {
            latency.insert(r.msg.frame_seq, sent_at[&r.msg.frame_seq].elapsed());
            versions.insert(r.msg.frame_seq, r.msg.weights_version);
        }
    }
    while let Some(r) = targets.recv_timeout(Duration::from_secs(5)).await.unwrap() {
        latency.insert(r.msg.frame_seq, sent_at[&r.msg.frame_seq].elapsed());
        versions.insert(r.msg.frame_seq, r.msg.weights_version);
        if r.msg.frame_seq == n - 1 {
            break;
        }
    }
    assert_eq!(versions.len() as u64, n, "a TargetState for every frame: got {:?}", versions.keys().collect::<Vec<_>>());
    assert_eq!(versions[&0], 0);
    assert_eq!(versions[&(n - 1)], 1, "the valid update is in use, the bad ones refused: {versions:?}");
    let before = latency.range(..20).map(|(_, d)| *d).max().unwrap();
    let after = latency.range(20..).map(|(_, d)| *d).max().unwrap();
    println!("max TargetState latency before the swap {before:?}, after {after:?}");
    assert!(after <= before + Duration::from_millis(200), "a swap delayed a frame by more than a frame time: {before:?} → {after:?}");
    let mut learnt = 0;
    while let Some(s) = samples.recv_timeout(Duration::from_millis(200)).await.unwrap() {
        assert!(!s.msg.samples.is_empty());
        assert!(s.msg.samples.iter().all(|x| x.patch.rgb.len() == 256 * 128 * 3));
        // A frame whose target is overlapped sends only the occluders in front of it, as "other".
        if s.msg.samples.iter().any(|x| x.label == rpf_proto::SampleLabel::Target) {
            learnt += 1;
        }
    }
    assert!(learnt >= 10, "samples for the trainer on learning frames: {learnt}");
    bus.close().await;
}

/// Tracks whose frame never comes (dropped on the way) and tracks that queue
/// up while reid works are answered too: the target carried from the
/// tracker's ids, with that frame's box, marked `carried`, nothing learned.
#[tokio::test(flavor = "multi_thread")]
async fn tracks_without_their_frame_or_behind_are_answered_with_the_carried_target() {
    let _turn = one_at_a_time();
    let gt = pets_gt_tracks();
    let bus = Bus::new("reid-carry").await;
    let targets = &bus.targets;
    let target = gt[&0][0].id;
    let (_reid, frames, tracks) = bus.start_reid(target).await;
    let tracks_of = |seq: u64| Tracks { frame_seq: seq, image_width: 768, image_height: 576, tracks: gt.get(&seq).cloned().unwrap_or_default() };
    let mut states = BTreeMap::new();
    async fn collect(targets: &Subscriber<rpf_proto::TargetState>, states: &mut BTreeMap<u64, rpf_proto::TargetState>, wait: Duration) {
        let until = Instant::now() + wait;
        while let Some(r) = targets.recv_timeout(until.saturating_duration_since(Instant::now())).await.unwrap() {
            states.insert(r.msg.frame_seq, r.msg);
        }
    }
    // 20 frames at a pace reid keeps up with: the target is chosen and tracked.
    for seq in 0..20u64 {
        frames.put_with_seq(&pets_frame(seq), seq, rpf_proto::now_ns()).await.unwrap();
        tracks.put_with_seq(&tracks_of(seq), seq, rpf_proto::now_ns()).await.unwrap();
        collect(targets, &mut states, Duration::from_millis(250)).await;
    }
    // Frames 20–22 are lost on the way; their tracks arrive.
    for seq in 20..23u64 {
        tracks.put_with_seq(&tracks_of(seq), seq, rpf_proto::now_ns()).await.unwrap();
    }
    collect(targets, &mut states, Duration::from_secs(2)).await;
    // Frames 23–32 are at reid before their tracks, which then come back to back: while
    // reid decides the first, the other nine queue (ten small puts take far less than a
    // decision on any machine; paced at 30 fps, a fast machine kept up and nothing queued).
    for seq in 23..33u64 {
        frames.put_with_seq(&pets_frame(seq), seq, rpf_proto::now_ns()).await.unwrap();
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    for seq in 23..33u64 {
        tracks.put_with_seq(&tracks_of(seq), seq, rpf_proto::now_ns()).await.unwrap();
    }
    collect(targets, &mut states, Duration::from_secs(3)).await;
    // One more at an easy pace: decided again.
    frames.put_with_seq(&pets_frame(33), 33, rpf_proto::now_ns()).await.unwrap();
    tracks.put_with_seq(&tracks_of(33), 33, rpf_proto::now_ns()).await.unwrap();
    collect(targets, &mut states, Duration::from_secs(3)).await;

    // Every Tracks answered, as reid counts what it published: the target topic is
    // realtime (dropped, not queued, under congestion), so a burst of answers may lose
    // some on the way to this subscriber, and it must lose none outside the burst.
    let replies = bus.session.get(bus.keys.stats("reid")).timeout(Duration::from_secs(3)).await.unwrap();
    let reply = replies.recv_async().await.unwrap();
    let (_, st) = rpf_proto::decode::<rpf_proto::ServiceStatus>(&reply.result().unwrap().payload().to_bytes()).unwrap();
    let published = st.topics.iter().find(|t| t.key.ends_with("/reid/target")).map(|t| t.messages);
    assert_eq!(published, Some(34), "reid answers every Tracks: {st:?}");
    let missing: Vec<u64> = (0..34).filter(|s| !states.contains_key(s)).collect();
    assert!(missing.iter().all(|s| (23..33).contains(s)), "answers lost outside the burst: {missing:?}");
    assert!(states.range(12..20).all(|(_, s)| !s.carried && s.target_id == Some(target)), "decided and tracked before the loss");
    for seq in 20..23u64 {
        let s = &states[&seq];
        let own = gt[&seq].iter().find(|t| t.id == target).map(|t| t.bbox);
        assert!(s.carried && !s.learned && s.scores.is_empty(), "frame {seq}: {s:?}");
        assert_eq!((s.target_id, s.bbox), (Some(target), own), "frame {seq}: the tracker's box of the target, in that frame");
        assert!(s.decision.starts_with("carried"), "{}", s.decision);
    }
    let burst: Vec<Option<bool>> = (23..33).map(|seq| states.get(&seq).map(|s| s.carried)).collect();
    println!("burst of 10: carried {burst:?} (None: lost on the way)");
    if let Some(newest) = burst[9] {
        assert!(!newest, "the newest tracks of a burst are decided");
    }
    // Tracks that queued while reid decided a frame are carried, not left waiting.
    assert!(burst.iter().filter(|c| **c == Some(true)).count() >= 2, "tracks faster than reid decides are carried: {burst:?}");
    assert!(!states[&33].carried, "after the burst, reid decides again");
    bus.close().await;
}
