//! The follower under systemd's notification protocol, as its `Type=notify`
//! unit with `WatchdogSec=` runs it: `READY=1` once it is up, `WATCHDOG=1`
//! from its control tick while that loop runs, nothing while it is hung (so
//! systemd kills and restarts it), `STOPPING=1` on a clean stop. The socket
//! here plays systemd's part.

use std::os::unix::net::UnixDatagram;
use std::process::Command;
use std::time::{Duration, Instant};

use crate::common::*;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;

/// The next notification, or None after `wait`.
fn next(sock: &UnixDatagram, wait: Duration) -> Option<String> {
    sock.set_read_timeout(Some(wait)).unwrap();
    let mut buf = [0u8; 256];
    sock.recv(&mut buf).ok().map(|n| String::from_utf8_lossy(&buf[..n]).into_owned())
}

#[test]
fn the_follower_is_ready_pets_the_watchdog_while_its_loop_runs_and_not_while_hung() {
    let (_router, ep) = router();
    let dir = TestDir::new("rpf-watchdog");
    let path = dir.join("notify.sock");
    let sock = UnixDatagram::bind(&path).unwrap();
    // WatchdogSec=0.4 s: pets are due every 0.2 s.
    let mut follower = Guard::spawn(
        Command::new(bin("rpf-follower"))
            .args(["--robot", &robot("wd"), "--connect", &ep, "--log", "warn"])
            .env("NOTIFY_SOCKET", &path)
            .env("WATCHDOG_USEC", "400000"),
    );
    let ready = next(&sock, Duration::from_secs(30));
    assert_eq!(ready.as_deref(), Some("READY=1"), "the first notification");

    // Running: a pet at least every 0.4 s, over 2 s.
    let start = Instant::now();
    let mut pets = 0;
    while start.elapsed() < Duration::from_secs(2) {
        let n = next(&sock, Duration::from_millis(400));
        assert_eq!(n.as_deref(), Some("WATCHDOG=1"), "a pet within the watchdog's 0.4 s, after {pets}");
        pets += 1;
    }
    assert!(pets >= 6, "{pets} pets in 2 s");

    // Hung (stopped by a signal, as a deadlocked loop would be): no pet, so systemd would kill it.
    kill(Pid::from_raw(follower.pid() as i32), Signal::SIGSTOP).unwrap();
    while next(&sock, Duration::from_millis(100)).is_some() {} // what was already on its way
    assert_eq!(next(&sock, Duration::from_secs(1)), None, "a hung follower must not pet the watchdog");
    kill(Pid::from_raw(follower.pid() as i32), Signal::SIGCONT).unwrap();
    assert_eq!(next(&sock, Duration::from_secs(1)).as_deref(), Some("WATCHDOG=1"), "petting again once the loop runs");

    // A clean stop says so.
    kill(Pid::from_raw(follower.pid() as i32), Signal::SIGTERM).unwrap();
    let mut said = Vec::new();
    while let Some(n) = next(&sock, Duration::from_secs(5)) {
        let stopping = n == "STOPPING=1";
        said.push(n);
        if stopping {
            break;
        }
    }
    assert_eq!(said.last().map(String::as_str), Some("STOPPING=1"), "{said:?}");
    assert!(follower.wait_timeout(Duration::from_secs(10)).expect("the follower exits on SIGTERM").success());
    std::fs::remove_dir_all(&dir).ok();
}
