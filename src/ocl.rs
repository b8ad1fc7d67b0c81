//! `rpf eval ocl`: the paper's online-continual-learning evaluation on a
//! MOTChallenge sequence — an 8×8 accuracy matrix and r-mEAcc per method.

use std::path::PathBuf;
use std::process::ExitCode;

use rpf_evaluation::ocl_evaluation::{collect, evaluate};
use rpf_evaluation::plots;

#[derive(Debug, Clone, clap::Args)]
pub struct OclArgs {
    /// A MOTChallenge folder (gt/gt.txt, img1/).
    #[arg(long, default_value = "../shared/data/pets09_s2l1")]
    pub sequence: PathBuf,
    #[arg(long)]
    pub target_id: u64,
    /// Methods: memory strategies of the trainer, and `fixed` for the pretrained extractor.
    #[arg(long, default_value = "reservoir,none,fixed")]
    pub memory: String,
    /// Use every n-th frame where the target is present.
    #[arg(long, default_value_t = 3)]
    pub every: usize,
    /// Trainer steps per sampled frame.
    #[arg(long, default_value_t = 1.0)]
    pub steps_per_frame: f64,
    #[arg(long, default_value = "configs/rpf.toml")]
    pub config: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(a: OclArgs) -> anyhow::Result<ExitCode> {
    let cfg = Some(a.config.as_path());
    let reid: rpf_reid::ReidConfig = rpf_runtime::load_section(cfg, "reid")?;
    let trainer: rpf_trainer::TrainerConfig = rpf_runtime::load_section(cfg, "trainer")?;
    let mut perception = rpf_perception::Perception::load(&rpf_runtime::load_section(cfg, "perception")?)?;
    let mut progress: Option<rpf_runtime::progress::Progress> = None;
    let frames = collect(&a.sequence, a.target_id, a.every, &mut perception, &reid, |k, n| {
        progress.get_or_insert_with(|| rpf_runtime::progress::Progress::new("samples", n as u64, "frames")).set(k as u64);
    })?;
    if let Some(p) = progress {
        p.finish();
    }
    std::fs::create_dir_all(&a.out)?;
    let mut results = Vec::new();
    for m in a.memory.split(',').map(str::trim) {
        let config = match m {
            "fixed" => None,
            m => Some(rpf_trainer::TrainerConfig { memory: m.parse().map_err(anyhow::Error::msg)?, ..trainer.clone() }),
        };
        let mut progress = rpf_runtime::progress::Progress::new(m.to_string(), 8, "segments");
        let r = evaluate(&frames, &reid, config.as_ref(), a.steps_per_frame, |i| progress.set(i as u64))?;
        progress.finish();
        println!("{} ({} steps): r-mEAcc {:.4}", r.method, r.steps, r.r_meacc);
        for (i, row) in r.matrix.iter().enumerate() {
            println!("  after segment {}: {}", i + 1, row.iter().map(|v| format!("{v:.3}")).collect::<Vec<_>>().join(" "));
        }
        results.push((m.to_string(), r));
    }
    let json: serde_json::Map<String, serde_json::Value> = results.iter().map(|(m, r)| (m.clone(), serde_json::to_value(r).expect("json"))).collect();
    std::fs::write(a.out.join("ocl.json"), serde_json::to_string_pretty(&json)? + "\n")?;
    plots::ocl_curves(&results.iter().map(|(m, r)| (m.clone(), r.mean_accuracy.clone())).collect::<Vec<_>>(), &a.out.join("ocl.png"))?;
    println!("ocl.json and ocl.png in {}", a.out.display());
    Ok(ExitCode::SUCCESS)
}
