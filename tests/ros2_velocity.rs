//! The follower's command as a ROS 2 base on rmw_zenoh receives it: the real
//! `rpf-follower` binary with `[follower.ros2] transport = "rmw_zenoh"`, and
//! every sample decoded the way rmw_zenoh's subscription does
//! (github.com/ros2/rmw_zenoh, `rmw_subscription_data.cpp` at
//! a72659a6a65404a4ed43b7f41a6fc514d737e602: no attachment, no message;
//! `AttachmentData(const zenoh::Bytes &)` in `attachment_helpers.cpp` at
//! 534747dca92adf15e1b1b975123037ca278db5ba: int64, int64, array of 16 bytes,
//! read with zenoh-ext's deserializer), the graph tokens split into
//! rmw_zenoh's thirteen fields (`liveliness_utils.cpp` at
//! 3411fdec149fe0c932f24d4d79ef908eb81d7482), and the payload read as a CDR
//! `TwistStamped`.

use std::process::Command;
use std::time::Duration;

use crate::common::*;
use rpf_follower::twist::decode_twist_stamped;
use rpf_proto::pubsub::{Delivery, Publisher, Subscriber};
use rpf_proto::stats::StatsRegistry;
use rpf_proto::topics::{CMD_VEL, TARGET};
use rpf_proto::{BBox, Keys, LifecycleState, TargetState};
use zenoh::sample::SampleKind;

const DOMAIN: u32 = 7;
const TWIST_STAMPED: &str = "geometry_msgs::msg::dds_::TwistStamped_/RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64";

/// rmw_zenoh's `AttachmentData(const zenoh::Bytes &)`.
fn rmw_attachment(bytes: &zenoh::bytes::ZBytes) -> (i64, i64, [u8; 16]) {
    let mut d = zenoh_ext::ZDeserializer::new(bytes);
    let seq: i64 = d.deserialize().expect("sequence_number");
    let ts: i64 = d.deserialize().expect("source_timestamp");
    let gid: [u8; 16] = d.deserialize().expect("source_gid: an array of 16 bytes");
    assert!(d.done(), "nothing after the gid");
    (seq, ts, gid)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_ros2_base_on_rmw_zenoh_gets_every_command_with_its_attachment_stamp_and_graph_tokens() {
    let (_router, ep) = router();
    let name = robot("ros2");
    let keys = Keys::new(&name).unwrap();
    let dir = TestDir::new("rpf-ros2");
    let config = dir.join("rpf.toml");
    std::fs::write(
        &config,
        format!(
            "[follower.ros2]\ntransport = \"rmw_zenoh\"\nmessage = \"twist_stamped\"\nnamespace = \"/{{robot}}\"\ndomain_id = {DOMAIN}\nframe_id = \"base_footprint\"\n"
        ),
    )
    .unwrap();

    let session = client(&ep).await;
    let graph = session.liveliness().declare_subscriber(format!("@ros2_lv/{DOMAIN}/**")).history(true).await.unwrap();
    let ros_key = format!("{DOMAIN}/{name}/cmd_vel/{TWIST_STAMPED}");
    let ros = session.declare_subscriber(format!("{DOMAIN}/**")).await.unwrap();
    let stats = StatsRegistry::new("test", 6);
    let rpf_cmds = Subscriber::declare(&session, &keys, CMD_VEL, Delivery::All(1024), &stats).await.unwrap();
    let mut follower =
        Guard::spawn(Command::new(bin("rpf-follower")).args(["--robot", &name, "--connect", &ep, "--log", "warn", "--config", config.to_str().unwrap()]));
    let target = Publisher::declare(&session, &keys, TARGET, &stats).await.unwrap();
    assert!(target.wait_for_subscribers(Duration::from_secs(20)).await.unwrap(), "the follower never subscribed");

    // The graph: a node and a publisher, from one zenoh session.
    let mut tokens = Vec::new();
    while tokens.len() < 2 {
        let s = tokio::time::timeout(Duration::from_secs(10), graph.recv_async()).await.expect("the follower's graph tokens").unwrap();
        assert_eq!(s.kind(), SampleKind::Put);
        tokens.push(s.key_expr().to_string());
    }
    let node = tokens.iter().find(|t| t.contains("/NN/")).expect("a node token");
    let publisher = tokens.iter().find(|t| t.contains("/MP/")).expect("a publisher token");
    let n: Vec<&str> = node.split('/').collect();
    let p: Vec<&str> = publisher.split('/').collect();
    assert_eq!(n.len(), 9, "a node token ends at the node name: {node}");
    assert_eq!(p.len(), 13, "a publisher token has the topic, type, hash and QoS: {publisher}");
    assert_eq!(&n[..2], ["@ros2_lv", &DOMAIN.to_string()]);
    assert!(n[2].len() >= 16 && n[2].chars().all(|c| c.is_ascii_hexdigit()), "the zid: {}", n[2]);
    assert_eq!(p[2], n[2], "node and publisher come from one session");
    assert_eq!((n[3], n[4], n[5]), ("0", "0", "NN"));
    assert_eq!((p[3], p[4], p[5]), ("0", "1", "MP"));
    let ns = format!("%{name}");
    assert_eq!(&n[6..], ["%", ns.as_str(), "rpf_follower"]);
    assert_eq!(&p[6..9], ["%", ns.as_str(), "rpf_follower"]);
    assert_eq!(p[9], format!("%{name}%cmd_vel"));
    assert_eq!(format!("{}/{}", p[10], p[11]), TWIST_STAMPED);
    // rmw_zenoh's keyexpr_to_qos: six ':' fields, history "kind,depth", deadline and lifespan "s,ns", liveliness "kind,s,ns".
    let qos: Vec<&str> = p[12].split(':').collect();
    assert_eq!(qos.len(), 6);
    assert_eq!((qos[0], qos[1], qos[2]), ("", "", ",10"), "reliable, volatile (rmw_zenoh's defaults), keep last 10");
    assert_eq!((qos[3].split(',').count(), qos[4].split(',').count(), qos[5].split(',').count()), (2, 2, 3));
    let gid = rpf_follower::ros2::gid(publisher);

    // Target states with known capture times: the target right of centre and far, so the robot drives and turns.
    let t0 = rpf_proto::now_ns() - 5_000_000_000;
    let captures: Vec<u64> = (0..20u64).map(|i| t0 + i * 100_000_000).collect();
    for (seq, &capture) in captures.iter().enumerate() {
        let h = 300.0 - 5.0 * seq as f32;
        let s = TargetState {
            frame_seq: seq as u64,
            state: LifecycleState::Tracking,
            target_id: Some(1),
            bbox: Some(BBox { x: 500.0, y: 100.0, w: h / 3.0, h }),
            confidence: 0.9,
            image_width: 768,
            image_height: 576,
            ..Default::default()
        };
        target.put_with_seq(&s, seq as u64, capture).await.unwrap();
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    // A clean stop: the last command is a stop, and the graph tokens go away.
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(follower.pid() as i32), nix::sys::signal::Signal::SIGTERM).unwrap();
    assert!(follower.wait_timeout(Duration::from_secs(10)).is_some_and(|s| s.success()), "the follower exits cleanly on SIGTERM");
    tokio::time::sleep(Duration::from_millis(300)).await;

    let mut samples = Vec::new();
    while let Ok(s) = ros.try_recv() {
        let Some(s) = s else { break };
        samples.push(s);
    }
    let mut rpf = Vec::new();
    while let Ok(Some(c)) = rpf_cmds.recv_timeout(Duration::ZERO).await {
        rpf.push((c.header.capture_ns, c.msg));
    }
    assert!(samples.len() >= 20, "a command per target state at least: {} samples", samples.len());
    assert_eq!(samples.len(), rpf.len(), "one ROS 2 command per rpf command");
    let mut moving = 0;
    for (i, (s, (capture, cmd))) in samples.iter().zip(&rpf).enumerate() {
        assert_eq!(s.key_expr().as_str(), ros_key);
        let (seq, ts, sample_gid) = rmw_attachment(s.attachment().expect("rmw_zenoh drops a sample without an attachment"));
        assert_eq!(seq, i as i64 + 1, "sequence numbers count from 1 without a gap");
        assert!(ts.abs_diff(rpf_proto::now_ns() as i64) < 30_000_000_000, "source timestamp is the publisher's clock in ns: {ts}");
        assert_eq!(sample_gid, gid, "the GID is the hash of the publisher's token");
        let (header, twist) = decode_twist_stamped(&s.payload().to_bytes()).expect("a CDR TwistStamped");
        assert_eq!(header.frame_id, "base_footprint");
        assert_eq!(header.stamp_ns, *capture, "stamped with the capture time of the frame the command answers");
        assert_eq!(twist.linear, [cmd.linear_x as f64, 0.0, 0.0]);
        assert_eq!(twist.angular, [0.0, 0.0, cmd.angular_z as f64]);
        if cmd.stop.is_none() {
            assert!(captures.contains(capture), "a command for a target state carries that state's capture time");
            moving += (twist.linear[0] > 0.0 && twist.angular[2] < 0.0) as usize;
        }
    }
    assert!(moving >= 10, "the base was told to drive and turn right: {moving} commands");
    assert!(rpf.first().unwrap().1.stop.is_some() && rpf.last().unwrap().1.stop.is_some(), "a stop first and last");
    let mut gone = 0;
    while let Ok(Ok(s)) = tokio::time::timeout(Duration::from_secs(2), graph.recv_async()).await {
        gone += (s.kind() == SampleKind::Delete) as usize;
        if gone == 2 {
            break;
        }
    }
    assert_eq!(gone, 2, "node and publisher leave the ROS graph when the follower stops");
    std::fs::remove_dir_all(&dir).ok();
}
