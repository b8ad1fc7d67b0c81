use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use rpf_proto::weights_signature::WeightsSigner;
use rpf_runtime::{Service, ServiceArgs};
use rpf_trainer::checkpoint::StateStore;
use rpf_trainer::online_trainer::OnlineTrainer;
use rpf_trainer::worker::{Worker, WorkerConfig};
use rpf_trainer::TrainerConfig;

/// rpf trainer service: online continual learning of the ReID extractor.
#[derive(Parser)]
#[command(name = "rpf-trainer", version)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
    /// Checkpoints and journal (overrides `[trainer] state_dir`).
    #[arg(long)]
    state_dir: Option<PathBuf>,
    /// Consolidation strategy (overrides `[trainer] memory`).
    #[arg(long, value_enum)]
    memory: Option<rpf_trainer::consolidation::Strategy>,
    /// Start from the pretrained weights: delete the checkpoints and journals in the
    /// state directory first (a new following session, a new target).
    #[arg(long, conflicts_with = "inspect")]
    fresh: bool,
    /// Resume from the state directory, print what was recovered as JSON, and exit.
    #[arg(long)]
    inspect: bool,
}

fn main() -> ExitCode {
    let args = Args::parse();
    rpf_runtime::init_tracing(&args.service.log);
    rpf_runtime::exit("rpf-trainer", run(args))
}

fn run(args: Args) -> anyhow::Result<()> {
    if !rpf_engines::torch::keep_freed_memory() {
        tracing::debug!("glibc's allocator settings not taken: freed tensors go back to the kernel");
    }
    let cfg = args.service.config.as_deref();
    let mut config: TrainerConfig = rpf_runtime::load_section(cfg, "trainer")?;
    // The model reid runs: its `[reid]` keys (backbone, weights, patch size).
    let model: rpf_model::ModelSpec = rpf_runtime::load_section(cfg, "reid")?;
    if let Some(m) = args.memory {
        config.memory = m;
    }
    // Before any thread exists, so libtorch's worker threads inherit it.
    if config.nice != 0 {
        // SAFETY: setpriority on the calling thread with plain integer arguments.
        let rc = unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, config.nice) };
        if rc != 0 {
            tracing::warn!(nice = config.nice, error = %std::io::Error::last_os_error(), "could not lower the trainer's priority");
        }
    }
    let state_dir = args.state_dir.unwrap_or_else(|| PathBuf::from(&config.state_dir));
    let device = rpf_engines::torch::select_device();
    if device == tch::Device::Cpu {
        tch::set_num_threads(config.cpu_threads as i32);
    }
    let mut trainer = OnlineTrainer::new(&config, &model, device)?;
    if args.fresh {
        StateStore::discard(&state_dir)?;
    }
    let mut store = StateStore::open(&state_dir)?;
    let resume = if args.inspect { store.recover(&mut trainer) } else { store.resume(&mut trainer) }
        .with_context(|| format!("resuming from {}", state_dir.display()))?;
    tracing::info!(device = ?device, threads = tch::get_num_threads(), memory = %config.memory, state = %state_dir.display(),
        resumed = %resume.describe(), version = trainer.version(), "trainer ready");
    if args.inspect {
        let v = serde_json::json!({
            "resumed_from": resume.describe(), "checkpoint": resume.checkpoint, "journal_records": resume.journal_records,
            "weights_version": trainer.version(), "steps": trainer.steps(), "long_term_ids": trainer.memory.long.ids(),
            "long_term_digest": trainer.memory.long.digest(),
            "short_term_ids": trainer.memory.short_iter().map(|s| s.id).collect::<Vec<_>>(),
            // The last samples message taken per reid instance: everything acknowledged is at or below it.
            "sample_chains": trainer.sample_chains().iter().map(|(p, s)| serde_json::json!({ "producer": p, "seq": s })).collect::<Vec<_>>(),
        });
        println!("{v}");
        return Ok(());
    }
    let worker_config = WorkerConfig {
        publish_interval: Duration::from_millis(config.publish_interval_ms),
        checkpoint_interval: Duration::from_secs(config.checkpoint_interval_s),
        journal_flush: Duration::from_millis(config.journal_flush_ms),
        status_interval: Duration::from_secs(1),
        queue: 64,
        signer: match config.weights_signing_key.as_str() {
            "" => None,
            path => {
                let signer = WeightsSigner::from_pem_file(Path::new(path)).context("[trainer] weights_signing_key")?;
                tracing::info!(key = %format_args!("{:016x}", signer.key_id()), "weights are signed");
                Some(Arc::new(signer))
            }
        },
    };
    let mut worker = Worker::spawn(trainer, store, resume, worker_config);
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
    rt.block_on(async {
        let service = Service::start("trainer", &args.service).await?;
        let result = rpf_trainer::service::run(&service, &mut worker).await;
        service.close().await;
        result?;
        anyhow::Ok(())
    })?;
    worker.stop().context("saving the trainer state")?;
    Ok(())
}
