use std::path::Path;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use rpf_proto::BBox;
use rpf_reid::target_selection::InitialTarget;
use rpf_reid::{snapshot, target_reid::TargetReid, ReidConfig};
use rpf_runtime::{Service, ServiceArgs};

/// rpf reid: which track is the target, every frame (OCLReID's RPF-ReID).
#[derive(Parser)]
#[command(name = "rpf-reid", version)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
    /// Follow this track id.
    #[arg(long, conflicts_with = "target_box")]
    target_id: Option<u64>,
    /// Follow the track best overlapping this box at this frame: FRAME_SEQ,X,Y,W,H
    /// (repeat for more frames: the first frame whose box matches a track picks it).
    #[arg(long, value_name = "SEQ,X,Y,W,H")]
    target_box: Vec<String>,
    /// Otherwise: the person nearest the image centre once tracked this many frames.
    #[arg(long, default_value_t = 5)]
    min_age: u32,
    /// Start a new following session: delete the snapshot instead of continuing from it.
    #[arg(long)]
    fresh: bool,
    /// Snapshot directory (overrides `[reid] state_dir`).
    #[arg(long)]
    state_dir: Option<std::path::PathBuf>,
}

fn initial_target(a: &Args) -> anyhow::Result<InitialTarget> {
    if let Some(id) = a.target_id {
        return Ok(InitialTarget::TrackId(id));
    }
    if !a.target_box.is_empty() {
        let boxes = a
            .target_box
            .iter()
            .map(|b| {
                let v: Vec<f64> = b
                    .split(',')
                    .map(|x| x.trim().parse())
                    .collect::<Result<_, _>>()
                    .map_err(|_| anyhow::anyhow!("--target-box {b:?}: expected SEQ,X,Y,W,H"))?;
                anyhow::ensure!(v.len() == 5, "--target-box {b:?}: expected SEQ,X,Y,W,H");
                Ok((v[0] as u64, BBox { x: v[1] as f32, y: v[2] as f32, w: v[3] as f32, h: v[4] as f32 }))
            })
            .collect::<anyhow::Result<_>>()?;
        return Ok(InitialTarget::BoxesAt(boxes));
    }
    Ok(InitialTarget::NearestCentre { min_age: a.min_age })
}

/// Continues from the newest readable snapshot of this robot, if it is recent
/// enough to be the same session; otherwise starts over (and says why).
/// Whether it continues.
fn resume(reid: &mut TargetReid, dir: &Path, robot: &str, max_age: Duration) -> bool {
    let Some((path, snap)) = snapshot::load(dir) else {
        tracing::info!(dir = %dir.display(), "no reid snapshot; starting a new session");
        return false;
    };
    let age = snap.age();
    if snap.robot != robot || age > max_age {
        tracing::info!(path = %path.display(), age_s = age.as_secs_f32(), robot = %snap.robot, "reid snapshot is another session; starting a new one");
        return false;
    }
    match reid.restore(&snap) {
        Ok(()) => {
            tracing::info!(path = %path.display(), age_s = age.as_secs_f32(), state = ?reid.state(), target = ?reid.target(),
                weights_version = reid.weights_version(), "continuing from the reid snapshot");
            true
        }
        Err(e) => {
            tracing::warn!(path = %path.display(), error = %rpf_runtime::ErrorChain(&e), "reid snapshot not usable; starting a new session");
            false
        }
    }
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> ExitCode {
    let args = Args::parse();
    rpf_runtime::init_tracing(&args.service.log);
    rpf_runtime::exit("rpf-reid", run(args).await)
}

async fn run(args: Args) -> anyhow::Result<()> {
    let config: ReidConfig = rpf_runtime::load_section(args.service.config.as_deref(), "reid")?;
    // libtorch pools the part features (and with `engine = "libtorch"` runs the frame path).
    // Behind ONNX Runtime its ops are tiny, and its OpenMP threads spin after each one:
    // 23 % of reid's CPU on the demo (perf), taken from the trainer on a 2-core robot.
    tch::set_num_threads(if config.engine == rpf_reid::Engine::Libtorch { config.threads.max(1) as i32 } else { 1 });
    let device = rpf_engines::select_device();
    let mut reid = TargetReid::new(&config, initial_target(&args)?, device)?;
    tracing::info!(backbone = %config.backbone, weights = %config.weights, ?device, "extractor loaded");
    let mut options = rpf_reid::service::ServiceOptions::from_config(&config);
    if let Some(dir) = &args.state_dir {
        options.snapshot_dir = dir.clone();
    }
    if args.fresh {
        snapshot::discard(&options.snapshot_dir)?;
    } else {
        // The same session continues its sample chain too (service::open_outbox).
        options.continue_samples = resume(&mut reid, &options.snapshot_dir, &args.service.robot, Duration::from_secs(config.snapshot_max_age_s));
    }
    let service = Service::start("reid", &args.service).await?;
    let result = rpf_reid::service::run(&service, &mut reid, &options).await;
    service.close().await;
    Ok(result?)
}
