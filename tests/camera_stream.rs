//! The camera service over real zenoh on loopback: every frame in order to a
//! blocking subscriber; only the newest to a slow keep-newest one.

use std::time::Duration;

use crate::common::*;
use rpf_proto::pubsub::{Delivery, Subscriber};
use rpf_proto::stats::StatsRegistry;
use rpf_proto::topics::FRAMES;
use rpf_proto::{Keys, PixelEncoding};

/// Receives `expected` frames and checks they are 0, 1, 2, … in order.
async fn receive_all_in_order(source: &str, encoding: &str, expected: u64, size: (u32, u32)) {
    let (_router, ep) = router();
    let robot = robot("all");
    let session = client(&ep).await;
    let stats = StatsRegistry::new("test", 1);
    let sub = Subscriber::declare(&session, &Keys::new(&robot).unwrap(), FRAMES, Delivery::All(4), &stats).await.unwrap();
    let mut cam = Guard::spawn(&mut camera(&ep, &robot, &["--source", source, "--pace", "max", "--wait-for-subscribers", "20", "--encoding", encoding]));
    for want in 0..expected {
        let r = sub.recv_timeout(Duration::from_secs(20)).await.unwrap().unwrap_or_else(|| panic!("frame {want} of {expected} never came"));
        assert_eq!((r.msg.seq, r.header.seq, r.msg.source_index), (want, want, want));
        assert_eq!((r.msg.width, r.msg.height), size);
        match r.msg.encoding {
            PixelEncoding::Rgb8 => assert_eq!(r.msg.data.len(), (size.0 * size.1 * 3) as usize),
            PixelEncoding::Jpeg => {
                if want == 0 {
                    let img = image::load_from_memory(&r.msg.data).expect("a decodable JPEG");
                    assert_eq!((img.width(), img.height()), size);
                }
            }
        }
    }
    let status = cam.wait_timeout(Duration::from_secs(20)).expect("camera exits at the end of its source");
    assert!(status.success(), "camera exited with {status}");
    assert!(sub.recv_timeout(Duration::from_millis(300)).await.unwrap().is_none(), "no frame beyond the source's last");
    assert_eq!(sub.counters().snapshot().decode_errors, 0);
}

#[tokio::test(flavor = "multi_thread")]
async fn every_pets09_frame_arrives_in_order() {
    let src = shared().join("data/pets09_s2l1");
    receive_all_in_order(src.to_str().unwrap(), "jpeg", 795, (768, 576)).await;
}

#[tokio::test(flavor = "multi_thread")]
async fn every_demo_video_frame_arrives_in_order_as_raw_rgb() {
    let src = shared().join("data/demo/zed_following.mp4");
    receive_all_in_order(src.to_str().unwrap(), "raw", 312, (640, 360)).await;
}

#[tokio::test(flavor = "multi_thread")]
async fn a_slow_keep_newest_subscriber_gets_only_the_newest_frames() {
    let (_router, ep) = router();
    let robot = robot("newest");
    let session = client(&ep).await;
    let stats = StatsRegistry::new("test", 1);
    let sub = Subscriber::declare(&session, &Keys::new(&robot).unwrap(), FRAMES, Delivery::KeepNewest(1), &stats).await.unwrap();
    let src = shared().join("data/pets09_s2l1");
    // 200 frames at 100 fps = 2 s; the subscriber takes one every 100 ms.
    let mut cam =
        Guard::spawn(&mut camera(&ep, &robot, &["--source", src.to_str().unwrap(), "--fps", "100", "--max-frames", "200", "--wait-for-subscribers", "20"]));
    let mut seqs = Vec::new();
    while let Some(r) = sub.recv_timeout(Duration::from_secs(3)).await.unwrap() {
        seqs.push(r.msg.seq);
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert!(cam.wait_timeout(Duration::from_secs(10)).expect("camera exits").success());
    println!("slow subscriber received {} of 200 frames: {seqs:?}", seqs.len());
    assert!(seqs.windows(2).all(|w| w[0] < w[1]), "frames out of order: {seqs:?}");
    assert!(seqs.len() < 60, "a slow subscriber should skip most frames, got {}", seqs.len());
    assert!(seqs.windows(2).any(|w| w[1] - w[0] > 3), "no frame was skipped: {seqs:?}");
    assert_eq!(seqs.last(), Some(&199), "the newest frame must be the last one received");
}
