//! `rpf eval …`: evaluations anyone can rerun.

use std::path::PathBuf;
use std::process::ExitCode;

use rpf_motchallenge::{evaluate, read_mot_file};

#[derive(Debug, clap::Subcommand)]
pub enum EvalCommand {
    /// CLEAR-MOT and identity metrics of tracker results against MOTChallenge ground truth
    /// (IoU 0.5; gt rows with flag 0 ignored; py-motmetrics conventions, MOTP = mean 1 − IoU).
    Mot(MotArgs),
    /// Follow one target through a recorded sequence (the whole pipeline in lock-step) and score it.
    Follow(crate::follow::FollowArgs),
    /// The PETS09 following benchmark: every identity with ≥ 100 frames is a task; a table per method.
    Pets09(crate::follow::Pets09Args),
    /// The paper's OCL evaluation: 8 segments learned in order, the accuracy matrix and r-mEAcc.
    Ocl(crate::ocl::OclArgs),
    /// Score a recorded live run (`rpf record`, `rpf demo --record`) and draw its annotated video.
    Recording(crate::record::EvalRecordingArgs),
    /// Front/back at the hand-labelled PETS09 crops, as the tracks and the pose alone read them.
    Orientation(crate::orientation::OrientationArgs),
}

#[derive(Debug, Clone, clap::Args)]
pub struct MotArgs {
    #[arg(long)]
    pub gt: PathBuf,
    #[arg(long)]
    pub res: PathBuf,
    #[arg(long, default_value_t = 0.5)]
    pub iou: f64,
    /// One JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(which: EvalCommand) -> anyhow::Result<ExitCode> {
    match which {
        EvalCommand::Follow(a) => crate::follow::run_follow(a),
        EvalCommand::Pets09(a) => crate::follow::run_pets09(a),
        EvalCommand::Ocl(a) => crate::ocl::run(a),
        EvalCommand::Orientation(a) => crate::orientation::run(a),
        EvalCommand::Recording(a) => crate::record::eval_recording(a),
        EvalCommand::Mot(a) => {
            let m = evaluate(&read_mot_file(&a.gt)?, &read_mot_file(&a.res)?, a.iou);
            if a.json {
                println!("{}", serde_json::to_string(&m)?);
            } else {
                println!(
                    "{:>8} {:>8} {:>8} {:>8} {:>8} {:>6} {:>6} {:>6} {:>5} {:>4} {:>4} {:>4}",
                    "MOTA", "MOTP", "IDF1", "IDP", "IDR", "FP", "FN", "IDSW", "FRAG", "MT", "PT", "ML"
                );
                println!(
                    "{:>8.4} {:>8.4} {:>8.4} {:>8.4} {:>8.4} {:>6} {:>6} {:>6} {:>5} {:>4} {:>4} {:>4}",
                    m.mota, m.motp, m.idf1, m.idp, m.idr, m.fp, m.fn_, m.idsw, m.num_fragmentations, m.mostly_tracked, m.partially_tracked, m.mostly_lost
                );
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}
