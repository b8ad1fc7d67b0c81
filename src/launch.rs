//! `rpf launch`: a zenoh router and a set of services as child processes on
//! this host, supervised by [`rpf_supervisor`] (restarts with back-off, clean
//! stop). This module makes the plan from the command line; Ctrl-C / SIGTERM
//! stops every child cleanly.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use tokio::sync::{mpsc, watch};

use rpf_proto::topics::SERVICES;
pub use rpf_supervisor::{run_plan, wait_for_tcp, ChildSpec, Event};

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

/// The `rpf-<service>` binaries live next to `rpf`.
pub fn service_binary(service: &str) -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot find the rpf executable")?;
    Ok(exe.with_file_name(format!("rpf-{service}")))
}

/// Fails, naming the path looked at, unless every service's binary is there.
pub fn ensure_binaries<'a>(services: impl IntoIterator<Item = &'a str>) -> anyhow::Result<()> {
    for service in services {
        let path = service_binary(service)?;
        anyhow::ensure!(
            path.is_file(),
            "the {service} service's binary is not at {} (services are looked for next to the rpf binary; build them with `cargo build --release --workspace --bins`)",
            path.display()
        );
    }
    Ok(())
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

/// Prints events as they come.
pub fn print_events(mut events: mpsc::UnboundedReceiver<Event>) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        while let Some(e) = events.recv().await {
            eprintln!("[launch] {e}");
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
    fn extra_args_split_like_a_shell() {
        let e = parse_extra(&["camera=--source 'my video.mp4' --loop".into()]).unwrap();
        assert_eq!(e, vec![("camera".to_string(), vec!["--source".into(), "my video.mp4".into(), "--loop".into()])]);
        assert!(parse_extra(&["camera".into()]).is_err());
    }

    #[test]
    fn a_missing_service_binary_is_named_with_where_it_was_looked_for() {
        // This test runs from target/…/deps, where no `rpf-camera` lies.
        let e = ensure_binaries(["camera"]).unwrap_err().to_string();
        let looked = service_binary("camera").unwrap();
        assert!(e.contains(&looked.display().to_string()) && e.contains("camera service"), "{e}");
        assert!(ensure_binaries([]).is_ok());
    }
}
