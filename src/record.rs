//! `rpf record` and `rpf replay`: the topics of a run in an MCAP file, and
//! back onto zenoh (`rpf_recording`).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use rpf_proto::session::ZenohArgs;
use rpf_proto::Keys;
use rpf_recording::{Pace, RecordingReader, ReplayOptions};

#[derive(Debug, Clone, clap::Args)]
pub struct RecordArgs {
    #[arg(long, default_value = "robot")]
    pub robot: String,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// The MCAP file to write.
    #[arg(long, short)]
    pub out: PathBuf,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Stop after this many messages.
    #[arg(long)]
    pub count: Option<u64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PaceArg {
    /// At the pace it was recorded.
    Recorded,
    /// As fast as the subscribers take it (nothing dropped).
    Fast,
}

#[derive(Debug, Clone, clap::Args)]
pub struct ReplayArgs {
    /// The MCAP file `rpf record` (or `rpf demo --record`) wrote.
    pub recording: PathBuf,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    #[arg(long, value_enum, default_value = "recorded")]
    pub pace: PaceArg,
    /// Publish under this robot name instead of the recorded one.
    #[arg(long)]
    pub robot: Option<String>,
    /// Only these topics (comma-separated `service/topic`, e.g. `camera/frames`): replaying
    /// the camera alone feeds a live pipeline with a recorded run's frames.
    #[arg(long, value_delimiter = ',')]
    pub topics: Vec<String>,
    /// Before the first message, wait up to this many seconds until every replayed key
    /// has a subscriber (what is published before a subscriber is declared is not delivered).
    #[arg(long, value_name = "S")]
    pub wait_for_subscribers: Option<f64>,
}

pub async fn record(args: RecordArgs) -> anyhow::Result<ExitCode> {
    let keys = Keys::new(&args.robot)?;
    let session = args.zenoh.open().await?;
    let recorder = rpf_recording::Recorder::start(&session, &keys, &args.out).await?;
    eprintln!("record: recording {} into {}", keys.all_topics(), args.out.display());
    let mut shutdown = rpf_runtime::Shutdown::install();
    let deadline = args.duration.map(|s| tokio::time::Instant::now() + Duration::from_secs_f64(s.max(0.0)));
    let mut poll = tokio::time::interval(Duration::from_millis(50));
    loop {
        tokio::select! {
            _ = shutdown.wait() => break,
            _ = poll.tick() => {
                if args.count.is_some_and(|n| recorder.received() >= n) || deadline.is_some_and(|d| tokio::time::Instant::now() >= d) {
                    break;
                }
            }
        }
    }
    let report = recorder.finish().await?;
    let _ = session.close().await;
    println!("record: {} messages in {} ({} samples not rpf messages, left out)", report.messages, args.out.display(), report.skipped);
    Ok(ExitCode::SUCCESS)
}

pub async fn replay(args: ReplayArgs) -> anyhow::Result<ExitCode> {
    if let Some(r) = &args.robot {
        Keys::new(r)?;
    }
    let reader = RecordingReader::open(&args.recording)?;
    let session = args.zenoh.open().await?;
    let options = ReplayOptions {
        pace: match args.pace {
            PaceArg::Recorded => Pace::Recorded,
            PaceArg::Fast => Pace::Fast,
        },
        wait_for_subscribers: args.wait_for_subscribers.map(|s| Duration::from_secs_f64(s.max(0.0))),
        robot: args.robot.clone(),
        topics: args.topics.clone(),
    };
    let report = rpf_recording::replay(&session, &reader, &options).await.with_context(|| format!("replaying {}", args.recording.display()))?;
    // Let the last messages leave before the session closes.
    let _ = session.close().await;
    println!(
        "replay: {} messages on {} keys in {:.1} s ({:.1} s recorded{})",
        report.messages,
        report.per_key.len(),
        report.wall_s,
        report.recorded_s,
        if options.pace == Pace::Recorded { format!(", at most {:.1} ms late", report.max_lag_ms) } else { String::new() }
    );
    for (key, n) in &report.per_key {
        println!("replay:   {key}: {n}");
    }
    Ok(ExitCode::SUCCESS)
}

#[derive(Debug, Clone, clap::Args)]
pub struct EvalRecordingArgs {
    /// The MCAP file of a run (`rpf record`, `rpf demo --record`).
    #[arg(long)]
    pub recording: PathBuf,
    /// The target's labels (OCLReID labels.txt): the run is scored like `rpf eval follow`.
    #[arg(long)]
    pub labels: Option<PathBuf>,
    /// Service config of the run (δ_sw, δ_reid for the plot).
    #[arg(long, default_value = "configs/rpf.toml")]
    pub config: PathBuf,
    #[arg(long, default_value = "out/recording")]
    pub out: PathBuf,
    /// Skip the annotated video (drawn from the recorded camera frames otherwise).
    #[arg(long)]
    pub no_video: bool,
}

/// `rpf eval recording`: the outputs `rpf demo` writes, from a recording of any live
/// run, the annotated video drawn on the recorded frames (a live camera cannot be
/// read twice).
pub fn eval_recording(args: EvalRecordingArgs) -> anyhow::Result<ExitCode> {
    let reader = RecordingReader::open(&args.recording)?;
    let record = crate::realtime::RunRecord::from_recording(&reader)?;
    let frames = record.camera_frames();
    println!(
        "recording: {frames} frames in {}; reid said where the target is in {} of them; the follower commanded {}",
        args.recording.display(),
        record.targets.len(),
        record.commands.len()
    );
    let outputs = crate::demo::Outputs {
        what: "recording",
        title: format!("rpf recording: {}", args.recording.display()),
        labels: args.labels.clone(),
        out: &args.out,
        config: &args.config,
        video: (!args.no_video).then_some(crate::realtime::VideoFrames::Recording(&reader)),
    };
    crate::demo::write_outputs(&record, frames, &outputs)?;
    Ok(ExitCode::SUCCESS)
}
