//! The follower's controller on a recorded target-state stream: `rpf eval
//! follow` with the fixed extractor on PETS09 person 9 (300 frames at the
//! sequence's 7 fps: tracking, losses, re-identifications), replayed with the
//! shipped `[follower]` limits and a 50 ms tick. Every command stays within
//! the speed and acceleration limits; a lost target is a stop on that very
//! state; a stream that goes quiet (a 10-frame gap, and its end) is a stop
//! within the timeout.

use crate::common::*;
use rpf_evaluation::frame_state::FrameState;
use rpf_follower::controller::FollowController;
use rpf_follower::FollowerConfig;
use rpf_proto::{BBox, LifecycleState, StopReason, TargetState, VelocityCommand};

const FPS: f64 = 7.0;
const TICK_NS: u64 = 50_000_000;

/// The lifecycle state a `frames.jsonl` line names (`None`: "no-output", no message arrived for this frame).
fn state_of(line: &serde_json::Value) -> Option<LifecycleState> {
    serde_json::from_value::<FrameState>(line["state"].clone()).expect("a frame state").lifecycle()
}

fn bbox(v: &serde_json::Value) -> Option<BBox> {
    v.is_object().then(|| BBox {
        x: v["x"].as_f64().unwrap() as f32,
        y: v["y"].as_f64().unwrap() as f32,
        w: v["w"].as_f64().unwrap() as f32,
        h: v["h"].as_f64().unwrap() as f32,
    })
}

#[test]
fn recorded_target_states_give_commands_within_limits_and_stops_within_the_timeout() {
    let out = TestDir::new("rpf-follower-replay");
    follow_pets09_task9("fixed", &out, &["--max-frames", "300"]);
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(out.join("frames.jsonl")).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 300);
    let config: FollowerConfig =
        rpf_runtime::load_section(Some(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/rpf.toml"))), "follower").unwrap();
    let mut c = FollowController::new(config.clone());
    let gap = 100..110u64; // the stream goes quiet here (1.4 s)

    let mut commands: Vec<(u64, VelocityCommand)> = Vec::new();
    let mut last_state_ns = 0;
    let mut stale_stops: Vec<(u64, u64)> = Vec::new(); // (last state, stop) times
    let mut lost_states = 0;
    let frame_ns = |i: u64| (i as f64 / FPS * 1e9) as u64;
    let mut now = 0;
    let end = frame_ns(lines.len() as u64) + 2_000_000_000;
    let mut next = 0usize;
    while now <= end {
        if next < lines.len() && frame_ns(next as u64) <= now {
            let l = &lines[next];
            let i = l["frame"].as_u64().unwrap();
            next += 1;
            let Some(state) = state_of(l) else { continue };
            if gap.contains(&i) {
                continue;
            }
            let s = TargetState {
                frame_seq: i,
                state,
                target_id: l["output_track"].as_u64(),
                bbox: bbox(&l["output"]),
                confidence: l["confidence"].as_f64().unwrap_or(0.0) as f32,
                image_width: 768,
                image_height: 576,
                scores: vec![],
                weights_version: 0,
                ..Default::default()
            };
            let cmd = c.on_target(&s, now);
            let following = matches!(state, LifecycleState::Tracking | LifecycleState::InitialTraining) && s.bbox.is_some();
            if !following {
                lost_states += 1;
                assert_eq!(cmd.stop, Some(StopReason::TargetLost), "frame {i} ({state:?}): a stop on the very state that says the target is lost");
            }
            last_state_ns = now;
            commands.push((now, cmd));
            continue;
        }
        if let Some(cmd) = c.on_tick(now) {
            assert_eq!(cmd.stop, Some(StopReason::StaleTargetState));
            stale_stops.push((last_state_ns, now));
            commands.push((now, cmd));
        }
        now += TICK_NS;
    }

    // Limits on every command, and on every change between two moving ones.
    let eps = 1e-4;
    for w in commands.windows(2) {
        let ((t0, a), (t1, b)) = (&w[0], &w[1]);
        assert!(b.linear_x >= 0.0 && b.linear_x <= config.max_linear + eps, "{b:?}");
        assert!(b.angular_z.abs() <= config.max_angular + eps, "{b:?}");
        if b.stop.is_none() {
            let dt = if a.stop.is_some() { 0.1 } else { ((t1 - t0) as f32 / 1e9).min(1.0) };
            let (from_v, from_w) = if a.stop.is_some() { (0.0, 0.0) } else { (a.linear_x, a.angular_z) };
            assert!((b.linear_x - from_v).abs() <= config.max_linear_accel * dt + eps, "linear step {a:?} → {b:?} in {dt} s");
            assert!((b.angular_z - from_w).abs() <= config.max_angular_accel * dt + eps, "angular step {a:?} → {b:?} in {dt} s");
        }
    }
    let moving = commands.iter().filter(|(_, c)| c.stop.is_none() && (c.linear_x > 0.0 || c.angular_z != 0.0)).count();
    let timeout_ns = config.target_timeout_ms * 1_000_000;
    let delays: Vec<f64> = stale_stops.iter().map(|(last, stop)| (stop - last) as f64 / 1e6).collect();
    println!(
        "{} commands from {} states: {moving} moving, {lost_states} stops on a lost target; stale-state stops {:?} ms after the last state (timeout {} ms, tick 50 ms)",
        commands.len(), lines.len(), delays, config.target_timeout_ms
    );
    assert!(moving >= 100, "the follower follows the tracked target: {moving} moving commands");
    assert!(lost_states >= 10, "the stream has losses to stop on: {lost_states}");
    assert_eq!(stale_stops.len(), 2, "one stop for the gap, one after the end: {stale_stops:?}");
    for (last, stop) in &stale_stops {
        assert!(stop - last <= timeout_ns + TICK_NS, "stop {} ms after the last state", (stop - last) / 1_000_000);
    }
    assert!(stale_stops[0].0 < frame_ns(gap.start) && stale_stops[0].1 < frame_ns(gap.end), "the gap's stop comes during the gap");
    std::fs::remove_dir_all(&out).ok();
}
