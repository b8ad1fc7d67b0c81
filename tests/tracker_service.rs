//! The tracker service over zenoh: `Tracks` for every `Detections`, identical
//! to the offline tracker on the same detections.
// The heavy-test turn (`one_at_a_time`) is a std mutex held for the whole async test on purpose.
#![allow(clippy::await_holding_lock)]

use std::collections::BTreeMap;
use std::process::Command;
use std::time::Duration;

use crate::common::*;
use rpf_proto::pubsub::{Delivery, Publisher, Subscriber};
use rpf_proto::stats::StatsRegistry;
use rpf_proto::topics::{DETECTIONS, TRACKS};
use rpf_proto::{BBox, Detections, Keys, PersonDetection, Qos};

#[tokio::test(flavor = "multi_thread")]
async fn the_service_tracks_every_frame_like_the_offline_tracker() {
    // The tracker keeps the newest 32 detections when it falls behind (as on the robot), so
    // the test keeps at most WINDOW frames in flight: a stall of the machine (tests beside
    // this one; frames 210 and 337 were once lost so) then delays frames, it drops none.
    let _turn = one_at_a_time();
    let data = shared().join("data/pets09_s2l1");
    let det_path = data.join("det/det.txt");
    let offline = Command::new(bin("rpf"))
        .args(["--log", "warn", "track", "--det", det_path.to_str().unwrap(), "--fps", "7", "--preset", "reference"])
        .args(["--min-box-area", "0", "--max-aspect-ratio", "1e9", "--out", "-"])
        .output()
        .unwrap();
    assert!(offline.status.success());
    let mut expected: BTreeMap<u64, Vec<(u64, [f64; 4])>> = BTreeMap::new();
    for l in String::from_utf8(offline.stdout).unwrap().lines() {
        let f: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
        expected.entry(f[0] as u64 - 1).or_default().push((f[1] as u64, [f[2], f[3], f[4], f[5]]));
    }

    let mut frames: BTreeMap<u64, Vec<PersonDetection>> = (0..795).map(|i| (i, Vec::new())).collect();
    for l in std::fs::read_to_string(&det_path).unwrap().lines() {
        let f: Vec<f32> = l.split(',').map(|x| x.parse().unwrap()).collect();
        let p = PersonDetection { bbox: BBox { x: f[2], y: f[3], w: f[4], h: f[5] }, score: f[6], ..Default::default() };
        frames.get_mut(&(f[0] as u64 - 1)).unwrap().push(p);
    }

    let (_router, ep) = router();
    let robot = robot("tracker");
    let cfg = std::env::temp_dir().join(format!("rpf-tracker-{}.toml", std::process::id()));
    std::fs::write(&cfg, "[tracker]\npreset = \"reference\"\nfps = 7.0\n").unwrap();
    let session = client(&ep).await;
    let stats = StatsRegistry::new("test", 1);
    let keys = Keys::new(&robot).unwrap();
    let sub = Subscriber::declare(&session, &keys, TRACKS, Delivery::All(1024), &stats).await.unwrap();
    let _tracker =
        Guard::spawn(Command::new(bin("rpf-tracker")).args(["--robot", &robot, "--connect", &ep, "--config", cfg.to_str().unwrap(), "--log", "warn"]));
    let publ = Publisher::declare_with_qos(&session, &keys, DETECTIONS, Qos::Reliable, &stats).await.unwrap();
    // The tracker subscribes to detections last (after declaring its tracks publisher): subscribed means ready.
    assert!(publ.wait_for_subscribers(Duration::from_secs(20)).await.unwrap(), "tracker never subscribed");
    const WINDOW: usize = 16;
    let mut received = Vec::with_capacity(frames.len());
    for (seq, persons) in &frames {
        if *seq as usize >= received.len() + WINDOW {
            let n = received.len();
            received.push(sub.recv_timeout(Duration::from_secs(10)).await.unwrap().unwrap_or_else(|| panic!("no Tracks for frame {n}")));
        }
        let d = Detections { frame_seq: *seq, image_width: 768, image_height: 576, persons: persons.clone() };
        publ.put_with_seq(&d, *seq, rpf_proto::now_ns()).await.unwrap();
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    while received.len() < frames.len() {
        let n = received.len();
        received.push(sub.recv_timeout(Duration::from_secs(10)).await.unwrap().unwrap_or_else(|| panic!("no Tracks for frame {n}")));
    }
    for (seq, r) in (0..795u64).zip(&received) {
        assert_eq!(r.msg.frame_seq, seq);
        let want = expected.remove(&seq).unwrap_or_default();
        assert_eq!(r.msg.tracks.len(), want.len(), "frame {seq}");
        for (t, (id, b)) in r.msg.tracks.iter().zip(&want) {
            assert_eq!(t.id, *id, "frame {seq}");
            let got = [t.bbox.x as f64, t.bbox.y as f64, t.bbox.w as f64, t.bbox.h as f64];
            assert!(got.iter().zip(b).all(|(g, w)| (g - w).abs() < 0.006), "frame {seq}: {got:?} vs {b:?}");
            assert!(frames[&seq].iter().any(|p| p.bbox == t.detection.bbox), "frame {seq}: the matched detection travels with the track");
        }
    }
}
