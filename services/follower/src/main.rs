use std::process::ExitCode;

use clap::Parser;
use rpf_follower::FollowerConfig;
use rpf_runtime::{Service, ServiceArgs};

/// rpf follower: the target's image position and size → velocity commands (rpf and ROS 2 Twist).
#[derive(Parser)]
#[command(name = "rpf-follower", version)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> ExitCode {
    let args = Args::parse();
    rpf_runtime::init_tracing(&args.service.log);
    rpf_runtime::exit("rpf-follower", run(args).await)
}

async fn run(args: Args) -> anyhow::Result<()> {
    let config: FollowerConfig = rpf_runtime::load_section(args.service.config.as_deref(), "follower")?;
    let service = Service::start("follower", &args.service).await?;
    let result = rpf_follower::service::run(&service, &config).await;
    service.close().await;
    Ok(result?)
}
