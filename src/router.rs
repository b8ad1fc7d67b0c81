//! `rpf router`: a zenoh router in this process (what zenohd would be, without plugins).

use std::process::ExitCode;
use std::path::PathBuf;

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
}

pub async fn run(args: RouterArgs) -> anyhow::Result<ExitCode> {
    let config = match &args.config {
        Some(path) => {
            let z = rpf_proto::session::ZenohArgs {
                config: Some(path.clone()),
                mode: Some("router".into()),
                connect: args.connect.clone(),
                listen: args.listen.clone(),
            };
            z.to_config()?
        }
        None if args.listen.is_empty() => {
            rpf_proto::session::router_config(&["tcp/127.0.0.1:7447".to_string()], &args.connect)?
        }
        None => rpf_proto::session::router_config(&args.listen, &args.connect)?,
    };
    let session = zenoh::open(config)
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("cannot start the router on {:?}", args.listen))?;
    tracing::info!(listen = ?args.listen, connect = ?args.connect, zid = %session.zid(), "router running");
    let mut shutdown = rpf_runtime::Shutdown::install();
    shutdown.wait().await;
    session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(ExitCode::SUCCESS)
}
