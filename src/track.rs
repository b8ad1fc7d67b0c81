//! `rpf track`: a tracker over a MOTChallenge detection file, written as MOT results.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use rpf_motchallenge::{read_mot_file, write_mot_rows, MotRow};
use rpf_tracker::{Algorithm, Detection, MultiTracker, Preset, TrackerConfig};

#[derive(Debug, Clone, clap::Args)]
pub struct TrackArgs {
    /// MOTChallenge detections: `frame,-1,x,y,w,h,score,…`.
    #[arg(long)]
    pub det: PathBuf,
    /// Frame rate of the sequence (scales the reference preset's lost-track buffer).
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
    #[arg(long, value_enum, default_value_t = Algorithm::ByteTrack)]
    pub tracker: Algorithm,
    /// ByteTrack settings.
    #[arg(long, value_enum, default_value_t = Preset::Reference)]
    pub preset: Preset,
    /// Last frame (default: the last frame with a detection).
    #[arg(long)]
    pub frames: Option<u32>,
    /// Boxes of at most this area are not written (ByteTrack demo: 10).
    #[arg(long, default_value_t = 10.0)]
    pub min_box_area: f64,
    /// Boxes wider than this × their height are not written (ByteTrack demo: 1.6).
    #[arg(long, default_value_t = 1.6)]
    pub max_aspect_ratio: f64,
    /// Results file (MOT format); `-` for stdout.
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `tracker` over every frame 1..=last of `dets`.
pub fn track_rows(dets: &[MotRow], tracker: &mut MultiTracker, last: u32, min_area: f64, max_aspect: f64) -> Vec<MotRow> {
    let mut by_frame: Vec<Vec<Detection>> = vec![Vec::new(); last as usize + 1];
    for (i, d) in dets.iter().enumerate() {
        if d.frame <= last {
            by_frame[d.frame as usize].push(Detection { tlwh: [d.x, d.y, d.w, d.h], score: d.score, index: i });
        }
    }
    let mut out = Vec::new();
    for frame in 1..=last {
        for t in tracker.update(&by_frame[frame as usize]) {
            let [x, y, w, h] = t.tlwh;
            if w * h > min_area && w / h <= max_aspect {
                out.push(MotRow { frame, id: t.id as i64, x, y, w, h, score: 1.0 });
            }
        }
    }
    out
}

pub fn config_for(algorithm: Algorithm, preset: Preset, fps: f64) -> TrackerConfig {
    TrackerConfig { algorithm, preset, fps, ..TrackerConfig::default() }
}

pub fn track_file(args: &TrackArgs) -> anyhow::Result<Vec<MotRow>> {
    let dets = read_mot_file(&args.det)?;
    let last = args.frames.unwrap_or_else(|| dets.iter().map(|d| d.frame).max().unwrap_or(0));
    let mut tracker = MultiTracker::from_config(&config_for(args.tracker, args.preset, args.fps))?;
    Ok(track_rows(&dets, &mut tracker, last, args.min_box_area, args.max_aspect_ratio))
}

fn write_to(path: &Path, rows: &[MotRow]) -> anyhow::Result<()> {
    if path.as_os_str() == "-" {
        write_mot_rows(rows, &mut std::io::stdout().lock())?;
        return Ok(());
    }
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?);
    write_mot_rows(rows, &mut f)?;
    f.flush()?;
    Ok(())
}

pub fn run(args: TrackArgs) -> anyhow::Result<ExitCode> {
    let rows = track_file(&args)?;
    write_to(&args.out, &rows)?;
    eprintln!(
        "rpf track: {} boxes of {} tracks written to {}",
        rows.len(),
        {
            let mut ids: Vec<i64> = rows.iter().map(|r| r.id).collect();
            ids.sort_unstable();
            ids.dedup();
            ids.len()
        },
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}
