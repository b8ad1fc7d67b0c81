//! Services as child processes on this host (what `rpf launch` and `rpf demo`
//! run): a crashed child is restarted with exponential back-off; a child that
//! finishes (exit 0) stays finished; a child whose binary cannot be started is
//! reported unavailable. A stop signal stops every child cleanly (SIGTERM, then
//! SIGKILL after a grace period), the router last.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use tokio::process::{Child, Command};
use tokio::sync::{mpsc, watch};

#[derive(Debug, thiserror::Error)]
pub enum SupervisorError {
    #[error("the router did not come up: nothing listens on {endpoint} after {timeout:?}")]
    RouterDown { endpoint: String, timeout: Duration },
    #[error("the router child has no endpoint to wait for")]
    RouterWithoutEndpoint,
    #[error("supervising {name}: {source}")]
    Join {
        name: String,
        #[source]
        source: tokio::task::JoinError,
    },
}

/// How a supervised child ended up.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    Finished,
    Stopped,
    /// Could not be started at all (binary missing).
    Unavailable(String),
}

/// One line of what happened, for the console and for callers (the demo).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Event {
    Started { name: String, pid: u32 },
    Exited { name: String, status: String, restart_in: Option<Duration> },
    Done { name: String, outcome: Outcome },
}

impl std::fmt::Display for Event {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Event::Started { name, pid } => write!(f, "{name}: started, pid {pid}"),
            Event::Exited { name, status, restart_in: Some(d) } => write!(f, "{name}: died ({status}); restarting in {:.1}s", d.as_secs_f64()),
            Event::Exited { name, status, restart_in: None } => write!(f, "{name}: exited ({status})"),
            Event::Done { name, outcome: Outcome::Finished } => write!(f, "{name}: finished"),
            Event::Done { name, outcome: Outcome::Stopped } => write!(f, "{name}: stopped"),
            Event::Done { name, outcome: Outcome::Unavailable(why) } => write!(f, "{name}: cannot start ({why})"),
        }
    }
}

/// A child to run and keep running. The one named `router` is started first
/// and stopped last by [`run_plan`].
#[derive(Debug, Clone)]
pub struct ChildSpec {
    pub name: String,
    pub program: PathBuf,
    pub args: Vec<String>,
}

/// Restart back-off: doubles per quick crash, back to the start after a stable run.
#[derive(Debug, Clone)]
pub struct Backoff {
    initial: Duration,
    max: Duration,
    stable: Duration,
    next: Duration,
}

impl Backoff {
    pub fn new(initial: Duration, max: Duration, stable: Duration) -> Backoff {
        Backoff { initial, max, stable, next: initial }
    }

    /// The delay before restarting a child that ran for `ran`.
    pub fn after_crash(&mut self, ran: Duration) -> Duration {
        if ran >= self.stable {
            self.next = self.initial;
        }
        let delay = self.next;
        self.next = (self.next * 2).min(self.max);
        delay
    }
}

/// How long a child may take to exit after SIGTERM before it is killed.
const STOP_GRACE: Duration = Duration::from_secs(5);

/// Waits until something accepts TCP connections at a `tcp/host:port` endpoint.
pub async fn wait_for_tcp(endpoint: &str, timeout: Duration) -> Result<(), SupervisorError> {
    let addr = endpoint.strip_prefix("tcp/").unwrap_or(endpoint);
    let addr = addr.split('#').next().unwrap_or(addr);
    let deadline = Instant::now() + timeout;
    loop {
        if tokio::net::TcpStream::connect(addr).await.is_ok() {
            return Ok(());
        }
        if Instant::now() > deadline {
            return Err(SupervisorError::RouterDown { endpoint: endpoint.to_string(), timeout });
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

fn describe(status: std::process::ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("signal {s}"),
        _ => status.to_string(),
    }
}

async fn terminate(child: &mut Child, grace: Duration) {
    if let Some(pid) = child.id() {
        let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid as i32), nix::sys::signal::Signal::SIGTERM);
    }
    if tokio::time::timeout(grace, child.wait()).await.is_err() {
        let _ = child.kill().await;
    }
}

/// Resolves once `stop` is set (or its sender is gone).
async fn stopped(stop: &mut watch::Receiver<bool>) {
    let _ = stop.wait_for(|s| *s).await.map(|_| ());
}

/// Runs `spec`, restarting it on crashes until it finishes or `stop` is set.
pub async fn supervise(spec: ChildSpec, stop: watch::Receiver<bool>, events: mpsc::UnboundedSender<Event>) -> Outcome {
    supervise_with(spec, Backoff::new(Duration::from_millis(500), Duration::from_secs(10), Duration::from_secs(30)), stop, events).await
}

/// [`supervise`] with a given back-off.
pub async fn supervise_with(spec: ChildSpec, mut backoff: Backoff, mut stop: watch::Receiver<bool>, events: mpsc::UnboundedSender<Event>) -> Outcome {
    let done = |outcome: Outcome| {
        let _ = events.send(Event::Done { name: spec.name.clone(), outcome: outcome.clone() });
        outcome
    };
    loop {
        if *stop.borrow() {
            return done(Outcome::Stopped);
        }
        let mut child = match Command::new(&spec.program).args(&spec.args).kill_on_drop(true).spawn() {
            Ok(c) => c,
            Err(e) => return done(Outcome::Unavailable(format!("{}: {e}", spec.program.display()))),
        };
        let started = Instant::now();
        let _ = events.send(Event::Started { name: spec.name.clone(), pid: child.id().unwrap_or(0) });
        let status = tokio::select! {
            s = child.wait() => s,
            _ = stopped(&mut stop) => {
                terminate(&mut child, STOP_GRACE).await;
                return done(Outcome::Stopped);
            }
        };
        let status = match status {
            Ok(s) => s,
            Err(e) => return done(Outcome::Unavailable(e.to_string())),
        };
        if status.code() == Some(0) {
            return done(Outcome::Finished);
        }
        let delay = backoff.after_crash(started.elapsed());
        let _ = events.send(Event::Exited { name: spec.name.clone(), status: describe(status), restart_in: Some(delay) });
        tokio::select! {
            _ = tokio::time::sleep(delay) => {}
            _ = stopped(&mut stop) => return done(Outcome::Stopped),
        }
    }
}

/// What a launch ended with, per child.
#[derive(Debug, Default)]
pub struct Report {
    pub outcomes: Vec<(String, Outcome)>,
}

impl Report {
    pub fn missing(&self) -> Vec<&str> {
        self.outcomes.iter().filter(|(_, o)| matches!(o, Outcome::Unavailable(_))).map(|(n, _)| n.as_str()).collect()
    }
}

/// Runs the children until every one is done, `stop` is set, or the child
/// named `lead` finishes (the demo ends with its camera); then stops the
/// router, which was started first and waited for at `router_endpoint`.
pub async fn run_plan(
    children: Vec<ChildSpec>,
    router_endpoint: Option<String>,
    mut stop: watch::Receiver<bool>,
    events: mpsc::UnboundedSender<Event>,
    lead: Option<String>,
) -> Result<Report, SupervisorError> {
    let (router_stop_tx, router_stop) = watch::channel(false);
    let (all_stop_tx, all_stop) = watch::channel(false);
    let all_stop_tx = std::sync::Arc::new(all_stop_tx);
    let forward = all_stop_tx.clone();
    tokio::spawn(async move {
        stopped(&mut stop).await;
        let _ = forward.send(true);
    });
    let mut router = None;
    let mut services = Vec::new();
    for spec in children {
        if spec.name == "router" {
            let endpoint = router_endpoint.clone().ok_or(SupervisorError::RouterWithoutEndpoint)?;
            router = Some(tokio::spawn(supervise(spec, router_stop.clone(), events.clone())));
            wait_for_tcp(&endpoint, Duration::from_secs(15)).await?;
        } else {
            let name = spec.name.clone();
            let is_lead = lead.as_deref() == Some(name.as_str());
            let stop_all = all_stop_tx.clone();
            let run = supervise(spec, all_stop.clone(), events.clone());
            services.push((
                name,
                tokio::spawn(async move {
                    let outcome = run.await;
                    if is_lead && outcome == Outcome::Finished {
                        let _ = stop_all.send(true);
                    }
                    outcome
                }),
            ));
        }
    }
    let mut report = Report::default();
    for (name, handle) in services {
        let outcome = handle.await.map_err(|source| SupervisorError::Join { name: name.clone(), source })?;
        report.outcomes.push((name, outcome));
    }
    if let Some(router) = router {
        let _ = router_stop_tx.send(true);
        let outcome = router.await.map_err(|source| SupervisorError::Join { name: "router".into(), source })?;
        report.outcomes.push(("router".into(), outcome));
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sh(name: &str, script: &str) -> ChildSpec {
        ChildSpec { name: name.into(), program: "/bin/sh".into(), args: vec!["-c".into(), script.into()] }
    }

    fn drain(rx: &mut mpsc::UnboundedReceiver<Event>) -> Vec<Event> {
        std::iter::from_fn(|| rx.try_recv().ok()).collect()
    }

    #[test]
    fn backoff_doubles_and_resets_after_a_stable_run() {
        let mut b = Backoff::new(Duration::from_millis(500), Duration::from_secs(4), Duration::from_secs(30));
        let quick = Duration::from_millis(10);
        let delays: Vec<u64> = (0..6).map(|_| b.after_crash(quick).as_millis() as u64).collect();
        assert_eq!(delays, [500, 1000, 2000, 4000, 4000, 4000]);
        assert_eq!(b.after_crash(Duration::from_secs(31)), Duration::from_millis(500));
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_crashing_child_is_restarted_until_it_finishes() {
        // Fails twice (exit 3, then killed by a signal), then exits 0: a counter file says which run it is.
        let dir = std::env::temp_dir().join(format!("rpf-supervisor-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let n = dir.join("runs");
        let script = format!("echo x >> {n}; case $(wc -l < {n}) in 1) exit 3;; 2) kill -9 $$;; *) exit 0;; esac", n = n.display());
        let (tx, mut rx) = mpsc::unbounded_channel();
        let (_stop_tx, stop) = watch::channel(false);
        let quick = Backoff::new(Duration::from_millis(20), Duration::from_millis(40), Duration::from_secs(30));
        let outcome = supervise_with(sh("flaky", &script), quick, stop, tx).await;
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(outcome, Outcome::Finished);
        let events = drain(&mut rx);
        let exits: Vec<(String, Option<Duration>)> = events
            .iter()
            .filter_map(|e| match e {
                Event::Exited { status, restart_in, .. } => Some((status.clone(), *restart_in)),
                _ => None,
            })
            .collect();
        assert_eq!(exits, [("exit code 3".into(), Some(Duration::from_millis(20))), ("signal 9".into(), Some(Duration::from_millis(40)))]);
        assert_eq!(events.iter().filter(|e| matches!(e, Event::Started { .. })).count(), 3);
        assert_eq!(events.last().unwrap().to_string(), "flaky: finished");
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_missing_binary_is_unavailable_and_a_stop_ends_a_running_child() {
        let (tx, mut rx) = mpsc::unbounded_channel();
        let (stop_tx, stop) = watch::channel(false);
        let missing = ChildSpec { name: "ghost".into(), program: "/nonexistent/rpf-ghost".into(), args: vec![] };
        let outcome = supervise(missing, stop.clone(), tx.clone()).await;
        assert!(matches!(&outcome, Outcome::Unavailable(why) if why.contains("/nonexistent/rpf-ghost")), "{outcome:?}");

        // A child that ignores nothing: SIGTERM ends it well within the grace period.
        let running = tokio::spawn(supervise(sh("sleeper", "exec sleep 100"), stop, tx));
        tokio::time::sleep(Duration::from_millis(300)).await;
        let t0 = Instant::now();
        stop_tx.send(true).unwrap();
        assert_eq!(running.await.unwrap(), Outcome::Stopped);
        assert!(t0.elapsed() < STOP_GRACE, "stopped by SIGTERM, not by the grace period's kill ({:?})", t0.elapsed());
        let events = drain(&mut rx);
        assert!(events.iter().any(|e| matches!(e, Event::Started { name, .. } if name == "sleeper")));
        assert_eq!(events.last().unwrap().to_string(), "sleeper: stopped");
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn the_lead_finishing_stops_the_others() {
        let (tx, _rx) = mpsc::unbounded_channel();
        let (_stop_tx, stop) = watch::channel(false);
        let children = vec![sh("camera", "sleep 0.2"), sh("tracker", "exec sleep 100")];
        let t0 = Instant::now();
        let report = run_plan(children, None, stop, tx, Some("camera".into())).await.unwrap();
        assert!(t0.elapsed() < Duration::from_secs(5), "{:?}", t0.elapsed());
        assert_eq!(report.outcomes, [("camera".to_string(), Outcome::Finished), ("tracker".to_string(), Outcome::Stopped)]);
        assert!(report.missing().is_empty());
    }
}
