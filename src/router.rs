//! `rpf router`: a zenoh router in this process (what zenohd would be, without plugins).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

#[derive(Debug, clap::Args)]
pub struct RouterArgs {
    /// Endpoint(s) to listen on [default without --zenoh-config: tcp/127.0.0.1:7447].
    #[arg(long)]
    pub listen: Vec<String>,
    /// Other routers to link to (e.g. the base station's).
    #[arg(long)]
    pub connect: Vec<String>,
    /// A full zenoh JSON5 router config instead (listen/connect still override).
    #[arg(long = "zenoh-config", value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Any zenoh config key, `KEY:JSON5` (repeatable), applied last: e.g. the
    /// paths of deploy/'s TLS certificates or user dictionary.
    #[arg(long = "zenoh-cfg", value_name = "KEY:JSON5")]
    pub cfg: Vec<String>,
    /// Credentials this router presents when it links to another router that
    /// asks for them (deploy/: the base station's router logs in to the robot's).
    #[arg(long = "zenoh-user", value_name = "USER", env = "RPF_ZENOH_USER")]
    pub user: Option<String>,
}

pub async fn run(args: RouterArgs) -> anyhow::Result<ExitCode> {
    // The config file (or the built-in router on tcp/127.0.0.1:7447), then the
    // command line's endpoints, keys and credentials.
    let config = rpf_proto::session::ZenohArgs {
        config: args.config.clone(),
        mode: Some("router".into()),
        connect: args.connect.clone(),
        listen: args.listen.clone(),
        cfg: args.cfg.clone(),
        user: args.user.clone(),
        password: std::env::var("RPF_ZENOH_PASSWORD").ok(),
    }
    .to_config_over(rpf_proto::session::DEFAULT_ROUTER_CONFIG)?;
    let session = zenoh::open(config).await.map_err(|e| anyhow::anyhow!("{e}")).with_context(|| format!("cannot start the router on {:?}", args.listen))?;
    tracing::info!(listen = ?args.listen, connect = ?args.connect, zid = %session.zid(), "router running");
    let mut shutdown = rpf_runtime::Shutdown::install();
    shutdown.wait().await;
    session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(ExitCode::SUCCESS)
}
