//! systemd's notification protocol (`sd_notify(3)`), without libsystemd: one
//! datagram per state change to the socket systemd names in `NOTIFY_SOCKET`.
//!
//! - `READY=1` once a service is up (units with `Type=notify`);
//! - `WATCHDOG=1` from the loop whose liveness matters, at half of
//!   `WatchdogSec=` (`WATCHDOG_USEC`): a loop that hangs stops petting, and
//!   systemd kills and restarts the service;
//! - `STOPPING=1` on a clean shutdown.
//!
//! Outside systemd (`NOTIFY_SOCKET` unset) every call does nothing.

use std::os::unix::net::UnixDatagram;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// The notification socket of this process, when systemd gave one.
pub struct Notifier {
    socket: UnixDatagram,
    target: Target,
    watchdog: Option<Duration>,
    last_pet: Option<Instant>,
}

enum Target {
    Path(PathBuf),
    /// A Linux abstract socket (`NOTIFY_SOCKET=@name`).
    Abstract(Vec<u8>),
}

impl Notifier {
    /// From `NOTIFY_SOCKET`, `WATCHDOG_USEC` and `WATCHDOG_PID` (a watchdog meant for
    /// another process, e.g. the one that forked us, is not ours).
    pub fn from_env() -> Option<Notifier> {
        let addr = std::env::var_os("NOTIFY_SOCKET")?;
        let bytes = std::os::unix::ffi::OsStrExt::as_bytes(addr.as_os_str()).to_vec();
        let target = match bytes.strip_prefix(b"@") {
            Some(name) => Target::Abstract(name.to_vec()),
            None => Target::Path(PathBuf::from(addr)),
        };
        let ours = std::env::var("WATCHDOG_PID").ok().and_then(|p| p.parse::<u32>().ok()).is_none_or(|p| p == std::process::id());
        let watchdog = std::env::var("WATCHDOG_USEC").ok().and_then(|u| u.parse::<u64>().ok()).filter(|u| *u > 0 && ours).map(Duration::from_micros);
        let socket = match UnixDatagram::unbound() {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!(error = %e, "NOTIFY_SOCKET is set but no datagram socket could be made: systemd is not told");
                return None;
            }
        };
        Some(Notifier { socket, target, watchdog, last_pet: None })
    }

    fn send(&self, state: &str) {
        let sent = match &self.target {
            Target::Path(p) => self.socket.send_to(state.as_bytes(), p),
            Target::Abstract(name) => {
                use std::os::linux::net::SocketAddrExt;
                std::os::unix::net::SocketAddr::from_abstract_name(name).and_then(|a| self.socket.send_to_addr(state.as_bytes(), &a))
            }
        };
        if let Err(e) = sent {
            tracing::warn!(error = %e, state, "could not notify systemd");
        }
    }

    /// The service is up.
    pub fn ready(&self) {
        self.send("READY=1");
    }

    /// The service is shutting down on purpose.
    pub fn stopping(&self) {
        self.send("STOPPING=1");
    }

    /// The watchdog's interval (`WatchdogSec=`), if one is armed for this process.
    pub fn watchdog(&self) -> Option<Duration> {
        self.watchdog
    }

    /// Called from the loop that must stay alive; sends `WATCHDOG=1` at half the
    /// watchdog's interval (more often is wasted, less risks a restart).
    pub fn pet(&mut self) {
        let Some(interval) = self.watchdog else { return };
        if self.last_pet.is_none_or(|t| t.elapsed() >= interval / 2) {
            self.send("WATCHDOG=1");
            self.last_pet = Some(Instant::now());
        }
    }
}
