//! `rpf demo --record`, `rpf eval recording` and `rpf replay` as a user runs
//! them: a recorded live run scores into the same `frames.jsonl` as the run
//! itself, every message in the file is valid against its own JSON Schema as
//! an MCAP reader that is not rpf's sees it, and a replay delivers the same
//! messages in the same order to `rpf monitor --echo`, and `rpf record` of
//! that replay holds the same target states.

use std::process::{Command, Stdio};
use std::time::Duration;

use crate::common::*;

/// `rpf monitor --echo TOPIC --count N` on `ep`, started and subscribed (it says so on stderr).
fn echo(ep: &str, robot: &str, topic: &str, count: usize) -> Guard {
    spawn_announced(
        Command::new(bin("rpf"))
            .args(["--log", "warn", "monitor", "--robot", robot, "--mode", "client", "--connect", ep, "--echo", topic])
            .args(["--count", &count.to_string(), "--duration", "120"])
            .stdout(Stdio::piped()),
        "echo: subscribed to",
    )
}

/// The echo's lines, once it has printed `count` and ended.
fn echoed(mut g: Guard) -> Vec<serde_json::Value> {
    g.wait_timeout(Duration::from_secs(120)).expect("echo ends after --count messages");
    let mut out = String::new();
    std::io::Read::read_to_string(g.0.stdout.as_mut().unwrap(), &mut out).unwrap();
    out.lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

/// Equal lists, or the first difference named.
fn same(got: &[serde_json::Value], want: &[serde_json::Value], what: &str) {
    if let Some(i) = (0..got.len().max(want.len())).find(|&i| got.get(i) != want.get(i)) {
        panic!("{what}: {} echoed, {} recorded; first difference at {i}:\n echoed   {:?}\n recorded {:?}", got.len(), want.len(), got.get(i), want.get(i));
    }
}

#[test]
fn a_recorded_demo_scores_and_replays_like_the_live_run() {
    let dir = TestDir::new("rpf-recording");
    let recording = dir.join("run.mcap");
    let video = shared().join("data/demo/zed_following.mp4");
    let out = Command::new(bin("rpf"))
        .args(["--log", "warn", "demo", "--video", video.to_str().unwrap(), "--router", &free_endpoint(), "--robot", &robot("rec")])
        .args(["--max-frames", "40", "--interval", "100", "--no-video", "--labels", "tests/data/demo_zed_following_labels.txt"])
        .args(["--out", dir.join("live").to_str().unwrap(), "--record", recording.to_str().unwrap()])
        .current_dir(repo())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "demo failed:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));

    // Scored from the recording: the same frames.jsonl and metrics, and the annotated
    // video drawn on the recorded camera frames.
    let eval = dir.join("from-recording");
    rpf(&[
        "eval",
        "recording",
        "--recording",
        recording.to_str().unwrap(),
        "--labels",
        "tests/data/demo_zed_following_labels.txt",
        "--out",
        eval.to_str().unwrap(),
    ]);
    let live = std::fs::read_to_string(dir.join("live/frames.jsonl")).unwrap();
    assert_eq!(live.lines().count(), 40);
    assert_eq!(std::fs::read_to_string(eval.join("frames.jsonl")).unwrap(), live, "frames.jsonl from the recording differs from the live run's");
    let metrics =
        |p: &std::path::Path| serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(p.join("summary.json")).unwrap()).unwrap()["metrics"].clone();
    assert_eq!(metrics(&eval), metrics(&dir.join("live")));
    assert_eq!(video_frames(&eval.join("annotated.mp4")), 40);

    // Readable without rpf: the Python `mcap` reader and a JSON Schema validator
    // (scripts/requirements-tools.txt) check every message against its channel's schema.
    let check = Command::new(repo().join(".rpf/tools/bin/python")).arg(repo().join("tests/data/check_mcap.py")).arg(&recording).output().unwrap();
    assert!(check.status.success(), "{}", String::from_utf8_lossy(&check.stderr));
    let counts: serde_json::Value = serde_json::from_slice(&check.stdout).unwrap();
    let count = |suffix: &str| counts.as_object().unwrap().iter().find(|(k, _)| k.ends_with(suffix)).map_or(0, |(_, v)| v.as_u64().unwrap());
    assert_eq!(count("/camera/frames"), 40, "{counts}");
    assert!(count("/reid/target") >= 20 && count("/tracker/tracks") >= 20 && count("/follower/cmd_vel") >= 20, "{counts}");

    // Replayed into a fresh router, under another robot name: the same messages in the
    // same order, header and all, as the recording holds. At the recorded pace: a
    // `--pace fast` burst loses large reliable messages on the way (README, "Known problem").
    let reader = rpf_recording::RecordingReader::open(&recording).unwrap();
    let recorded = reader.read_all().unwrap();
    let (_router, ep) = router();
    let replay_robot = robot("replay");
    let expected = |suffix: &str| -> Vec<serde_json::Value> {
        recorded
            .iter()
            .filter(|m| m.key.ends_with(suffix))
            .map(|m| {
                let (h, v) = rpf_proto::envelope::decode_to_json(&m.envelope).unwrap();
                serde_json::json!({ "key": format!("rpf/{replay_robot}{suffix}"), "header": h, "message": v })
            })
            .collect()
    };
    let (targets, frames) = (expected("/reid/target"), expected("/camera/frames"));
    // `rpf record` on the replay: what it writes must be the recording again.
    let again = dir.join("again.mcap");
    let mut recorder = spawn_announced(
        Command::new(bin("rpf"))
            .args(["--log", "warn", "record", "--robot", &replay_robot, "--mode", "client", "--connect", &ep, "--out", again.to_str().unwrap()])
            .args(["--count", &recorded.len().to_string(), "--duration", "30"])
            .stdout(Stdio::piped()),
        "record: recording",
    );
    let target_echo = echo(&ep, &replay_robot, "reid/target", targets.len());
    let frame_echo = echo(&ep, &replay_robot, "camera/frames", frames.len());
    // Every key has a subscriber (`rpf record` takes all of them): replay waits for them.
    let said = rpf(&[
        "replay",
        recording.to_str().unwrap(),
        "--pace",
        "recorded",
        "--robot",
        &replay_robot,
        "--wait-for-subscribers",
        "20",
        "--mode",
        "client",
        "--connect",
        &ep,
    ]);
    assert!(said.contains(&format!("replay: {} messages", recorded.len())), "{said}");
    same(&echoed(target_echo), &targets, "reid/target");
    same(&echoed(frame_echo), &frames, "camera/frames");
    assert!(recorder.wait_timeout(Duration::from_secs(40)).expect("record ends after --count messages or 30 s").success());
    // `rpf record` of the replay holds the target states of the recording again, byte for
    // byte. (Not every message: on a --pace fast burst, large reliable ones — samples, weights —
    // go missing, cause not found; see the README.)
    let targets_of =
        |v: &[rpf_recording::Recorded]| -> Vec<Vec<u8>> { v.iter().filter(|m| m.key.ends_with("/reid/target")).map(|m| m.envelope.clone()).collect() };
    let rerecorded = rpf_recording::RecordingReader::open(&again).unwrap().read_all().unwrap();
    assert!(rerecorded.iter().all(|m| m.key.starts_with(&format!("rpf/{replay_robot}/"))));
    assert!(targets_of(&rerecorded) == targets_of(&recorded), "rpf record of the replay: other target states than the recording's");
    std::fs::remove_dir_all(&dir).ok();
}
