//! The perception service over zenoh: `Detections` for the frames it processes,
//! a frame that does not decode counted and skipped, and the pipeline
//! camera → perception → tracker producing tracks.

use std::process::{Command, Stdio};
use std::time::Duration;

use crate::common::*;
use rpf_proto::pubsub::{Delivery, Publisher, Subscriber};
use rpf_proto::stats::StatsRegistry;
use rpf_proto::topics::{DETECTIONS, FRAMES, TRACKS};
use rpf_proto::{Frame, Keys, PixelEncoding, Qos, ServiceStatus};

fn perception(ep: &str, robot: &str) -> Guard {
    Guard::spawn(Command::new(bin("rpf-perception")).args(["--robot", robot, "--connect", ep, "--log", "warn"]).current_dir(env!("CARGO_MANIFEST_DIR")))
}

#[tokio::test(flavor = "multi_thread")]
async fn a_bad_frame_is_counted_and_skipped_and_good_ones_are_detected() {
    let (_router, ep) = router();
    let robot = robot("perc");
    let keys = Keys::new(&robot).unwrap();
    let session = client(&ep).await;
    let stats = StatsRegistry::new("test", 1);
    let sub = Subscriber::declare(&session, &keys, DETECTIONS, Delivery::All(16), &stats).await.unwrap();
    let _perception = perception(&ep, &robot);
    let publ = Publisher::declare_with_qos(&session, &keys, FRAMES, Qos::Reliable, &stats).await.unwrap();
    // Perception subscribes to frames last: subscribed means ready.
    assert!(publ.wait_for_subscribers(Duration::from_secs(30)).await.unwrap(), "perception never subscribed");
    let jpeg = std::fs::read(shared().join("data/pets09_s2l1/img1/000001.jpg")).unwrap();
    let frame =
        |seq: u64, width: u32, data: Vec<u8>| Frame { seq, source_index: seq, source: "t".into(), width, height: 576, encoding: PixelEncoding::Jpeg, data };
    // Wrong stated size, then not a JPEG at all, then a good frame; spaced out,
    // since the keep-newest subscriber would rightly skip a frame a newer one replaces.
    publ.put_with_seq(&frame(0, 640, jpeg.clone()), 0, rpf_proto::now_ns()).await.unwrap();
    tokio::time::sleep(Duration::from_millis(1000)).await;
    publ.put_with_seq(&frame(1, 768, b"garbage".to_vec()), 1, rpf_proto::now_ns()).await.unwrap();
    tokio::time::sleep(Duration::from_millis(1000)).await;
    publ.put_with_seq(&frame(2, 768, jpeg), 2, rpf_proto::now_ns()).await.unwrap();
    let r = sub.recv_timeout(Duration::from_secs(20)).await.unwrap().expect("detections of the good frame");
    assert_eq!(r.msg.frame_seq, 2);
    assert!(r.msg.persons.len() >= 3, "PETS09 frame 1 has several people: {}", r.msg.persons.len());
    assert!(r.msg.persons.iter().any(|p| p.keypoints.len() == 33));
    let replies = session.get(keys.stats("perception")).timeout(Duration::from_secs(2)).await.unwrap();
    let reply = replies.recv_async().await.unwrap();
    let (_, st) = rpf_proto::decode::<ServiceStatus>(&reply.result().unwrap().payload().to_bytes()).unwrap();
    let frames = st.topics.iter().find(|t| t.key.ends_with("/camera/frames")).unwrap();
    assert_eq!(frames.decode_errors, 2, "{st:?}");
}

#[tokio::test(flavor = "multi_thread")]
async fn camera_perception_and_tracker_produce_tracks() {
    let (_router, ep) = router();
    let robot = robot("pipe");
    let keys = Keys::new(&robot).unwrap();
    let session = client(&ep).await;
    let stats = StatsRegistry::new("test", 1);
    let sub = Subscriber::declare(&session, &keys, TRACKS, Delivery::All(64), &stats).await.unwrap();
    let _perception = perception(&ep, &robot);
    let _tracker = Guard::spawn(Command::new(bin("rpf-tracker")).args(["--robot", &robot, "--connect", &ep, "--log", "warn"]));
    wait_subscribed(&session, &keys, FRAMES, "perception").await;
    wait_subscribed(&session, &keys, DETECTIONS, "the tracker").await;
    let video = shared().join("data/demo/zed_following.mp4");
    let _camera = Guard::spawn(camera(&ep, &robot, &["--source", video.to_str().unwrap(), "--max-frames", "40", "--fps", "5"]).stdout(Stdio::null()));
    let mut confirmed = 0;
    while let Some(r) = sub.recv_timeout(Duration::from_secs(15)).await.unwrap() {
        if !r.msg.tracks.is_empty() {
            confirmed += 1;
            assert!(r.msg.tracks.iter().all(|t| t.bbox.w > 0.0 && t.detection.score > 0.0));
        }
        if r.msg.frame_seq >= 39 {
            break;
        }
    }
    assert!(confirmed >= 20, "frames with tracks: {confirmed}");
}
