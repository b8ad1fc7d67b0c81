//! Tracker speed: each tracker over every frame of a MOT detection file,
//! in-process, detections pre-parsed (the service's per-frame work).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use rpf_motchallenge::read_mot_file;
use rpf_tracker::{Detection, MultiTracker};

use super::median;
use crate::track::config_for;

/// The reference Python ByteTrack on PETS09 on this machine (issue #4); quoted, not re-measured here.
const REFERENCE_PYTHON_MS_PER_FRAME: f64 = 0.49;

#[derive(Debug, Clone, clap::Args)]
pub struct TrackerBenchArgs {
    #[arg(long, default_value = "../shared/data/pets09_s2l1/det/det.txt")]
    pub det: PathBuf,
    #[arg(long, default_value_t = 7.0)]
    pub fps: f64,
    /// Passes over the sequence per tracker; the median is reported.
    #[arg(long, default_value_t = 20)]
    pub repeats: usize,
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: TrackerBenchArgs) -> anyhow::Result<ExitCode> {
    let dets = read_mot_file(&args.det)?;
    let last = dets.iter().map(|d| d.frame).max().unwrap_or(0) as usize;
    let mut frames: Vec<Vec<Detection>> = vec![Vec::new(); last + 1];
    for (i, d) in dets.iter().enumerate() {
        frames[d.frame as usize].push(Detection { tlwh: [d.x, d.y, d.w, d.h], score: d.score, index: i });
    }
    let frames = &frames[1..];
    let mut results = Vec::new();
    use rpf_tracker::{Algorithm, Preset};
    for name in [Algorithm::ByteTrack, Algorithm::Sort, Algorithm::OcSort] {
        let mut per_frame_us = Vec::new();
        for _ in 0..args.repeats {
            let mut t = MultiTracker::from_config(&config_for(name, Preset::Reference, args.fps))?;
            let start = Instant::now();
            let mut n = 0usize;
            for f in frames {
                n += t.update(f).len();
            }
            std::hint::black_box(n);
            per_frame_us.push(start.elapsed().as_secs_f64() * 1e6 / frames.len() as f64);
        }
        results.push((name, median(per_frame_us)));
    }
    println!("trackers over {} ({} frames), median of {} passes", args.det.display(), frames.len(), args.repeats);
    println!("{:<10} {:>12} {:>26}", "TRACKER", "US/FRAME", "VS PYTHON BYTETRACK 0.49ms");
    for (name, us) in &results {
        println!("{name:<10} {us:>12.1} {:>25.0}x", REFERENCE_PYTHON_MS_PER_FRAME * 1e3 / us);
    }
    if args.json {
        let v = serde_json::json!({
            "bytetrack_us_per_frame": results[0].1,
            "sort_us_per_frame": results[1].1,
            "ocsort_us_per_frame": results[2].1,
            "reference_python_bytetrack_us_per_frame": REFERENCE_PYTHON_MS_PER_FRAME * 1e3,
            "frames": frames.len(),
            "repeats": args.repeats,
        });
        println!("{v}");
    }
    Ok(ExitCode::SUCCESS)
}
