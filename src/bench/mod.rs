//! `rpf bench …`: benchmarks that print a table, and with `--json` one JSON
//! object as their last line. Figures are medians over repeats.

mod imaging;
mod perception;
mod pipeline;
mod reid;
mod tracker;
mod trainer;
mod transport;

use std::process::ExitCode;

#[derive(Debug, clap::Subcommand)]
pub enum BenchCommand {
    /// 768×576 frames through zenoh on loopback (router + publisher + subscriber), raw and JPEG.
    Transport(transport::TransportArgs),
    /// ms per frame of person detection and per person of keypoints, at 640×360 and 768×576.
    Perception(perception::PerceptionBenchArgs),
    /// ms of the frame path's resamplers (letterbox, keypoint crop, ReID patch) against their plain forms, on PETS09.
    Imaging(imaging::ImagingBenchArgs),
    /// ms of OSNet feature maps for 1/4/8 patches (libtorch fp32 and bf16, ONNX Runtime, PyTorch peer), ridge µs.
    Reid(reid::ReidBenchArgs),
    /// µs per frame of ByteTrack, SORT and OC-SORT over a MOT detection file.
    Tracker(tracker::TrackerBenchArgs),
    /// The deployed services on the demo video and PETS09 with OCL running: ms per stage, Hz, steps/s, peak memory.
    Pipeline(pipeline::PipelineBenchArgs),
    /// Training steps/s at batch 64 (rpf and the PyTorch peer), memory-update µs per sample.
    Trainer(trainer::TrainerBenchArgs),
}

pub async fn run(which: BenchCommand) -> anyhow::Result<ExitCode> {
    match which {
        BenchCommand::Transport(a) => transport::run(a).await,
        BenchCommand::Tracker(a) => tracker::run(a),
        BenchCommand::Perception(a) => perception::run(a),
        BenchCommand::Imaging(a) => imaging::run(a),
        BenchCommand::Reid(a) => reid::run(a),
        BenchCommand::Trainer(a) => trainer::run(a),
        BenchCommand::Pipeline(a) => pipeline::run(a).await,
    }
}

/// A loopback TCP endpoint nobody listens on right now.
pub fn free_tcp_endpoint() -> anyhow::Result<String> {
    let l = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok(format!("tcp/127.0.0.1:{}", l.local_addr()?.port()))
}

pub fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}
