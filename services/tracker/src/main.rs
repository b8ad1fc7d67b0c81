use std::process::ExitCode;

use clap::Parser;
use rpf_runtime::{Service, ServiceArgs};
use rpf_tracker::TrackerConfig;

/// rpf tracker: ByteTrack / SORT / OC-SORT over the perception service's detections.
#[derive(Parser)]
#[command(name = "rpf-tracker", version)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> ExitCode {
    let args = Args::parse();
    rpf_runtime::init_tracing(&args.service.log);
    rpf_runtime::exit("rpf-tracker", run(args).await)
}

async fn run(args: Args) -> anyhow::Result<()> {
    let config: TrackerConfig = rpf_runtime::load_section(args.service.config.as_deref(), "tracker")?;
    rpf_tracker::MultiTracker::from_config(&config)?;
    let service = Service::start("tracker", &args.service).await?;
    let result = rpf_tracker::service::run(&service, &config).await;
    service.close().await;
    Ok(result?)
}
