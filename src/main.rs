//! `rpf`: the command-line tool of the rpf person-following stack. A thin
//! CLI: each subcommand's work is in the `rpf` library (src/lib.rs).

use rpf::{bench, demo, detect, doctor, eval, launch, monitor, record, router, track, view};

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "rpf", version, about = "rpf: robot person following with online continual-learning ReID")]
struct Cli {
    /// Log filter (RUST_LOG overrides).
    #[arg(long, global = true, default_value = "info")]
    log: String,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a zenoh router (one per host; services connect to it).
    Router(router::RouterArgs),
    /// Start a router and a set of services as child processes; restart crashed ones.
    Launch(launch::LaunchArgs),
    /// The whole pipeline on the demo video, with a live monitor.
    Demo(demo::DemoArgs),
    /// Live services, per-topic rate, bandwidth, latency and decode errors; or echo a topic.
    Monitor(monitor::MonitorArgs),
    /// A live web page (localhost) of the camera with every track, the target, confidence, trainer and services.
    View(view::ViewArgs),
    /// Record a robot's topics into an MCAP file (JSON messages with JSON Schema; Foxglove opens it).
    Record(record::RecordArgs),
    /// Publish a recording again, at its recorded pace or as fast as possible.
    Replay(record::ReplayArgs),
    /// Benchmarks that print tables (and one JSON object with --json).
    Bench {
        #[command(subcommand)]
        which: bench::BenchCommand,
    },
    /// Run the person detector over a video, MOT folder or image folder; write MOT detection lines.
    Detect(detect::DetectArgs),
    /// Run a tracker over a MOTChallenge detection file (offline; for evaluation and parity checks).
    Track(track::TrackArgs),
    /// Evaluations: following (`follow`, `pets09`, `recording`), online learning (`ocl`), orientation, and MOT metrics (`mot`).
    Eval {
        #[command(subcommand)]
        which: eval::EvalCommand,
    },
    /// Check that ONNX Runtime, libtorch, ffmpeg and the models are usable.
    Doctor(doctor::DoctorArgs),
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> ExitCode {
    let cli = Cli::parse();
    rpf_runtime::init_tracing(&cli.log);
    // Lock-step evaluation and the benches train in this process.
    rpf_engines::torch::keep_freed_memory();
    let result = match cli.command {
        Command::Router(a) => router::run(a).await,
        Command::Launch(a) => launch::run_cli(a, &cli.log).await,
        Command::Demo(a) => demo::run(a, &cli.log).await,
        Command::Monitor(a) => monitor::run(a).await,
        Command::View(a) => view::run(a).await,
        Command::Record(a) => record::record(a).await,
        Command::Replay(a) => record::replay(a).await,
        Command::Bench { which } => bench::run(which).await,
        Command::Doctor(a) => doctor::run(a),
        Command::Track(a) => track::run(a),
        Command::Detect(a) => detect::run(a),
        Command::Eval { which } => eval::run(which),
    };
    let code = match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("rpf: {e:#}");
            ExitCode::FAILURE
        }
    };
    // Without the C exit handlers, which race zenoh's runtime threads (rpf_runtime::exit_process says how).
    rpf_runtime::exit_process(code)
}
