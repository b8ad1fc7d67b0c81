//! Trainer speed: training steps per second at batch 64 (OSNet x0_25, conv3 on
//! trainable) through rpf's trainer on real PETS09 crops, the same step in
//! PyTorch eager with torchreid's own OSNet as the peer, and the memory
//! manager's cost per incoming sample for each consolidation strategy.

use std::path::PathBuf;
use std::process::{Command, ExitCode};
use std::sync::Arc;
use std::time::Instant;

use anyhow::Context;
use rpf_model::mixed_precision::Precision;
use rpf_proto::{BodyParts, Orientation, PartExtent, SampleLabel};
use rpf_trainer::consolidation::Strategy;
use rpf_trainer::memory_manager::MemoryManager;
use rpf_trainer::online_trainer::OnlineTrainer;
use rpf_trainer::sample::Sample;
use rpf_trainer::TrainerConfig;

use super::median;

#[derive(Debug, Clone, clap::Args)]
pub struct TrainerBenchArgs {
    #[arg(long, default_value = "../shared")]
    pub shared: PathBuf,
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Timed training steps (after one warm-up step).
    #[arg(long, default_value_t = 10)]
    pub repeats: usize,
    #[arg(long, default_value_t = 64)]
    pub batch: usize,
    /// What the trainable stages compute in, each timed on its own trainer, steps
    /// alternating so that each is the other's peer in the same run.
    #[arg(long, value_delimiter = ',', default_value = "fp32,bf16")]
    pub precision: Vec<Precision>,
    /// Skip the PyTorch peer.
    #[arg(long)]
    pub no_peer: bool,
    #[arg(long)]
    pub json: bool,
}

fn crops(shared: &std::path::Path, n: usize) -> anyhow::Result<Vec<Vec<u8>>> {
    let dir = shared.join("data/pets09_s2l1/reid_crops");
    let mut files: Vec<PathBuf> = Vec::new();
    for id in std::fs::read_dir(&dir).with_context(|| format!("reading {}", dir.display()))?.flatten() {
        files.extend(std::fs::read_dir(id.path())?.flatten().map(|e| e.path()));
    }
    files.sort();
    files
        .iter()
        .step_by((files.len() / n).max(1))
        .take(n)
        .map(|f| {
            Ok(image::open(f).with_context(|| f.display().to_string())?.resize_exact(128, 256, image::imageops::FilterType::Triangle).into_rgb8().into_raw())
        })
        .collect()
}

fn sample(rgb: Vec<u8>, label: SampleLabel) -> Sample {
    let parts = BodyParts { visible: [true; 4], extents: [(0.0, 0.18), (0.18, 0.55), (0.5, 0.9), (0.85, 1.0)].map(|(top, bottom)| PartExtent { top, bottom }) };
    Sample { id: 0, label, orientation: Orientation::Unknown, parts, frame_seq: 0, track_id: 0, width: 128, height: 256, rgb }
}

/// µs per sample of `MemoryManager::add` (S, and L's strategy for negatives), over a long stream.
fn memory_update_us(strategy: Strategy) -> f64 {
    let n = 20_000u64;
    let mut m = MemoryManager::new(64, 512, strategy, 64, 1);
    let patch = vec![0u8; 3];
    let samples: Vec<Arc<Sample>> = (0..n)
        .map(|id| {
            let mut s = sample(patch.clone(), if id % 5 == 0 { SampleLabel::Target } else { SampleLabel::Other });
            s.id = id;
            s.orientation = if id % 2 == 0 { Orientation::Front } else { Orientation::Back };
            Arc::new(s)
        })
        .collect();
    let emb: Vec<f32> = (0..512).map(|i| i as f32 / 512.0).collect();
    let t = Instant::now();
    for s in &samples {
        m.add(s.clone());
        if s.is_target() {
            m.decide(s, s.id % 3 == 0, Some(emb.iter().map(|v| v * (s.id % 97) as f32).collect()));
        } else {
            m.long.set_embedding(s.id, &emb);
        }
        let _ = m.long.take_log();
    }
    t.elapsed().as_secs_f64() * 1e6 / n as f64
}

fn peer(threads: usize, repeats: usize, batch: usize) -> anyhow::Result<f64> {
    let osnet = super::reid::peer_osnet()?;
    let out = Command::new(".rpf/venv/bin/python")
        .arg("scripts/peer/torch_osnet_train.py")
        .arg("--osnet")
        .arg(&osnet)
        .args(["--threads", &threads.to_string(), "--repeats", &repeats.to_string(), "--batch", &batch.to_string()])
        .output()
        .context("running the PyTorch peer")?;
    anyhow::ensure!(out.status.success(), "PyTorch peer failed: {}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)?;
    Ok(1.0 / v["step_s"].as_f64().context("step_s")?)
}

pub fn run(args: TrainerBenchArgs) -> anyhow::Result<ExitCode> {
    let device = rpf_engines::torch::select_device();
    tch::set_num_threads(args.threads as i32);
    let model = rpf_model::ModelSpec { weights: args.shared.join("models/osnet_x0_25_market1501.safetensors").display().to_string(), ..Default::default() };
    // S large enough to hold the whole batch, L off: every step is one full batch.
    let patches = crops(&args.shared, args.batch)?;
    let mut trainers = Vec::new();
    for &precision in &args.precision {
        let config = TrainerConfig { memory: Strategy::None, short_term_size: args.batch * 2, batch_size: args.batch, precision, ..Default::default() };
        let mut t = OnlineTrainer::new(&config, &model, device)?;
        for (i, p) in patches.iter().enumerate() {
            t.add_sample(sample(p.clone(), if i < args.batch / 2 { SampleLabel::Target } else { SampleLabel::Other }));
        }
        trainers.push((precision, t));
    }
    anyhow::ensure!(!trainers.is_empty(), "--precision names no precision to time");
    eprintln!("timing {} training steps at batch {} on {device:?}, each of {:?} ...", args.repeats, args.batch, args.precision);
    let mut first_s = Vec::new();
    for (_, t) in &mut trainers {
        let first = Instant::now();
        t.step().context("a full batch")?;
        first_s.push(first.elapsed().as_secs_f64());
    }
    let mut progress = rpf_runtime::progress::Progress::new("trainer bench", (args.repeats * trainers.len()) as u64, "steps");
    let n = trainers.len();
    let mut times: Vec<Vec<f64>> = vec![Vec::new(); n];
    for i in 0..args.repeats {
        for (k, (_, t)) in trainers.iter_mut().enumerate() {
            let s = Instant::now();
            t.step().expect("a full batch");
            times[k].push(s.elapsed().as_secs_f64());
            progress.set((i * n + k) as u64 + 1);
        }
    }
    progress.finish();
    let step_s: Vec<f64> = times.into_iter().map(median).collect();
    let strategies = [Strategy::Reservoir, Strategy::Mir, Strategy::BioSlam, Strategy::Latest, Strategy::None];
    let memory: Vec<(Strategy, f64)> = strategies.iter().map(|s| (*s, memory_update_us(*s))).collect();
    let peer = if args.no_peer { None } else { Some(peer(args.threads, args.repeats, args.batch)) };

    println!("OCL training step, OSNet x0_25, conv3 on trainable, batch {}, {} threads, {device:?}, median of {}", args.batch, args.threads, args.repeats);
    for (k, (precision, t)) in trainers.iter().enumerate() {
        let kind = format!("{precision} ({:?})", t.compute_kind());
        println!(
            "  rpf trainer, {kind:<18} {:>7.2} steps/s  ({:.0} ms/step; first step incl. frozen stages {:.0} ms)",
            1.0 / step_s[k],
            step_s[k] * 1e3,
            first_s[k] * 1e3
        );
    }
    if step_s.len() > 1 {
        println!("  {} / {}: {:.2}× the steps per second", args.precision[1], args.precision[0], step_s[0] / step_s[1]);
    }
    match &peer {
        Some(Ok(p)) => println!("  PyTorch eager fp32 {p:>7.2} steps/s  → rpf ({}) is {:.2}×", args.precision[0], (1.0 / step_s[0]) / p),
        Some(Err(e)) => println!("  PyTorch peer not measured: {e:#}"),
        None => {}
    }
    println!("memory update per incoming sample (S and L, 20 000 samples):");
    for (s, us) in &memory {
        println!("  {:<10} {us:>8.2} µs", s.name());
    }
    if args.json {
        let mut v = serde_json::json!({
            "steps_per_s": 1.0 / step_s[0],
            "step_ms": step_s[0] * 1e3,
            "precision": args.precision[0].name(),
            "peer_torch_steps_per_s": peer.as_ref().and_then(|p| p.as_ref().ok()).copied(),
            "memory_update_us_per_sample": memory[0].1,
            "batch": args.batch, "threads": args.threads, "device": format!("{device:?}"),
        });
        for (s, us) in &memory {
            v[format!("memory_update_us_{}", s.name())] = serde_json::json!(us);
        }
        for (k, p) in args.precision.iter().enumerate() {
            v[format!("steps_per_s_{}", p.name())] = serde_json::json!(1.0 / step_s[k]);
        }
        println!("{v}");
    }
    Ok(ExitCode::SUCCESS)
}
