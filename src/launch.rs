//! `rpf launch`: a zenoh router and a set of services as child processes on
//! this host. A crashed child is restarted with exponential back-off; a child
//! that finishes (exit 0) stays finished; a service whose binary cannot be
//! started is reported missing. Ctrl-C / SIGTERM stops every child cleanly.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context;
use tokio::process::{Child, Command};
use tokio::sync::{mpsc, watch};

use rpf_proto::topics::SERVICES;

#[derive(Debug, Clone, clap::Args)]
pub struct LaunchArgs {
    /// Services to start, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = SERVICES.map(String::from))]
    pub services: Vec<String>,
    /// Robot name (the `<robot>` chunk of every key).
    #[arg(long, default_value = "robot")]
    pub robot: String,
    /// Service config file handed to every service.
    #[arg(long, default_value = "configs/rpf.toml")]
    pub config: PathBuf,
    /// Endpoint of this host's router: the router listens on it, services connect to it.
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    pub router: String,
    /// Use a router that is already running instead of starting one.
    #[arg(long)]
    pub no_router: bool,
    /// Extra arguments for one service, e.g. `--args camera="--source video.mp4 --loop"`.
    #[arg(long = "args", value_name = "SERVICE=ARGS")]
    pub extra: Vec<String>,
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
#[derive(Debug, Clone)]
pub enum Event {
    Started { name: String, pid: u32 },
    Exited { name: String, status: String, restart_in: Option<Duration> },
    Done { name: String, outcome: Outcome },
}

/// A child to run and keep running.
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

/// The `rpf-<service>` binaries live next to `rpf`.
pub fn service_binary(service: &str) -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot find the rpf executable")?;
    Ok(exe.with_file_name(format!("rpf-{service}")))
}

/// Waits until something accepts TCP connections at a `tcp/host:port` endpoint.
pub async fn wait_for_tcp(endpoint: &str, timeout: Duration) -> anyhow::Result<()> {
    let addr = endpoint.strip_prefix("tcp/").unwrap_or(endpoint);
    let addr = addr.split('#').next().unwrap_or(addr);
    let deadline = Instant::now() + timeout;
    loop {
        if tokio::net::TcpStream::connect(addr).await.is_ok() {
            return Ok(());
        }
        if Instant::now() > deadline {
            anyhow::bail!("nothing listens on {endpoint} after {timeout:?}");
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
pub async fn supervise(spec: ChildSpec, mut stop: watch::Receiver<bool>, events: mpsc::UnboundedSender<Event>) -> Outcome {
    let mut backoff = Backoff::new(Duration::from_millis(500), Duration::from_secs(10), Duration::from_secs(30));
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
                terminate(&mut child, Duration::from_secs(5)).await;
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

/// Extra arguments per service from `SERVICE=ARGS` strings.
pub fn parse_extra(extra: &[String]) -> anyhow::Result<Vec<(String, Vec<String>)>> {
    extra
        .iter()
        .map(|e| {
            let (service, args) = e.split_once('=').with_context(|| format!("--args {e:?}: expected SERVICE=ARGS"))?;
            let args = shlex::split(args).with_context(|| format!("--args {e:?}: unbalanced quotes"))?;
            Ok((service.to_string(), args))
        })
        .collect()
}

/// The children a launch runs, router first.
pub fn plan(args: &LaunchArgs, log: &str) -> anyhow::Result<Vec<ChildSpec>> {
    let extra = parse_extra(&args.extra)?;
    for (service, _) in &extra {
        anyhow::ensure!(args.services.contains(service), "--args for {service}, which is not launched");
    }
    let mut children = Vec::new();
    if !args.no_router {
        children.push(ChildSpec {
            name: "router".into(),
            program: std::env::current_exe()?,
            args: vec!["--log".into(), log.into(), "router".into(), "--listen".into(), args.router.clone()],
        });
    }
    for service in &args.services {
        anyhow::ensure!(SERVICES.contains(&service.as_str()), "unknown service {service:?} (known: {SERVICES:?})");
        let mut a =
            vec!["--robot".into(), args.robot.clone(), "--mode".into(), "client".into(), "--connect".into(), args.router.clone(), "--log".into(), log.into()];
        if args.config.as_os_str() != "" {
            a.extend(["--config".into(), args.config.display().to_string()]);
        }
        for (_, more) in extra.iter().filter(|(s, _)| s == service) {
            a.extend(more.iter().cloned());
        }
        children.push(ChildSpec { name: service.clone(), program: service_binary(service)?, args: a });
    }
    Ok(children)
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

/// Runs the plan until every service is done, `stop` is set, or the service
/// named `lead` finishes (the demo ends with its camera); then stops the router.
pub async fn run_plan(
    children: Vec<ChildSpec>,
    router_endpoint: Option<String>,
    mut stop: watch::Receiver<bool>,
    events: mpsc::UnboundedSender<Event>,
    lead: Option<String>,
) -> anyhow::Result<Report> {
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
            let endpoint = router_endpoint.clone().context("router without endpoint")?;
            router = Some(tokio::spawn(supervise(spec, router_stop.clone(), events.clone())));
            wait_for_tcp(&endpoint, Duration::from_secs(15)).await.context("the router did not come up")?;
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
        report.outcomes.push((name, handle.await?));
    }
    if let Some(router) = router {
        let _ = router_stop_tx.send(true);
        report.outcomes.push(("router".into(), router.await?));
    }
    Ok(report)
}

/// Prints events as they come.
pub fn print_events(mut events: mpsc::UnboundedReceiver<Event>) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        while let Some(e) = events.recv().await {
            match e {
                Event::Started { name, pid } => eprintln!("[launch] {name}: started, pid {pid}"),
                Event::Exited { name, status, restart_in } => match restart_in {
                    Some(d) => eprintln!("[launch] {name}: died ({status}); restarting in {:.1}s", d.as_secs_f64()),
                    None => eprintln!("[launch] {name}: exited ({status})"),
                },
                Event::Done { name, outcome } => match outcome {
                    Outcome::Finished => eprintln!("[launch] {name}: finished"),
                    Outcome::Stopped => eprintln!("[launch] {name}: stopped"),
                    Outcome::Unavailable(why) => eprintln!("[launch] {name}: cannot start ({why})"),
                },
            }
        }
    })
}

/// A stop signal set by SIGINT/SIGTERM.
pub fn stop_on_signal() -> watch::Receiver<bool> {
    let (tx, rx) = watch::channel(false);
    let mut shutdown = rpf_runtime::Shutdown::install();
    tokio::spawn(async move {
        shutdown.wait().await;
        let _ = tx.send(true);
    });
    rx
}

pub fn check_config(path: &Path) -> anyhow::Result<()> {
    if path.as_os_str() != "" && !path.is_file() {
        anyhow::bail!("service config {} not found (run from the repo root, or pass --config)", path.display());
    }
    Ok(())
}

pub async fn run_cli(args: LaunchArgs, log: &str) -> anyhow::Result<ExitCode> {
    check_config(&args.config)?;
    let children = plan(&args, log)?;
    let (tx, rx) = mpsc::unbounded_channel();
    let printer = print_events(rx);
    let endpoint = (!args.no_router).then(|| args.router.clone());
    let report = run_plan(children, endpoint, stop_on_signal(), tx, None).await?;
    let _ = printer.await;
    let missing = report.missing();
    if !missing.is_empty() {
        eprintln!("[launch] not running: {}", missing.join(", "));
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_and_resets_after_a_stable_run() {
        let mut b = Backoff::new(Duration::from_millis(500), Duration::from_secs(4), Duration::from_secs(30));
        let quick = Duration::from_millis(10);
        let delays: Vec<u64> = (0..6).map(|_| b.after_crash(quick).as_millis() as u64).collect();
        assert_eq!(delays, [500, 1000, 2000, 4000, 4000, 4000]);
        assert_eq!(b.after_crash(Duration::from_secs(31)), Duration::from_millis(500));
    }

    #[test]
    fn extra_args_split_like_a_shell() {
        let e = parse_extra(&["camera=--source 'my video.mp4' --loop".into()]).unwrap();
        assert_eq!(e, vec![("camera".to_string(), vec!["--source".into(), "my video.mp4".into(), "--loop".into()])]);
        assert!(parse_extra(&["camera".into()]).is_err());
    }
}
