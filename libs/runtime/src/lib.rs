//! What every rpf service binary shares, so that a service's `main.rs` stays
//! a few lines over its library:
//!
//! - [`ServiceArgs`]: the common command line (robot name, service config, zenoh);
//! - [`config`]: loading one service's section of the service config file;
//! - [`Service`]: tracing, the zenoh session, the liveliness token
//!   `rpf/<robot>/alive/<service>/<instance>`, the stats queryable
//!   `rpf/<robot>/<service>/stats`, and graceful shutdown on SIGINT/SIGTERM;
//! - [`ErrorChain`]: an error with its sources on one line, for logs;
//! - [`progress`]: one progress display (bars on a terminal, plain lines elsewhere);
//! - [`state_file`]: checksummed, atomically written state files (snapshots, checkpoints);
//! - [`systemd_notify`]: readiness and the watchdog for `Type=notify` units.

pub mod config;
pub mod error_chain;
pub mod progress;
pub mod record_log;
pub mod shutdown;
pub mod state_file;
pub mod systemd_notify;

use std::path::PathBuf;
use std::sync::Arc;

use rpf_proto::session::{SessionError, ZenohArgs};
use rpf_proto::stats::StatsRegistry;
use rpf_proto::{KeyError, Keys};
use zenoh::Wait;

pub use config::{load_section, ConfigError};
pub use error_chain::ErrorChain;
pub use shutdown::Shutdown;

/// Command-line arguments every service takes.
#[derive(Debug, Clone, clap::Args)]
pub struct ServiceArgs {
    /// Robot name: the `<robot>` chunk of every key, so robots on one network stay apart.
    #[arg(long, env = "RPF_ROBOT", default_value = "robot")]
    pub robot: String,
    /// Service config file (TOML, one section per service); paper defaults when absent.
    #[arg(long, value_name = "FILE", env = "RPF_CONFIG")]
    pub config: Option<PathBuf>,
    /// Log filter, e.g. `info` or `rpf_camera=debug` (RUST_LOG overrides).
    #[arg(long, default_value = "info")]
    pub log: String,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    #[error(transparent)]
    Key(#[from] KeyError),
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error("{what} on {key}")]
    Declare {
        what: &'static str,
        key: String,
        #[source]
        source: zenoh::Error,
    },
}

/// Installs the tracing subscriber (stderr; a non-empty `RUST_LOG` overrides `default_filter`).
pub fn init_tracing(default_filter: &str) {
    let filter = std::env::var("RUST_LOG")
        .ok()
        .filter(|f| !f.trim().is_empty())
        .and_then(|f| tracing_subscriber::EnvFilter::try_new(f).ok())
        .unwrap_or_else(|| tracing_subscriber::EnvFilter::new(default_filter));
    // No password in any log at any level: zenoh's session logs its whole config,
    // credentials included, at debug, so that target stops at info; and the
    // password from the environment is blanked in every line that still names it.
    let filter = filter.add_directive("zenoh::api::session=info".parse().expect("a valid directive"));
    progress::set_secrets(std::env::var("RPF_ZENOH_PASSWORD").into_iter().collect());
    // Through the progress bars' writer: a log line moves the bars out of its way (progress.rs).
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let _ = tracing_subscriber::fmt().with_env_filter(filter).with_ansi(ansi).with_writer(progress::log_writer).try_init();
}

/// The end of every service binary's `main`: an error is logged and printed
/// with the binary's name, and the process ends through [`exit_process`] with
/// a failing status.
pub fn exit(binary: &str, result: anyhow::Result<()>) -> ! {
    match result {
        Ok(()) => exit_process(std::process::ExitCode::SUCCESS),
        Err(e) => {
            tracing::error!("{e:#}");
            eprintln!("{binary}: {e:#}");
            exit_process(std::process::ExitCode::FAILURE)
        }
    }
}

/// Ends the process once its work is done (every zenoh session closed), with
/// stdout and stderr flushed but without the C library's exit handlers.
///
/// Why: zenoh-shm keeps its shared-memory bookkeeping in statics that those
/// handlers finalize, while zenoh's own runtime threads (statics too, never
/// stopped) can still be running a link's receive task that touches them; the
/// thread then panics inside a destructor and the process aborts
/// (`AccessError { phase: … FINALIZED … }`, "panic in a destructor during
/// cleanup"). It happened once in a CI run of `rpf bench transport
/// --separate-processes`. Nothing rpf needs runs in those handlers: files are
/// written and sessions closed before `main` gets here.
pub fn exit_process(code: std::process::ExitCode) -> ! {
    use std::io::Write;
    let _ = std::io::stdout().flush();
    let _ = std::io::stderr().flush();
    let status = if code == std::process::ExitCode::SUCCESS { 0 } else { 1 };
    // SAFETY: _exit ends the process at once; no Rust state is used after it.
    unsafe { libc::_exit(status) }
}

/// A running service: its session, identity, stats and shutdown signal.
pub struct Service {
    pub name: String,
    pub keys: Keys,
    pub instance: u64,
    pub session: zenoh::Session,
    pub stats: Arc<StatsRegistry>,
    pub shutdown: Shutdown,
    _liveliness: zenoh::liveliness::LivelinessToken,
    _stats_queryable: zenoh::query::Queryable<()>,
}

impl Service {
    /// Opens the session and announces the service (liveliness + stats).
    pub async fn start(name: &str, args: &ServiceArgs) -> Result<Service, RuntimeError> {
        rpf_proto::keys::check_service_name(name)?;
        let keys = Keys::new(&args.robot)?;
        let instance = rpf_proto::new_instance_id();
        let span = tracing::info_span!("service", service = name, instance = %format!("{instance:016x}"));
        let _enter = span.enter();
        let session = args.zenoh.open().await?;
        let stats = StatsRegistry::new(name, instance);

        let live_key = keys.liveliness(name, instance);
        let liveliness = session.liveliness().declare_token(live_key.clone()).await.map_err(|source| RuntimeError::Declare {
            what: "liveliness token",
            key: live_key.clone(),
            source,
        })?;

        let stats_key = keys.stats(name);
        let for_queries = stats.clone();
        let reply_key = stats_key.clone();
        let stats_queryable = session
            .declare_queryable(stats_key.clone())
            .callback(move |query| {
                let status = for_queries.snapshot();
                match rpf_proto::encode(&status, status.instance, 0, rpf_proto::now_ns()) {
                    Ok(bytes) => {
                        if let Err(e) = query.reply(reply_key.clone(), bytes).wait() {
                            tracing::warn!(key = %reply_key, error = %ErrorChain(&*e), "stats reply failed");
                        }
                    }
                    Err(e) => tracing::error!(error = %ErrorChain(&e), "stats encode failed"),
                }
            })
            .await
            .map_err(|source| RuntimeError::Declare { what: "stats queryable", key: stats_key.clone(), source })?;

        tracing::info!(robot = %args.robot, liveliness = %live_key, "service started");
        Ok(Service {
            name: name.to_string(),
            keys,
            instance,
            session,
            stats,
            shutdown: Shutdown::install(),
            _liveliness: liveliness,
            _stats_queryable: stats_queryable,
        })
    }

    /// Withdraws the liveliness token and closes the session. Zenoh sends queued
    /// messages in the background, so the session lingers briefly first: a
    /// service that finishes (a camera at the end of its file) must not take its
    /// last messages down with it.
    pub async fn close(self) {
        tokio::time::sleep(std::time::Duration::from_millis(250)).await;
        let Service { name, session, _liveliness, _stats_queryable, .. } = self;
        drop(_stats_queryable);
        let _ = _liveliness.undeclare().await;
        if let Err(e) = session.close().await {
            tracing::warn!(error = %ErrorChain(&*e), "closing the zenoh session");
        }
        tracing::info!(service = %name, "service stopped");
    }
}
