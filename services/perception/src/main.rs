use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use rpf_perception::detection_file::DetectionFile;
use rpf_perception::{Perception, PerceptionConfig};
use rpf_runtime::{Service, ServiceArgs};

/// rpf perception: YOLOX persons + BlazePose keypoints → parts and orientation.
#[derive(Parser)]
#[command(name = "rpf-perception", version)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
    /// A MOTChallenge detection file to describe instead of running the detector (frame N of the file = camera seq N-1).
    #[arg(long)]
    detections: Option<std::path::PathBuf>,
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> ExitCode {
    let args = Args::parse();
    rpf_runtime::init_tracing(&args.service.log);
    rpf_runtime::exit("rpf-perception", run(args).await)
}

async fn run(args: Args) -> anyhow::Result<()> {
    let config: PerceptionConfig = rpf_runtime::load_section(args.service.config.as_deref(), "perception")?;
    // Models load before the service announces itself: a bad model fails at start.
    let mut perception = Perception::load(&config)?;
    let boxes = match &args.detections {
        Some(p) => Some(DetectionFile::load(p).with_context(|| format!("--detections {}", p.display()))?),
        None => None,
    };
    let service = Service::start("perception", &args.service).await?;
    let result = rpf_perception::service::run(&service, &mut perception, boxes.as_ref()).await;
    service.close().await;
    Ok(result?)
}
