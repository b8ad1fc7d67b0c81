//! deploy/'s security, on loopback: the shipped router configs with
//! certificates and users made by deploy/'s scripts. Only the follower's
//! velocity commands and the trainer's weights are delivered; a session
//! without valid credentials cannot open; a router without a certificate from
//! rpf's CA cannot join the robot–base-station link.

use std::io::Read;
use std::time::Duration;

use crate::common::{free_endpoint, login, secure_robot_router, secure_router as router, Secrets, TestDir};

/// Puts `payload` on `key` from `session`.
async fn put(session: &zenoh::Session, key: &str, payload: &str) {
    session.put(key, payload.to_string()).await.unwrap();
}

/// Everything `sub` received within `wait`.
async fn received(sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>, wait: Duration) -> Vec<String> {
    let mut got = Vec::new();
    while let Ok(Ok(s)) = tokio::time::timeout(wait, sub.recv_async()).await {
        got.push(format!("{}={}", s.key_expr(), s.payload().try_to_string().unwrap()));
    }
    got
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_the_follower_commands_velocity_and_only_the_trainer_publishes_weights() {
    let (secrets, _router, ep) = secure_robot_router("acl");

    // No credentials, or a wrong password: the router does not let the session in.
    assert!(login(&ep, None).await.is_err(), "a session without credentials joined");
    assert!(login(&ep, Some(("follower", "not-the-password"))).await.is_err(), "a wrong password joined");

    let pw = |u: &str| secrets.password(u);
    let (monitor_pw, follower_pw, camera_pw, trainer_pw, reid_pw) = (pw("monitor"), pw("follower"), pw("camera"), pw("trainer"), pw("reid"));
    let watcher = login(&ep, Some(("follower", &pw("follower")))).await.expect("follower logs in");
    let sub = watcher.declare_subscriber("**").await.unwrap();
    let monitor = login(&ep, Some(("monitor", &monitor_pw))).await.expect("monitor logs in");
    let follower = login(&ep, Some(("follower", &follower_pw))).await.expect("follower logs in");
    let camera = login(&ep, Some(("camera", &camera_pw))).await.expect("camera logs in");
    let trainer = login(&ep, Some(("trainer", &trainer_pw))).await.expect("trainer logs in");
    let reid = login(&ep, Some(("reid", &reid_pw))).await.expect("reid logs in");
    tokio::time::sleep(Duration::from_millis(500)).await;

    put(&camera, "rpf/bot/follower/cmd_vel", "camera").await;
    put(&camera, "bot/cmd_vel", "camera").await;
    put(&monitor, "rpf/bot/follower/cmd_vel", "monitor").await;
    put(&reid, "rpf/bot/trainer/weights", "reid").await;
    put(&follower, "rpf/bot/trainer/weights", "follower").await;
    put(&follower, "rpf/bot/follower/cmd_vel", "follower").await;
    put(&follower, "bot/cmd_vel", "follower").await;
    put(&trainer, "rpf/bot/trainer/weights", "trainer").await;
    put(&camera, "rpf/bot/camera/frames", "camera").await;
    let mut got = received(&sub, Duration::from_secs(2)).await;
    got.sort();
    println!("delivered: {got:?}");
    assert_eq!(
        got,
        ["bot/cmd_vel=follower", "rpf/bot/camera/frames=camera", "rpf/bot/follower/cmd_vel=follower", "rpf/bot/trainer/weights=trainer"],
        "only each service's own keys are delivered"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_a_router_with_a_certificate_from_the_ca_joins_the_base_station_link() {
    let secrets = Secrets::make("tls");
    let rogue = Secrets::make("rogue");
    let robot_ep = free_endpoint();
    let link_port = free_endpoint().rsplit(':').next().unwrap().to_string();
    let link = format!("tls/localhost:{link_port}");
    let _robot = router("robot-router.json5", &[&robot_ep, &link], &[], &secrets.router_cfg("robot"), None);
    let monitor_pw = secrets.password("monitor");
    let monitor = login(&robot_ep, Some(("monitor", &monitor_pw))).await.expect("monitor logs in");
    let sub = monitor.declare_subscriber("rpf/bot/trainer/**").await.unwrap();

    // Three base stations dial the robot with the base-station password: one
    // with rpf's certificate, one with a certificate from another CA, one over
    // plain TCP to the TLS port.
    let link_pw = secrets.password("base-station");
    let stations = [("good", &secrets, link.clone()), ("rogue", &rogue, link.clone()), ("plain", &secrets, format!("tcp/127.0.0.1:{link_port}"))];
    let mut routers = Vec::new();
    let mut trainers = Vec::new();
    for (name, s, connect) in &stations {
        let ep = free_endpoint();
        routers.push(router("base-station-router.json5", &[&ep], &[connect], &s.router_cfg("base-station"), Some(("base-station", &link_pw))));
        let pw = s.password("trainer");
        trainers.push((name.to_string(), login(&ep, Some(("trainer", &pw))).await.expect("trainer logs in to its base station")));
    }
    tokio::time::sleep(Duration::from_secs(3)).await;
    for (name, t) in &trainers {
        put(t, "rpf/bot/trainer/weights", name).await;
    }
    let got = received(&sub, Duration::from_secs(2)).await;
    println!("delivered on the robot: {got:?}");
    assert_eq!(got, ["rpf/bot/trainer/weights=good"], "only the base station with rpf's certificate is linked");
}

/// The keys the follower publishes its ROS 2 command on, from the shipped config: the bridge's, and rmw_zenoh's for
/// both messages, with and without a per-robot namespace.
fn ros2_keys(robot: &str) -> (Vec<String>, Vec<String>) {
    use rpf_follower::ros2::{RmwEndpoint, Ros2Transport};
    use rpf_follower::twist::Ros2Message;
    let shipped: rpf_follower::FollowerConfig =
        rpf_runtime::load_section(Some(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/rpf.toml"))), "follower").unwrap();
    let mut keys = vec![shipped.ros2.bridge_key.replace("{robot}", robot)];
    let mut tokens = Vec::new();
    for message in [Ros2Message::Twist, Ros2Message::TwistStamped] {
        for namespace in ["/", "/{robot}"] {
            let c = rpf_follower::ros2::Ros2Config { transport: Ros2Transport::RmwZenoh, message, namespace: namespace.into(), ..shipped.ros2.clone() };
            let e = RmwEndpoint::new(&c, robot).unwrap();
            keys.push(e.key_expr());
            tokens.extend([e.node_token("0123456789abcdef"), e.publisher_token("0123456789abcdef")]);
        }
    }
    (keys, tokens)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_the_follower_publishes_the_ros2_command_and_joins_the_ros2_graph() {
    let (secrets, _router, ep) = secure_robot_router("ros2");
    let pw = |u: &str| secrets.password(u);
    let (follower_pw, camera_pw, monitor_pw, ros2_pw) = (pw("follower"), pw("camera"), pw("monitor"), pw("ros2"));
    // The robot's ROS 2 side: its own router (rmw_zenohd) or zenoh-bridge-ros2dds, logged in as ros2.
    let watcher = login(&ep, Some(("ros2", &ros2_pw))).await.expect("the ROS 2 side logs in");
    let (keys, tokens) = ros2_keys("bot");
    let mut subs = Vec::new();
    for k in &keys {
        subs.push(watcher.declare_subscriber(k.clone()).await.unwrap());
    }
    let graph = watcher.liveliness().declare_subscriber("@ros2_lv/**").await.unwrap();
    let follower = login(&ep, Some(("follower", &follower_pw))).await.expect("follower logs in");
    let camera = login(&ep, Some(("camera", &camera_pw))).await.expect("camera logs in");
    let monitor = login(&ep, Some(("monitor", &monitor_pw))).await.expect("monitor logs in");
    // A second ROS 2 session (the watcher's own puts would reach its subscribers inside the session, router or not).
    let ros2 = login(&ep, Some(("ros2", &ros2_pw))).await.expect("the ROS 2 side logs in");
    tokio::time::sleep(Duration::from_millis(500)).await;

    let mut held = Vec::new();
    for (who, s) in [("follower", &follower), ("camera", &camera), ("monitor", &monitor), ("ros2", &ros2)] {
        for k in &keys {
            put(s, k, who).await;
        }
        for t in &tokens {
            // The same entity from each login: a token key names the session's zid, so make them distinct.
            held.push(s.liveliness().declare_token(t.replace("0123456789abcdef", &format!("{who}0123456789"))).await.unwrap());
        }
    }
    let mut got = Vec::new();
    for sub in &subs {
        got.extend(received(sub, Duration::from_millis(700)).await);
    }
    got.sort();
    let mut want: Vec<String> = keys.iter().map(|k| format!("{k}=follower")).collect();
    want.sort();
    println!("delivered: {got:?}");
    assert_eq!(got, want, "the ROS 2 command on every key the follower may publish, from the follower only");
    let mut seen = std::collections::BTreeSet::new();
    while let Ok(Ok(s)) = tokio::time::timeout(Duration::from_millis(700), graph.recv_async()).await {
        seen.insert(s.key_expr().as_str().split('/').nth(2).unwrap().trim_end_matches("0123456789").to_string());
    }
    assert_eq!(seen.into_iter().collect::<Vec<_>>(), ["follower"], "only the follower appears in the ROS 2 graph");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_the_trainer_answers_for_the_weights_and_only_a_service_is_alive_as_itself() {
    let (secrets, _router, ep) = secure_robot_router("serve");
    let pw = |u: &str| secrets.password(u);
    let (trainer_pw, monitor_pw, camera_pw, reid_pw) = (pw("trainer"), pw("monitor"), pw("camera"), pw("reid"));
    let trainer = login(&ep, Some(("trainer", &trainer_pw))).await.expect("trainer logs in");
    let monitor = login(&ep, Some(("monitor", &monitor_pw))).await.expect("monitor logs in");
    let camera = login(&ep, Some(("camera", &camera_pw))).await.expect("camera logs in");
    let reid = login(&ep, Some(("reid", &reid_pw))).await.expect("reid logs in");
    let weights = "rpf/bot/trainer/weights";

    // The latched weights are served by a queryable: the trainer's, and two forgers'.
    let mut queryables = Vec::new();
    let mut tokens = Vec::new();
    for (who, s) in [("trainer", &trainer), ("monitor", &monitor), ("camera", &camera)] {
        let q = s.declare_queryable(weights).await.unwrap();
        tokens.push(s.liveliness().declare_token(format!("rpf/bot/alive/trainer/{who}")).await.unwrap());
        let who = who.to_string();
        queryables.push(tokio::spawn(async move {
            while let Ok(query) = q.recv_async().await {
                let _ = query.reply(query.key_expr().clone(), who.clone()).await;
            }
        }));
    }
    tokio::time::sleep(Duration::from_millis(700)).await;

    let mut answers = Vec::new();
    // Every queryable is asked (reid's own query takes the best match, which a forger could be).
    let replies = reid.get(weights).target(zenoh::query::QueryTarget::All).timeout(Duration::from_secs(3)).await.unwrap();
    while let Ok(r) = replies.recv_async().await {
        if let Ok(s) = r.result() {
            answers.push(s.payload().try_to_string().unwrap().to_string());
        }
    }
    answers.sort();
    assert_eq!(answers, ["trainer"], "reid hears the trainer's weights only");
    let mut alive = Vec::new();
    let tokens_seen = reid.liveliness().get("rpf/bot/alive/**").timeout(Duration::from_secs(3)).await.unwrap();
    while let Ok(r) = tokens_seen.recv_async().await {
        if let Ok(s) = r.result() {
            alive.push(s.key_expr().to_string());
        }
    }
    assert_eq!(alive, ["rpf/bot/alive/trainer/trainer"], "only the trainer is alive as the trainer");
    for q in queryables {
        q.abort();
    }
}

#[test]
fn no_password_appears_in_any_log_at_any_level() {
    // zenoh's session logs its whole config at debug; a password from the environment
    // or from a zenoh config file must not reach the log, at trace either.
    let dir = TestDir::new("rpf-log-secrets");
    let ep = free_endpoint(); // nobody listens: the session logs its config and retries
    let config = dir.join("client.json5");
    std::fs::write(
        &config,
        format!(r#"{{ mode: "client", connect: {{ endpoints: ["{ep}"] }}, scouting: {{ multicast: {{ enabled: false }} }}, transport: {{ auth: {{ usrpwd: {{ user: "alice", password: "FilePw4711" }} }} }} }}"#),
    )
    .unwrap();
    let runs: [(&str, Vec<String>); 3] = [
        (
            "rpf",
            vec![
                "--log".into(),
                "trace".into(),
                "monitor".into(),
                "--zenoh-user".into(),
                "alice".into(),
                "--connect".into(),
                ep.clone(),
                "--duration".into(),
                "1".into(),
            ],
        ),
        ("rpf", vec!["--log".into(), "trace".into(), "monitor".into(), "--zenoh-config".into(), config.display().to_string(), "--duration".into(), "1".into()]),
        ("rpf-follower", vec!["--log".into(), "trace".into(), "--zenoh-user".into(), "alice".into(), "--connect".into(), ep.clone()]),
    ];
    for (binary, args) in runs {
        let mut child = crate::common::Guard::spawn(
            std::process::Command::new(crate::common::bin(binary))
                .args(&args)
                .env("RPF_ZENOH_PASSWORD", "EnvPw0815")
                .stdout(std::process::Stdio::piped())
                .stderr(std::process::Stdio::piped()),
        );
        // Drained while it runs: a trace log fills a pipe's buffer within the second.
        let drain = |pipe: Box<dyn Read + Send>| {
            std::thread::spawn(move || {
                let mut text = String::new();
                let mut pipe = pipe;
                let _ = pipe.read_to_string(&mut text);
                text
            })
        };
        let out = drain(Box::new(child.0.stdout.take().unwrap()));
        let err = drain(Box::new(child.0.stderr.take().unwrap()));
        if child.wait_timeout(Duration::from_secs(3)).is_none() {
            nix::sys::signal::kill(nix::unistd::Pid::from_raw(child.pid() as i32), nix::sys::signal::Signal::SIGTERM).unwrap();
            child.wait_timeout(Duration::from_secs(10)).expect("ends on SIGTERM");
        }
        let log = out.join().unwrap() + &err.join().unwrap();
        // Logging at debug and below did happen (before the fix, zenoh's session logged
        // its config with the password at debug within the first millisecond).
        assert!(log.contains(" DEBUG ") && log.contains("zenoh"), "{binary} {args:?} logged nothing at debug:\n{log}");
        for secret in ["EnvPw0815", "FilePw4711"] {
            assert!(
                !log.contains(secret),
                "{binary} {args:?} logged the password {secret}:\n{}",
                log.lines().filter(|l| l.contains(secret)).collect::<Vec<_>>().join("\n")
            );
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// Weights reach reid only with the trainer's signature (issue #17). On the
/// shipped robot router (logins, access control), reid checks weights against
/// the public half of a key made by deploy/make-weights-key.sh. The trainer's
/// login, which the access control lets publish weights, sends unsigned
/// weights, weights signed by another key, and signed weights altered after
/// signing, each at version u64::MAX (which, applied, would lock out every
/// real update); the monitor login tries to publish and to answer reid's
/// weights query. reid applies none of it, says why for each, and then
/// applies the genuine version 2.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reid_applies_only_weights_signed_by_the_trainers_key() {
    use rpf_proto::pubsub::{Delivery, Publisher, Subscriber};
    use rpf_proto::topics::{FRAMES, TARGET, TRACKS, WEIGHTS};
    use rpf_proto::weights_signature::WeightsSigner;
    use rpf_proto::{Keys, Qos, Tracks};

    let (secrets, _router, ep) = secure_robot_router("signed");
    let pw = |u: &str| secrets.password(u);
    let dir = &secrets.dir;
    crate::common::script("make-weights-key.sh", &[dir.join("trainer-key").to_str().unwrap()]);
    crate::common::script("make-weights-key.sh", &[dir.join("forger-key").to_str().unwrap()]);
    let config = dir.join("rpf.toml");
    std::fs::write(&config, format!("[reid]\nweights_verify_key = {:?}\nsnapshot_interval_ms = 0\n", dir.join("trainer-key/weights-verify.pem"))).unwrap();

    let gt = crate::common::pets_gt_tracks();
    let target = gt[&0][0].id;
    let log = dir.join("reid.log");
    let _reid = crate::common::Guard::spawn(
        std::process::Command::new(crate::common::bin("rpf-reid"))
            .args(["--robot", "bot", "--connect", &ep, "--log", "warn", "--zenoh-user", "reid", "--target-id", &target.to_string()])
            .arg("--config")
            .arg(&config)
            .arg("--state-dir")
            .arg(dir.join("reid-state"))
            .env("RPF_ZENOH_PASSWORD", pw("reid"))
            .stderr(std::fs::File::create(&log).unwrap())
            .current_dir(env!("CARGO_MANIFEST_DIR")),
    );
    let keys = Keys::new("bot").unwrap();
    let stats = rpf_proto::stats::StatsRegistry::new("test", 3);
    let (camera, tracker, trainer, monitor) = (
        login(&ep, Some(("camera", &pw("camera")))).await.unwrap(),
        login(&ep, Some(("tracker", &pw("tracker")))).await.unwrap(),
        login(&ep, Some(("trainer", &pw("trainer")))).await.unwrap(),
        login(&ep, Some(("monitor", &pw("monitor")))).await.unwrap(),
    );
    let frames = Publisher::declare_with_qos(&camera, &keys, FRAMES, Qos::Reliable, &stats).await.unwrap();
    let tracks = Publisher::declare_with_qos(&tracker, &keys, TRACKS, Qos::Reliable, &stats).await.unwrap();
    let weights = Publisher::declare(&trainer, &keys, WEIGHTS, &stats).await.unwrap();
    let targets = Subscriber::declare(&monitor, &keys, TARGET, Delivery::All(256), &stats).await.unwrap();
    // Reid subscribes to tracks last: subscribed means ready.
    assert!(tracks.wait_for_subscribers(Duration::from_secs(60)).await.unwrap(), "reid never subscribed");

    // Real tensors from an in-process copy of the model, so that any of them, applied, would change reid's extractor.
    let model_config = rpf_reid::ReidConfig {
        weights: crate::common::shared().join("models/osnet_x0_25_market1501.safetensors").display().to_string(),
        engine: rpf_reid::Engine::Libtorch,
        ..Default::default()
    };
    let model = rpf_reid::target_reid::TargetReid::new(&model_config, rpf_reid::target_selection::InitialTarget::TrackId(0), tch::Device::Cpu).unwrap();
    let trainer_key = WeightsSigner::from_pem_file(&dir.join("trainer-key/weights-signing.pem")).unwrap();
    let forger_key = WeightsSigner::from_pem_file(&dir.join("forger-key/weights-signing.pem")).unwrap();
    let unsigned = model.export_weights("conv5", u64::MAX);
    let mut other_key = model.export_weights("conv5", u64::MAX);
    forger_key.sign(&mut other_key);
    let mut altered = model.export_weights("conv5", u64::MAX - 1);
    trainer_key.sign(&mut altered);
    altered.tensors[0].data[0] ^= 0x40;
    altered.checksum = altered.compute_checksum(); // well-formed; only the signature tells
    let mut genuine = model.export_weights("conv5", 2);
    trainer_key.sign(&mut genuine);

    // The monitor's tricks: a put on the weights key and an answer to the weights query.
    let forged_reply = monitor.declare_queryable("rpf/bot/trainer/weights").await;
    let _monitor_put = monitor.put("rpf/bot/trainer/weights", rpf_proto::encode(&unsigned, 7, 7, rpf_proto::now_ns()).unwrap()).await;

    let n = 40u64;
    let mut versions = std::collections::BTreeMap::new();
    for seq in 0..n {
        match seq {
            5 => weights.put(&unsigned, rpf_proto::now_ns()).await.unwrap(),
            10 => weights.put(&other_key, rpf_proto::now_ns()).await.unwrap(),
            15 => weights.put(&altered, rpf_proto::now_ns()).await.unwrap(),
            25 => weights.put(&genuine, rpf_proto::now_ns()).await.unwrap(),
            _ => 0,
        };
        frames.put_with_seq(&crate::common::pets_frame(seq), seq, rpf_proto::now_ns()).await.unwrap();
        let t = Tracks { frame_seq: seq, image_width: 768, image_height: 576, tracks: gt.get(&seq).cloned().unwrap_or_default() };
        tracks.put_with_seq(&t, seq, rpf_proto::now_ns()).await.unwrap();
        let until = std::time::Instant::now() + Duration::from_millis(200);
        while let Some(r) = targets.recv_timeout(until.saturating_duration_since(std::time::Instant::now())).await.unwrap() {
            versions.insert(r.msg.frame_seq, r.msg.weights_version);
        }
    }
    while let Some(r) = targets.recv_timeout(Duration::from_secs(5)).await.unwrap() {
        versions.insert(r.msg.frame_seq, r.msg.weights_version);
        if r.msg.frame_seq == n - 1 {
            break;
        }
    }
    drop(forged_reply);
    println!("weights version per frame: {versions:?}");
    assert!(versions.len() as u64 >= n - 2, "reid answered {} of {n} frames", versions.len());
    assert!(versions.values().all(|v| *v == 0 || *v == 2), "only the genuine weights are ever in use: {versions:?}");
    assert!(versions.range(..25).all(|(_, v)| *v == 0), "nothing before the genuine weights: {versions:?}");
    assert_eq!(versions.get(&(n - 1)), Some(&2), "the trainer's signed version 2 is in use at the end: {versions:?}");
    let log = std::fs::read_to_string(&log).unwrap();
    for why in ["are not signed", "are signed by key", "does not match their contents"] {
        assert!(log.contains(why), "reid's log says why it refused each forgery (\"{why}\"):\n{log}");
    }
}
