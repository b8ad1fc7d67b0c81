//! QoS promises of the wire: a late subscriber of weights starts from the
//! latest version; `rpf monitor --echo` prints decoded messages.

use std::time::Duration;

use crate::common::*;
use rpf_proto::pubsub::{Delivery, Publisher, Subscriber};
use rpf_proto::stats::StatsRegistry;
use rpf_proto::topics::WEIGHTS;
use rpf_proto::{Keys, ModelWeights, NamedTensor, TensorDtype};

fn weights(version: u64) -> ModelWeights {
    let data: Vec<u8> = (0..4).flat_map(|i| (i as f32 * version as f32).to_le_bytes()).collect();
    ModelWeights::checksummed(version, "osnet_x0_25", vec![NamedTensor { name: "fc.0.weight".into(), shape: vec![2, 2], dtype: TensorDtype::F32, data }])
}

#[tokio::test(flavor = "multi_thread")]
async fn a_late_weights_subscriber_gets_the_latest_version_first() {
    let (_router, ep) = router();
    let keys = Keys::new(&robot("latch")).unwrap();
    let trainer = client(&ep).await;
    let stats = StatsRegistry::new("trainer", 7);
    let publ = Publisher::declare(&trainer, &keys, WEIGHTS, &stats).await.unwrap();
    for v in 1..=3 {
        publ.put(&weights(v), rpf_proto::now_ns()).await.unwrap();
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    // A reid service that starts now.
    let reid = client(&ep).await;
    let rstats = StatsRegistry::new("reid", 8);
    let sub = Subscriber::declare(&reid, &keys, WEIGHTS, Delivery::All(8), &rstats).await.unwrap();
    let first = sub.recv_timeout(Duration::from_secs(5)).await.unwrap().expect("the latest weights on joining");
    assert_eq!(first.msg.version, 3);
    assert!(first.msg.verify().is_ok());
    publ.put(&weights(4), rpf_proto::now_ns()).await.unwrap();
    let next = sub.recv_timeout(Duration::from_secs(5)).await.unwrap().expect("live updates after that");
    assert_eq!(next.msg.version, 4);
    // A corrupted tensor is caught by the weights' own checksum.
    let mut bad = weights(5);
    bad.tensors[0].data[0] ^= 1;
    assert!(matches!(bad.verify().unwrap_err(), rpf_proto::WeightsIntegrityError::Checksum { .. }));
    bad.tensors[0].data.pop();
    assert!(matches!(bad.verify().unwrap_err(), rpf_proto::WeightsIntegrityError::Size { .. }));
}

#[test]
fn monitor_echo_prints_decoded_frames_as_json() {
    let (_router, ep) = router();
    let robot = robot("echo");
    let echo = std::process::Command::new(bin("rpf"))
        .args(["--log", "warn", "monitor", "--robot", &robot, "--connect", &ep, "--echo", "camera/frames", "--count", "2", "--duration", "20"])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let src = shared().join("data/pets09_s2l1");
    let mut cam = Guard::spawn(
        camera(&ep, &robot, &["--source", src.to_str().unwrap(), "--pace", "max", "--wait-for-subscribers", "20", "--max-frames", "5"])
            .stdout(std::process::Stdio::null()),
    );
    let out = echo.wait_with_output().unwrap();
    assert!(cam.wait_timeout(Duration::from_secs(20)).is_some());
    let lines: Vec<serde_json::Value> = String::from_utf8(out.stdout).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 2);
    assert_eq!(lines[0]["message"]["width"], 768);
    assert_eq!(lines[0]["header"]["kind"], "Frame");
    assert!(lines[0]["message"]["data"].as_str().unwrap().ends_with("bytes>"));
}
