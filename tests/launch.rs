//! `rpf launch` and `rpf demo` as a user runs them: a killed service comes
//! back as a new instance, the monitor sees it, Ctrl-C stops everything.

use std::process::{Command, Stdio};
use std::time::Duration;

use crate::common::*;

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
    let mut launch = Guard::spawn_group(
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
    let dir = TestDir::new("rpf-demo");
    let out = Command::new(bin("rpf"))
        .args(["--log", "warn", "demo", "--video", video.to_str().unwrap(), "--router", &ep, "--robot", &robot("demo")])
        .args(["--max-frames", "30", "--interval", "1", "--out", dir.to_str().unwrap()])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "demo failed:\n{stdout}\n{stderr}");
    assert!(stdout.contains("demo: 30 frames of"), "{stdout}");
    assert!(!stdout.contains("could not start"), "{stdout}");
    // One line per frame; the person in front of the camera is picked and tracked.
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(dir.join("frames.jsonl")).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 30);
    let tracking = lines.iter().filter(|l| l["state"] == "tracking" || l["state"] == "initial-training").count();
    assert!(tracking >= 15, "{tracking} of 30 frames with a target");
    // The follower answers target states with commands within its limits.
    let cmds: Vec<&serde_json::Value> = lines.iter().map(|l| &l["cmd_vel"]).filter(|c| !c.is_null()).collect();
    assert!(cmds.len() >= 15, "{} commands", cmds.len());
    assert!(cmds.iter().all(|c| c["linear_x"].as_f64().unwrap().abs() <= 0.8 && c["angular_z"].as_f64().unwrap().abs() <= 1.0));
    assert_eq!(crate::common::video_frames(&dir.join("annotated.mp4")), 30);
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

/// `rpf launch` of all six services with `camera` as the camera's arguments,
/// reid's and the trainer's state under `state` (emptied first), in a process
/// group of its own; `stderr` says where the launcher's lines go.
fn launch_whole_stack(ep: &str, robot: &str, camera: &str, state: &std::path::Path, stderr: Stdio) -> Guard {
    let _ = std::fs::remove_dir_all(state);
    let args = [
        format!("camera={camera}"),
        format!("reid=--state-dir {}", state.join("reid").display()),
        format!("trainer=--state-dir {}", state.join("trainer").display()),
    ];
    let mut cmd = Command::new(bin("rpf"));
    cmd.args(["--log", "warn", "launch", "--robot", robot, "--router", ep]).current_dir(env!("CARGO_MANIFEST_DIR")).stdout(Stdio::null()).stderr(stderr);
    for a in &args {
        cmd.args(["--args", a]);
    }
    Guard::spawn_group(&mut cmd)
}

#[test]
fn every_service_survives_the_restart_of_any_other() {
    let _turn = whole_stack();
    let ep = free_endpoint();
    let robot = robot("restarts");
    let pets = shared().join("data/pets09_s2l1");
    let state = TestDir::new("rpf-restarts");
    let mut launch = launch_whole_stack(&ep, &robot, &format!("--source {} --loop --fps 7", pets.display()), &state, Stdio::inherit());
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

/// What the test saw on the wire: every samples message (producer, seq, previous)
/// and the furthest acknowledgement per producer.
#[derive(Default)]
struct SampleWire {
    messages: std::collections::BTreeMap<(u64, u64), Option<u64>>,
    acked: std::collections::BTreeMap<u64, u64>,
}

/// issue #17's goal: SIGKILL of any service at 20 random points of a demo run
/// loses no acknowledged sample. The whole stack runs under `rpf launch` on the
/// demo video (looped, at its own pace); 20 times, at a random point 0.5–3 s
/// after the last victim came back, one service is killed (each of the six at
/// least three times, seeded) and the launcher starts it again. Counted by the
/// test, from every samples message and acknowledgement on the wire and from what
/// `rpf-trainer --inspect` recovers after the run:
/// - every acknowledged message is in what a restarted trainer recovers;
/// - no message is missing from a chain: each names the one just before it
///   (a message reid's outbox dropped shows as a jump), across reid's own restarts;
/// - one chain for the whole run: a restarted reid sends on what it had not got
///   acknowledged, under the same producer and numbering;
/// - samples were taken after the last kill, so a restarted camera's frames
///   (numbered from 0 again) are not taken for duplicates.
#[tokio::test(flavor = "multi_thread")]
// The whole-stack turn is held across awaits on purpose (see `whole_stack`).
#[allow(clippy::await_holding_lock)]
async fn any_service_killed_at_20_random_points_of_a_demo_run_loses_no_acknowledged_sample() {
    use rand::seq::SliceRandom;
    use rand::{Rng, SeedableRng};
    use rpf_proto::pubsub::{Delivery, Subscriber};
    use rpf_proto::topics::{SAMPLES, SAMPLES_ACK};
    use std::io::BufRead;
    use std::sync::{Arc, Mutex};

    let _turn = whole_stack();
    let ep = free_endpoint();
    let robot = robot("kills");
    let video = shared().join("data/demo/zed_following.mp4");
    let state = TestDir::new("rpf-kills");
    let mut launch = launch_whole_stack(&ep, &robot, &format!("--source {} --loop --pace realtime", video.display()), &state, Stdio::piped());
    // The launcher's "[launch] NAME: started, pid N" lines: the live pid of each service.
    let pids: Arc<Mutex<std::collections::BTreeMap<String, u32>>> = Arc::default();
    // The launcher's last lines, for a failure to say what it saw (exits, restart delays).
    let lines: Arc<Mutex<std::collections::VecDeque<String>>> = Arc::default();
    let stderr = launch.0.stderr.take().unwrap();
    let seen = pids.clone();
    let heard = lines.clone();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stderr).lines().map_while(Result::ok) {
            let mut h = heard.lock().unwrap();
            if h.len() == 30 {
                h.pop_front();
            }
            h.push_back(line.clone());
            drop(h);
            let started = line.strip_prefix("[launch] ").and_then(|l| l.split_once(": started, pid "));
            if let Some((name, pid)) = started.and_then(|(n, p)| Some((n.to_string(), p.trim().parse::<u32>().ok()?))) {
                seen.lock().unwrap().insert(name, pid);
            }
        }
    });
    wait_for_tcp(&ep, Duration::from_secs(15));
    let session = client(&ep).await;
    let keys = rpf_proto::Keys::new(&robot).unwrap();
    let stats = rpf_proto::stats::StatsRegistry::new("test", 5);
    let samples = Subscriber::<rpf_proto::TrainingSamples>::declare(&session, &keys, SAMPLES, Delivery::All(4096), &stats).await.unwrap();
    let acks = Subscriber::<rpf_proto::SamplesAck>::declare(&session, &keys, SAMPLES_ACK, Delivery::All(4096), &stats).await.unwrap();
    let wire: Arc<Mutex<SampleWire>> = Arc::default();
    let w = wire.clone();
    tokio::spawn(async move {
        while let Ok(m) = samples.recv().await {
            w.lock().unwrap().messages.insert((m.header.producer, m.msg.seq), m.msg.previous_seq);
        }
    });
    let w = wire.clone();
    tokio::spawn(async move {
        while let Ok(a) = acks.recv().await {
            let mut w = w.lock().unwrap();
            let e = w.acked.entry(a.msg.producer).or_default();
            *e = (*e).max(a.msg.seq);
        }
    });
    let acked_total = |w: &Mutex<SampleWire>| w.lock().unwrap().acked.values().sum::<u64>();
    let t0 = std::time::Instant::now();
    while acked_total(&wire) == 0 {
        assert!(t0.elapsed() < Duration::from_secs(120), "no samples message was acknowledged: the pipeline did not start learning");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }

    let all = ["camera", "perception", "tracker", "reid", "trainer", "follower"];
    let mut rng = rand::rngs::StdRng::seed_from_u64(17);
    let mut victims: Vec<&str> = all.iter().cycle().take(18).copied().collect();
    victims.extend((0..2).map(|_| all[rng.random_range(0..all.len())]));
    victims.shuffle(&mut rng);
    let mut log = Vec::new();
    for victim in &victims {
        tokio::time::sleep(Duration::from_millis(rng.random_range(500..3000))).await;
        let pid = *pids.lock().unwrap().get(*victim).unwrap_or_else(|| panic!("the launcher never said it started {victim}"));
        nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid as i32), nix::sys::signal::Signal::SIGKILL).unwrap();
        let killed = std::time::Instant::now();
        while pids.lock().unwrap().get(*victim) == Some(&pid) {
            assert!(
                killed.elapsed() < Duration::from_secs(30),
                "{victim} was not restarted within 30 s of its kill; kills so far: {log:?}; the launcher's last lines:\n{}",
                lines.lock().unwrap().iter().cloned().collect::<Vec<_>>().join("\n")
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        log.push(format!("{victim} ({} acknowledged so far)", acked_total(&wire)));
    }
    // Learning goes on after the last kill.
    let before = acked_total(&wire);
    let t1 = std::time::Instant::now();
    while acked_total(&wire) <= before {
        assert!(t1.elapsed() < Duration::from_secs(120), "no sample was taken after the last kill: {log:?}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(launch.pid() as i32), nix::sys::signal::Signal::SIGINT).unwrap();
    assert!(launch.wait_timeout(Duration::from_secs(30)).expect("launch exits after SIGINT").success());
    tokio::time::sleep(Duration::from_millis(300)).await;

    let recovered = inspect(&robot, &repo().join("configs/rpf.toml"), &state.join("trainer"));
    let w = std::mem::take(&mut *wire.lock().unwrap());
    session.close().await.unwrap();
    let chains: std::collections::BTreeSet<u64> = w.messages.keys().map(|(p, _)| *p).collect();
    println!(
        "{} kills: {}; {} samples messages in {} chain(s), acknowledged up to {:?}, a restarted trainer recovers {}",
        victims.len(),
        log.join(", "),
        w.messages.len(),
        chains.len(),
        w.acked,
        recovered["sample_chains"]
    );
    for (producer, acked) in &w.acked {
        let chain = recovered_chain(&recovered, *producer);
        assert!(chain >= *acked, "the trainer acknowledged message {acked} of reid {producer} but a restart recovers only up to {chain}");
    }
    for ((producer, seq), previous) in w.messages.iter() {
        assert!(previous.map_or(*seq == 1, |p| p + 1 == *seq), "reid {producer}'s message {seq} follows {previous:?}: the messages in between were dropped");
    }
    // A restarted reid continues its chain (its journal), so nothing it had not
    // sent or the trainer had not acknowledged is left behind in an abandoned one.
    assert_eq!(chains.len(), 1, "every reid restart continued the same chain of samples messages");
    for producer in &chains {
        let seqs: Vec<u64> = w.messages.keys().filter(|(p, _)| p == producer).map(|(_, s)| *s).collect();
        assert_eq!(seqs.len() as u64, seqs.last().unwrap() - seqs[0] + 1, "the test saw every message of reid {producer}'s chain");
    }
    assert!(w.acked.values().sum::<u64>() >= 40, "samples were learned across the kills: {:?}", w.acked);
    std::fs::remove_dir_all(&state).ok();
}
