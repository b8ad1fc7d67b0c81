use std::process::ExitCode;

use clap::Parser;
use rpf_camera::config::{CameraConfig, CameraOverrides};
use rpf_runtime::{Service, ServiceArgs};

/// rpf camera: publishes frames from a video file, MOT folder, image folder or V4L2 camera.
#[derive(Parser)]
#[command(name = "rpf-camera", version)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
    #[command(flatten)]
    camera: CameraOverrides,
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> ExitCode {
    let args = Args::parse();
    rpf_runtime::init_tracing(&args.service.log);
    rpf_runtime::exit("rpf-camera", run(args).await)
}

async fn run(args: Args) -> anyhow::Result<()> {
    let mut config: CameraConfig = rpf_runtime::load_section(args.service.config.as_deref(), "camera")?;
    config.apply(&args.camera);
    // Open the source before touching the network: a bad source fails at once.
    let source = rpf_camera::open_configured_source(&config)?;
    let service = Service::start("camera", &args.service).await?;
    let result = rpf_camera::run(&service, &config, source).await;
    service.close().await;
    result?;
    Ok(())
}
