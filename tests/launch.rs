//! `rpf launch` and `rpf demo` as a user runs them: a killed service comes
//! back as a new instance, the monitor sees it, Ctrl-C stops everything.

mod common;

use std::process::{Command, Stdio};
use std::time::Duration;

use common::*;

/// Each test here runs the whole stack (router and six services); three at once on a
/// 2-core machine starve the realtime path (the demo test dropped below 15 of 30
/// frames with a target once perception moved to BlazePose full), so they take turns.
fn whole_stack() -> std::sync::MutexGuard<'static, ()> {
    one_at_a_time()
}

/// One `rpf monitor --json` snapshot of `robot` taken over `secs` seconds.
fn monitor(ep: &str, robot: &str, secs: f64) -> serde_json::Value {
    let out = Command::new(bin("rpf"))
        .args(["--log", "warn", "monitor", "--robot", robot, "--mode", "client", "--connect", ep, "--json"])
        .args(["--duration", &secs.to_string(), "--interval", &secs.to_string()])
        .output()
        .unwrap();
    assert!(out.status.success(), "monitor failed: {}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    serde_json::from_str(text.lines().last().expect("a snapshot line")).unwrap()
}

/// (instance, pid) of the live camera, and the frame rate the monitor saw.
fn live_camera(snap: &serde_json::Value) -> (String, u64, f64) {
    let cams: Vec<_> = snap["services"].as_array().unwrap().iter().filter(|s| s["service"] == "camera" && s["alive"] == true).collect();
    assert_eq!(cams.len(), 1, "one live camera expected: {snap}");
    let pid = cams[0]["stats"]["pid"].as_u64().expect("the camera answered its stats query");
    let rate = snap["topics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["key"].as_str().unwrap().ends_with("/camera/frames"))
        .map_or(0.0, |t| t["rate_hz"].as_f64().unwrap());
    (cams[0]["instance"].as_str().unwrap().to_string(), pid, rate)
}

fn alive(pid: u64) -> bool {
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid as i32), None).is_ok()
}

#[test]
fn a_killed_camera_is_restarted_as_a_new_instance() {
    let _turn = whole_stack();
    let ep = free_endpoint();
    let robot = robot("launch");
    let pets = shared().join("data/pets09_s2l1");
    let camera_args = format!("camera=--source {} --loop --fps 20", pets.display());
    let mut launch = Guard::spawn(
        Command::new(bin("rpf"))
            .args(["--log", "warn", "launch", "--services", "camera", "--robot", &robot, "--router", &ep])
            .args(["--args", &camera_args])
            .stdout(Stdio::null()),
    );
    wait_for_tcp(&ep, Duration::from_secs(15));

    let (first, pid1, rate1) = live_camera(&monitor(&ep, &robot, 2.0));
    assert!(rate1 > 5.0, "frames flow before the kill ({rate1} Hz)");
    let t0 = std::time::Instant::now();
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid1 as i32), nix::sys::signal::Signal::SIGKILL).unwrap();

    // Poll until a new instance is alive and publishing.
    let (second, pid2, rate2) = loop {
        assert!(t0.elapsed() < Duration::from_secs(20), "the camera did not come back");
        let snap = monitor(&ep, &robot, 1.0);
        let live: Vec<_> = snap["services"].as_array().unwrap().iter().filter(|s| s["service"] == "camera" && s["alive"] == true).collect();
        if live.len() == 1 && live[0]["instance"] != first.as_str() {
            let c = live_camera(&snap);
            if c.2 > 0.0 {
                break c;
            }
        }
    };
    println!("camera {first} (pid {pid1}) killed; {second} (pid {pid2}) publishing at {rate2:.1} Hz after {:.2}s", t0.elapsed().as_secs_f64());
    assert_ne!(first, second);
    assert_ne!(pid1, pid2);

    // Ctrl-C: launch stops its children and exits cleanly.
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(launch.pid() as i32), nix::sys::signal::Signal::SIGINT).unwrap();
    let status = launch.wait_timeout(Duration::from_secs(15)).expect("launch exits after SIGINT");
    assert!(status.success(), "launch exited with {status}");
    std::thread::sleep(Duration::from_millis(200));
    assert!(!alive(pid2), "the camera was left running");
    assert!(std::net::TcpStream::connect(ep.trim_start_matches("tcp/")).is_err(), "the router was left running");
}

#[test]
fn the_demo_runs_every_service_and_writes_its_outputs() {
    let _turn = whole_stack();
    let ep = free_endpoint();
    let video = shared().join("data/demo/zed_following.mp4");
    let dir = std::env::temp_dir().join(format!("rpf-demo-{}", std::process::id()));
    let out = Command::new(bin("rpf"))
        .args(["--log", "warn", "demo", "--video", video.to_str().unwrap(), "--router", &ep, "--robot", &robot("demo")])
        .args(["--max-frames", "30", "--interval", "1", "--out", dir.to_str().unwrap()])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "demo failed:\n{stdout}\n{stderr}");
    assert!(stdout.contains("demo: 30 frames of"), "{stdout}");
    assert!(!stdout.contains("not implemented yet"), "{stdout}");
    // One line per frame; the person in front of the camera is picked and tracked.
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(dir.join("frames.jsonl")).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 30);
    let tracking = lines.iter().filter(|l| l["state"] == "tracking" || l["state"] == "initial-training").count();
    assert!(tracking >= 15, "{tracking} of 30 frames with a target");
    // The follower answers target states with commands within its limits.
    let cmds: Vec<&serde_json::Value> = lines.iter().map(|l| &l["cmd_vel"]).filter(|c| !c.is_null()).collect();
    assert!(cmds.len() >= 15, "{} commands", cmds.len());
    assert!(cmds.iter().all(|c| c["linear_x"].as_f64().unwrap().abs() <= 0.8 && c["angular_z"].as_f64().unwrap().abs() <= 1.0));
    assert_eq!(common::video_frames(&dir.join("annotated.mp4")), 30);
    assert!(image::open(dir.join("frame.png")).is_ok() && image::open(dir.join("confidence.png")).is_ok());
    std::fs::remove_dir_all(&dir).ok();
}

/// (instance, pid) of every live service in a monitor snapshot.
fn live_services(snap: &serde_json::Value) -> std::collections::BTreeMap<String, (String, u64)> {
    snap["services"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["alive"] == true)
        .filter_map(|s| Some((s["service"].as_str()?.to_string(), (s["instance"].as_str()?.to_string(), s["stats"]["pid"].as_u64()?))))
        .collect()
}

fn rate(snap: &serde_json::Value, suffix: &str) -> f64 {
    snap["topics"].as_array().unwrap().iter().find(|t| t["key"].as_str().unwrap().ends_with(suffix)).map_or(0.0, |t| t["rate_hz"].as_f64().unwrap())
}

#[test]
fn every_service_survives_the_restart_of_any_other() {
    let _turn = whole_stack();
    let ep = free_endpoint();
    let robot = robot("restarts");
    let pets = shared().join("data/pets09_s2l1");
    let state = std::env::temp_dir().join(format!("rpf-restarts-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&state);
    let args = [
        format!("camera=--source {} --loop --fps 7", pets.display()),
        format!("reid=--state-dir {}", state.join("reid").display()),
        format!("trainer=--state-dir {}", state.join("trainer").display()),
    ];
    let mut cmd = Command::new(bin("rpf"));
    cmd.args(["--log", "warn", "launch", "--robot", &robot, "--router", &ep]).current_dir(env!("CARGO_MANIFEST_DIR")).stdout(Stdio::null());
    for a in &args {
        cmd.args(["--args", a]);
    }
    let mut launch = Guard::spawn(&mut cmd);
    wait_for_tcp(&ep, Duration::from_secs(15));
    let all = ["camera", "perception", "tracker", "reid", "trainer", "follower"];
    let t0 = std::time::Instant::now();
    let mut live = loop {
        assert!(t0.elapsed() < Duration::from_secs(90), "the pipeline did not start");
        let snap = monitor(&ep, &robot, 1.5);
        let live = live_services(&snap);
        if all.iter().all(|s| live.contains_key(*s)) && rate(&snap, "/follower/cmd_vel") > 0.0 {
            break live;
        }
    };
    let mut recovery = Vec::new();
    for victim in ["perception", "tracker", "reid", "trainer", "follower", "camera"] {
        let (old_instance, pid) = live[victim].clone();
        let killed = std::time::Instant::now();
        nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid as i32), nix::sys::signal::Signal::SIGKILL).unwrap();
        // Back: a new instance of the victim, and velocity commands flowing again.
        let snap = loop {
            assert!(killed.elapsed() < Duration::from_secs(60), "{victim} did not come back");
            let snap = monitor(&ep, &robot, 1.0);
            let now = live_services(&snap);
            if now.get(victim).is_some_and(|(i, _)| *i != old_instance) && rate(&snap, "/reid/target") > 0.0 && rate(&snap, "/follower/cmd_vel") > 0.0 {
                break snap;
            }
        };
        let now = live_services(&snap);
        for other in all.iter().filter(|s| **s != victim) {
            assert_eq!(now.get(*other), live.get(*other), "{other} did not survive the restart of {victim}");
        }
        recovery.push(format!("{victim} {:.1} s", killed.elapsed().as_secs_f64()));
        live = now;
    }
    // The router too: every service reconnects to the new one, as the same instance.
    let router_pid = String::from_utf8(Command::new("pgrep").args(["-f", &format!("router --listen {ep}")]).output().unwrap().stdout).unwrap();
    let router_pid: i32 = router_pid.lines().next().expect("the launched router").trim().parse().unwrap();
    let killed = std::time::Instant::now();
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(router_pid), nix::sys::signal::Signal::SIGKILL).unwrap();
    std::thread::sleep(Duration::from_millis(200));
    loop {
        assert!(killed.elapsed() < Duration::from_secs(60), "the pipeline did not come back after the router's restart");
        let Ok(out) = Command::new(bin("rpf"))
            .args(["--log", "error", "monitor", "--robot", &robot, "--mode", "client", "--connect", &ep, "--json", "--duration", "1", "--interval", "1"])
            .output()
        else {
            continue;
        };
        let Some(line) = String::from_utf8_lossy(&out.stdout).lines().last().map(String::from) else { continue };
        let Ok(snap) = serde_json::from_str::<serde_json::Value>(&line) else { continue };
        if rate(&snap, "/follower/cmd_vel") > 0.0 && live_services(&snap).len() == all.len() {
            assert_eq!(live_services(&snap), live, "every service survived the router's restart as the same instance");
            break;
        }
    }
    recovery.push(format!("router {:.1} s", killed.elapsed().as_secs_f64()));
    println!("SIGKILL → new instance and target states and commands flowing again (monitor windows of 1 s): {}", recovery.join(", "));
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(launch.pid() as i32), nix::sys::signal::Signal::SIGINT).unwrap();
    assert!(launch.wait_timeout(Duration::from_secs(30)).expect("launch exits after SIGINT").success());
    std::fs::remove_dir_all(&state).ok();
}
