//! Helpers for the multi-process tests: binaries, shared data, routers on free
//! loopback ports, children that are killed when a test ends.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// A built binary of the workspace (they all land next to `rpf`).
pub fn bin(name: &str) -> PathBuf {
    let p = Path::new(env!("CARGO_BIN_EXE_rpf")).with_file_name(name);
    assert!(p.is_file(), "{} not built: run `cargo build --release --workspace --bins` first (scripts/test.sh does)", p.display());
    p
}

/// `../shared` beside the repo (or `RPF_SHARED`); the tests need its real data.
pub fn shared() -> PathBuf {
    let p = std::env::var_os("RPF_SHARED").map(PathBuf::from).unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared"));
    assert!(p.join("data").is_dir(), "shared data not found at {}: put ../shared beside the repo or set RPF_SHARED", p.display());
    p
}

/// A loopback TCP endpoint for a router (or any listener) a test starts.
///
/// Not `bind(0)` and drop: the kernel hands that port out again to the next
/// outgoing connection (zenoh sessions make many), which can take it before
/// the router binds. These ports come from below the kernel's ephemeral range
/// (`net.ipv4.ip_local_port_range`), which outgoing connections never use;
/// each is handed out once per test process, from a start that differs by
/// process, and only if nothing listens on it now.
pub fn free_endpoint() -> String {
    static NEXT: AtomicU32 = AtomicU32::new(0);
    let ephemeral_low: u32 =
        std::fs::read_to_string("/proc/sys/net/ipv4/ip_local_port_range").ok().and_then(|r| r.split_whitespace().next()?.parse().ok()).unwrap_or(32768);
    let (low, span) = (10_000, ephemeral_low.saturating_sub(10_000).max(1));
    let start = std::process::id().wrapping_mul(7919) % span;
    for _ in 0..span {
        let port = low + (start + NEXT.fetch_add(1, Ordering::Relaxed)) % span;
        if std::net::TcpListener::bind(("127.0.0.1", port as u16)).is_ok() {
            return format!("tcp/127.0.0.1:{port}");
        }
    }
    panic!("no free loopback port in {low}..{}", low + span);
}

/// A robot name no other test uses, so tests never see each other's traffic.
pub fn robot(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!("{tag}-{}-{}", std::process::id(), N.fetch_add(1, Ordering::Relaxed))
}

/// Spawns `cmd` with its stderr piped and waits for its first stderr line, which must
/// start with `ready` (rpf's tools say there when they are subscribed or serving); the
/// rest of stderr is drained, so that a later line never meets a closed pipe.
pub fn spawn_announced(cmd: &mut Command, ready: &str) -> Guard {
    use std::io::BufRead;
    let mut g = Guard::spawn(cmd.stderr(Stdio::piped()));
    let mut stderr = std::io::BufReader::new(g.0.stderr.take().unwrap());
    let mut line = String::new();
    stderr.read_line(&mut line).unwrap();
    assert!(line.starts_with(ready), "{cmd:?} said {line:?}, not {ready:?}");
    std::thread::spawn(move || std::io::copy(&mut stderr, &mut std::io::sink()));
    g
}

/// A child process killed (SIGKILL) when dropped; with its whole process group
/// when it leads one ([`Guard::spawn_group`]).
pub struct Guard(pub Child);

impl Guard {
    pub fn spawn(cmd: &mut Command) -> Guard {
        Guard(cmd.spawn().unwrap_or_else(|e| panic!("spawning {cmd:?}: {e}")))
    }
    /// A child in a process group of its own, so that everything it starts is
    /// killed with it: a test that fails while `rpf launch` or `rpf demo` runs
    /// must not leave six services behind, slowing every test after it.
    pub fn spawn_group(cmd: &mut Command) -> Guard {
        use std::os::unix::process::CommandExt;
        Guard::spawn(cmd.process_group(0))
    }
    pub fn pid(&self) -> u32 {
        self.0.id()
    }
    /// Waits for exit up to `timeout`.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(s) = self.0.try_wait().unwrap() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }
}

impl Drop for Guard {
    fn drop(&mut self) {
        let pid = nix::unistd::Pid::from_raw(self.0.id() as i32);
        if nix::unistd::getpgid(Some(pid)) == Ok(pid) {
            let _ = nix::sys::signal::killpg(pid, nix::sys::signal::Signal::SIGKILL);
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

pub fn wait_for_tcp(endpoint: &str, timeout: Duration) {
    let addr = endpoint.trim_start_matches("tcp/");
    let deadline = Instant::now() + timeout;
    while std::net::TcpStream::connect(addr).is_err() {
        assert!(Instant::now() < deadline, "nothing listens on {endpoint}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `rpf router` on a free loopback port.
pub fn router() -> (Guard, String) {
    let ep = free_endpoint();
    let g = Guard::spawn(Command::new(bin("rpf")).args(["--log", "warn", "router", "--listen", &ep]).stdout(Stdio::null()));
    wait_for_tcp(&ep, Duration::from_secs(10));
    (g, ep)
}

/// A zenoh client session of the router at `ep`.
pub async fn client(ep: &str) -> zenoh::Session {
    rpf_proto::session::ZenohArgs::client_of(ep).open().await.expect("client session")
}

/// The camera binary with the usual test arguments.
pub fn camera(ep: &str, robot: &str, extra: &[&str]) -> Command {
    let mut c = Command::new(bin("rpf-camera"));
    c.args(["--robot", robot, "--mode", "client", "--connect", ep, "--log", "warn"]).args(extra);
    c
}

/// Every part visible at the default body proportions.
pub fn full_body() -> rpf_proto::BodyParts {
    rpf_proto::BodyParts {
        visible: [true; 4],
        extents: [(0.0, 0.18), (0.18, 0.55), (0.5, 0.9), (0.85, 1.0)].map(|(top, bottom)| rpf_proto::PartExtent { top, bottom }),
    }
}

/// PETS09 S2L1 ground truth (flag 1) as tracks per 0-based frame, so reid can run without perception and tracker.
pub fn pets_gt_tracks() -> std::collections::BTreeMap<u64, Vec<rpf_proto::Track>> {
    let mut gt: std::collections::BTreeMap<u64, Vec<rpf_proto::Track>> = Default::default();
    for l in std::fs::read_to_string(shared().join("data/pets09_s2l1/gt/gt.txt")).unwrap().lines() {
        let f: Vec<f32> = l.split(',').map(|x| x.parse().unwrap()).collect();
        if f[6] == 1.0 {
            let b = rpf_proto::BBox { x: f[2], y: f[3], w: f[4], h: f[5] };
            let det = rpf_proto::PersonDetection { bbox: b, score: 1.0, parts: full_body(), ..Default::default() };
            gt.entry(f[0] as u64 - 1).or_default().push(rpf_proto::Track { id: f[1] as u64, bbox: b, age: 10, detection: det, ..Default::default() });
        }
    }
    gt
}

/// PETS09 frame `seq` (0-based) as a JPEG `Frame`.
pub fn pets_frame(seq: u64) -> rpf_proto::Frame {
    let jpeg = std::fs::read(shared().join(format!("data/pets09_s2l1/img1/{:06}.jpg", seq + 1))).unwrap();
    rpf_proto::Frame { seq, source_index: seq, source: "pets".into(), width: 768, height: 576, encoding: rpf_proto::PixelEncoding::Jpeg, data: jpeg }
}

/// Frames in a video file, counted by ffprobe.
pub fn video_frames(path: &std::path::Path) -> u64 {
    let out = Command::new("ffprobe")
        .args(["-v", "error", "-count_frames", "-select_streams", "v:0", "-show_entries", "stream=nb_read_frames", "-of", "csv=p=0"])
        .arg(path)
        .output()
        .expect("ffprobe");
    assert!(out.status.success(), "ffprobe {}: {}", path.display(), String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).trim().parse().unwrap_or_else(|e| panic!("ffprobe {}: {e}", path.display()))
}

/// `rpf ARGS` from the repo root; panics with its stderr unless it succeeds; its stdout.
pub fn rpf(args: &[&str]) -> String {
    let out = Command::new(bin("rpf")).args(["--log", "warn"]).args(args).current_dir(env!("CARGO_MANIFEST_DIR")).output().unwrap();
    assert!(out.status.success(), "rpf {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Runs `rpf` with `args`, which must fail; returns what it wrote to stderr.
pub fn rpf_fails(args: &[&str]) -> String {
    let out = Command::new(bin("rpf")).args(["--log", "warn"]).args(args).current_dir(env!("CARGO_MANIFEST_DIR")).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "rpf {args:?} succeeded: {stderr}");
    stderr
}

/// The trainer binary with its config and state directory, run from the repo root.
pub fn trainer(ep: &str, robot: &str, config: &Path, state: &Path) -> Command {
    let mut c = Command::new(bin("rpf-trainer"));
    c.args(["--robot", robot, "--connect", ep, "--log", "warn"])
        .arg("--config")
        .arg(config)
        .arg("--state-dir")
        .arg(state)
        .current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

/// What `rpf-trainer --inspect` says a restart would recover.
pub fn inspect(robot: &str, config: &std::path::Path, state: &std::path::Path) -> serde_json::Value {
    let out = Command::new(bin("rpf-trainer"))
        .args(["--robot", robot, "--log", "warn", "--inspect"])
        .arg("--config")
        .arg(config)
        .arg("--state-dir")
        .arg(state)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(out.status.success(), "rpf-trainer --inspect: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

/// The last message of `producer` a restart recovers.
pub fn recovered_chain(inspected: &serde_json::Value, producer: u64) -> u64 {
    inspected["sample_chains"].as_array().unwrap().iter().find(|c| c["producer"] == producer).map_or(0, |c| c["seq"].as_u64().unwrap())
}

/// SIGKILL to a guarded child; waits until it is gone.
pub fn sigkill(g: &mut Guard) {
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(g.pid() as i32), nix::sys::signal::Signal::SIGKILL).unwrap();
    g.wait_timeout(Duration::from_secs(5)).expect("killed");
}

// ---- deploy/'s secured configs: certificates, users, routers, logins ----

pub fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

pub fn script(name: &str, args: &[&str]) {
    let out = Command::new("bash").arg(repo().join("deploy").join(name)).args(args).output().unwrap();
    assert!(out.status.success(), "{name} {args:?}: {}", String::from_utf8_lossy(&out.stderr));
}

/// Certificates and users in a fresh directory, as deploy/'s scripts make them.
pub struct Secrets {
    pub dir: PathBuf,
}

impl Secrets {
    pub fn make(tag: &str) -> Secrets {
        let dir = std::env::temp_dir().join(format!("rpf-security-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        script("tls/make-certs.sh", &[dir.join("tls").to_str().unwrap()]);
        script("make-users.sh", &[dir.to_str().unwrap(), "camera", "perception", "tracker", "reid", "trainer", "follower", "monitor", "ros2", "base-station"]);
        Secrets { dir }
    }

    pub fn tls(&self, file: &str) -> String {
        self.dir.join("tls").join(file).display().to_string()
    }

    pub fn password(&self, user: &str) -> String {
        let env = std::fs::read_to_string(self.dir.join(format!("credentials/{user}.env"))).unwrap();
        env.lines().find_map(|l| l.strip_prefix("RPF_ZENOH_PASSWORD=")).unwrap().to_string()
    }

    /// `--zenoh-cfg` arguments pointing a shipped router config at these files.
    pub fn router_cfg(&self, own: &str) -> Vec<String> {
        let mut cfg = vec![
            format!("transport/auth/usrpwd/dictionary_file:{:?}", self.dir.join("zenoh-users.txt").display().to_string()),
            format!("transport/link/tls/root_ca_certificate:{:?}", self.tls("ca.pem")),
        ];
        for side in ["listen", "connect"] {
            cfg.push(format!("transport/link/tls/{side}_certificate:{:?}", self.tls(&format!("{own}.pem"))));
            cfg.push(format!("transport/link/tls/{side}_private_key:{:?}", self.tls(&format!("{own}.key"))));
        }
        cfg
    }
}

impl Drop for Secrets {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// `rpf router` with a shipped config and overrides, logged in as `user` where
/// it dials another router; waits for its first listen endpoint.
pub fn secure_router(config: &str, listen: &[&str], connect: &[&str], cfg: &[String], user: Option<(&str, &str)>) -> Guard {
    let mut c = Command::new(bin("rpf"));
    c.args(["--log", "warn", "router", "--zenoh-config"]).arg(repo().join("deploy/zenoh").join(config));
    if let Some((u, p)) = user {
        c.args(["--zenoh-user", u]).env("RPF_ZENOH_PASSWORD", p);
    }
    for l in listen {
        c.args(["--listen", l]);
    }
    for e in connect {
        c.args(["--connect", e]);
    }
    for k in cfg {
        c.args(["--zenoh-cfg", k]);
    }
    let g = Guard::spawn(c.stdout(Stdio::null()));
    wait_for_tcp(listen[0], Duration::from_secs(10));
    g
}

/// A client session of `ep` logged in as `user`; fails (instead of retrying) when it cannot join.
pub async fn login(ep: &str, user: Option<(&str, &str)>) -> Result<zenoh::Session, String> {
    let args = rpf_proto::session::ZenohArgs {
        cfg: vec!["connect/timeout_ms:3000".into(), "connect/exit_on_failure:true".into()],
        user: user.map(|(u, _)| u.to_string()),
        password: user.map(|(_, p)| p.to_string()),
        ..rpf_proto::session::ZenohArgs::client_of(ep)
    };
    args.open().await.map_err(|e| e.to_string())
}

/// Tests in one binary run in parallel; a heavy one (the whole stack of services,
/// a libtorch evaluation) takes this turn first so that two never share the 2
/// cores: two libtorch processes slow each other down by far more than 2×, and a
/// starved realtime path drops frames. The guard survives a panicking holder.
#[allow(dead_code)]
pub fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static TURN: std::sync::Mutex<()> = std::sync::Mutex::new(());
    TURN.lock().unwrap_or_else(|e| e.into_inner())
}

/// A router, a client session on a fresh robot name, and its `reid/target` subscriber.
pub struct Bus {
    pub _router: Guard,
    pub ep: String,
    pub robot: String,
    pub keys: rpf_proto::Keys,
    pub session: zenoh::Session,
    pub stats: std::sync::Arc<rpf_proto::stats::StatsRegistry>,
    pub targets: rpf_proto::pubsub::Subscriber<rpf_proto::TargetState>,
}

impl Bus {
    pub async fn new(tag: &str) -> Bus {
        let (router, ep) = router();
        let robot = robot(tag);
        let keys = rpf_proto::Keys::new(&robot).unwrap();
        let session = client(&ep).await;
        let stats = rpf_proto::stats::StatsRegistry::new("test", 3);
        let targets =
            rpf_proto::pubsub::Subscriber::declare(&session, &keys, rpf_proto::topics::TARGET, rpf_proto::pubsub::Delivery::All(1024), &stats).await.unwrap();
        Bus { _router: router, ep, robot, keys, session, stats, targets }
    }

    /// Closes the session before the router goes: a zenoh thread still handling the
    /// router's death while the test process exits aborts it (zenoh's statics are gone).
    pub async fn close(self) {
        let Bus { session, _router, .. } = self;
        session.close().await.unwrap();
        drop(_router);
    }
}

/// Waits until a service subscribes to `topic`, instead of a fixed settle time: every
/// rpf service declares its input subscription last, so a service seen subscribed has
/// declared everything else (its outputs; a trainer its acknowledgements and weights).
pub async fn wait_subscribed<M: rpf_proto::Message>(session: &zenoh::Session, keys: &rpf_proto::Keys, topic: rpf_proto::Topic<M>, what: &str) {
    let stats = rpf_proto::stats::StatsRegistry::new("probe", 0);
    let probe = rpf_proto::pubsub::Publisher::declare(session, keys, topic, &stats).await.unwrap();
    assert!(probe.wait_for_subscribers(Duration::from_secs(60)).await.unwrap(), "{what} never subscribed to {}", topic.key(keys));
}

/// A fresh directory under the system temp dir, named for the test, this
/// process and a count (every test file is in one process), removed when dropped, whether the test passed or panicked (set
/// `RPF_KEEP_TEST_DIRS=1` to keep them for a look).
pub struct TestDir(PathBuf);

impl TestDir {
    pub fn new(name: &str) -> TestDir {
        static N: AtomicU32 = AtomicU32::new(0);
        let p = std::env::temp_dir().join(format!("{name}-{}-{}", std::process::id(), N.fetch_add(1, Ordering::Relaxed)));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap_or_else(|e| panic!("creating {}: {e}", p.display()));
        TestDir(p)
    }
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl std::ops::Deref for TestDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for TestDir {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<std::ffi::OsStr> for TestDir {
    fn as_ref(&self) -> &std::ffi::OsStr {
        self.0.as_os_str()
    }
}

impl Drop for TestDir {
    fn drop(&mut self) {
        if std::env::var_os("RPF_KEEP_TEST_DIRS").is_none() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// `rpf eval follow` on PETS09 S2L1 following its person 9 (task 9, present from the
/// first frame), with the shared detections, the reid mode `reid`, output to `out`,
/// and `extra` arguments (`--fps`, `--max-frames`, `--mode realtime`, …): what it printed.
pub fn follow_pets09_task9(reid: &str, out: &Path, extra: &[&str]) -> String {
    let seq = shared().join("data/pets09_s2l1");
    let (gt, det) = (seq.join("gt/gt.txt"), seq.join("det/det.txt"));
    let mut args = vec!["eval", "follow", "--source", seq.to_str().unwrap(), "--labels", gt.to_str().unwrap(), "--target-id", "9", "--reid", reid];
    args.extend(["--detections", det.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    args.extend(extra);
    rpf(&args)
}

/// The robot's router as deploy/ runs it (`robot-router.json5`: access control, a TLS
/// listener for the base station), on a fresh loopback endpoint and TLS port, with
/// `secrets` made for `tag`: (secrets, router, the endpoint services log in at).
pub fn secure_robot_router(tag: &str) -> (Secrets, Guard, String) {
    let secrets = Secrets::make(tag);
    let ep = free_endpoint();
    let tls = format!("tls/localhost:{}", free_endpoint().rsplit(':').next().unwrap());
    let router = secure_router("robot-router.json5", &[&ep, &tls], &[], &secrets.router_cfg("robot"), None);
    (secrets, router, ep)
}

/// `rpf eval pets09 --reid METHODS` on the shared detections (reference preset,
/// 7 fps) with `extra` arguments (the table is printed): `summary.json` and the output directory.
#[allow(dead_code)]
pub fn pets09(methods: &str, extra: &[&str]) -> (serde_json::Value, PathBuf) {
    let det = shared().join("data/pets09_s2l1/det/det.txt");
    pets09_on(Some(&det), methods, extra)
}

/// As [`pets09`], on `detections` (`None`: rpf's own detector).
#[allow(dead_code)]
pub fn pets09_on(detections: Option<&std::path::Path>, methods: &str, extra: &[&str]) -> (serde_json::Value, PathBuf) {
    let tag = if detections.is_some() { "det" } else { "rpfdet" };
    let out = std::env::temp_dir().join(format!("rpf-pets09-{tag}-{}-{}", methods.replace(',', "-"), std::process::id()));
    let seq = shared().join("data/pets09_s2l1");
    let mut args =
        vec!["eval", "pets09", "--reid", methods, "--preset", "reference", "--fps", "7", "--sequence", seq.to_str().unwrap(), "--out", out.to_str().unwrap()];
    if let Some(d) = detections {
        args.extend(["--detections", d.to_str().unwrap()]);
    }
    args.extend(extra);
    let table = rpf(&args);
    println!("{table}");
    let summary = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    (summary, out)
}
