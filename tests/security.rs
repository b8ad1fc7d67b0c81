//! deploy/'s security, on loopback: the shipped router configs with
//! certificates and users made by deploy/'s scripts. Only the follower's
//! velocity commands and the trainer's weights are delivered; a session
//! without valid credentials cannot open; a router without a certificate from
//! rpf's CA cannot join the robot–base-station link.

mod common;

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
