//! deploy/'s security, on loopback: the shipped router configs with
//! certificates and users made by deploy/'s scripts. Only the follower's
//! velocity commands and the trainer's weights are delivered; a session
//! without valid credentials cannot open; a router without a certificate from
//! rpf's CA cannot join the robot–base-station link.

mod common;

use std::io::Read;
use std::time::Duration;

use common::{free_endpoint, login, secure_router as router, Secrets};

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
    let secrets = Secrets::make("acl");
    let ep = free_endpoint();
    let tls = format!("tls/localhost:{}", free_endpoint().rsplit(':').next().unwrap());
    let _router = router("robot-router.json5", &[&ep, &tls], &[], &secrets.router_cfg("robot"), None);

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
    let secrets = Secrets::make("ros2");
    let ep = free_endpoint();
    let tls = format!("tls/localhost:{}", free_endpoint().rsplit(':').next().unwrap());
    let _router = router("robot-router.json5", &[&ep, &tls], &[], &secrets.router_cfg("robot"), None);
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
    let secrets = Secrets::make("serve");
    let ep = free_endpoint();
    let tls = format!("tls/localhost:{}", free_endpoint().rsplit(':').next().unwrap());
    let _router = router("robot-router.json5", &[&ep, &tls], &[], &secrets.router_cfg("robot"), None);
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
    let dir = std::env::temp_dir().join(format!("rpf-log-secrets-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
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
        let mut child = common::Guard::spawn(
            std::process::Command::new(common::bin(binary))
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
