//! `rpf eval follow --mode realtime`: the services over zenoh at the recorded frame rate.
//! Each test takes the heavy-test turn so that no lock-step evaluation or other
//! whole stack competes with it for the 2 cores: its figures depend on the frame
//! path keeping up and on the trainer (at nice 10) getting CPU time.

use crate::common::*;

#[test]
fn realtime_mode_runs_through_the_services_and_writes_the_annotated_video() {
    // The whole stack in realtime: it keeps up at 7 fps only with the cores to itself.
    let _turn = one_at_a_time();
    let out = TestDir::new("rpf-follow-realtime");
    let video = out.join("annotated.mp4");
    let printed = follow_pets09_task9("ocl", &out, &["--mode", "realtime", "--max-frames", "100", "--video-out", video.to_str().unwrap()]);
    println!("{printed}");
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["target_frames"], 100);
    assert!(s["method"].as_str().unwrap().contains("realtime"));
    let frames: Vec<serde_json::Value> = std::fs::read_to_string(out.join("frames.jsonl")).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(frames.len(), 100);
    // At 7 fps the frame path keeps up: (almost) every frame has a target state.
    let missing = frames.iter().filter(|f| f["state"] == "no-output").count();
    assert!(missing <= 10, "{missing} frames without a target state");
    // First measurements: 0.40 success twice (lock-step on the same frames: 0.79). Realtime runs
    // are not deterministic (the trainer runs at its own pace), so the floor is loose.
    let success = s["success_rate"].as_f64().unwrap();
    assert!(success >= 0.25, "realtime success {success}");
    for k in ["perception_ms", "tracking_ms", "reid_ms"] {
        assert!(s["timing"][k].as_f64().unwrap() > 0.0, "timing.{k}");
    }
    assert_eq!(video_frames(&video), 100);
    std::fs::remove_dir_all(&out).ok();
}

/// `rpf eval pets09 --mode realtime`: each task through the services, scored like lock-step.
/// With the fixed extractor nothing learns at its own pace, so realtime should give
/// lock-step's figures unless the frame path drops frames (task 5 measured equal to the frame).
#[test]
fn the_pets09_table_runs_in_realtime_and_the_fixed_extractor_matches_lock_step() {
    let _turn = one_at_a_time();
    let table = |mode: &str| {
        let (summary, out) = pets09("fixed", &["--mode", mode, "--tasks", "9", "--max-frames", "100"]);
        let task: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("fixed/task09/summary.json")).unwrap()).unwrap();
        let frames = std::fs::read_to_string(out.join("fixed/task09/frames.jsonl")).unwrap().lines().count();
        let drops = out.join("fixed/task09/drops.json").is_file();
        std::fs::remove_dir_all(&out).ok();
        (summary["fixed"]["mean_success_rate"].as_f64().unwrap(), task, frames, drops)
    };
    let (realtime, task, frames, drops) = table("realtime");
    assert!(task["method"].as_str().unwrap().contains("realtime"), "{task}");
    assert_eq!(frames, 100);
    assert!(drops, "drops.json: the frames each stage dropped");
    let (lockstep, task, _, drops) = table("lockstep");
    assert!(!task["method"].as_str().unwrap().contains("realtime") && !drops);
    assert!((realtime - lockstep).abs() <= 0.10, "fixed extractor: realtime {realtime:.3} against lock-step {lockstep:.3}");
}
