//! `rpf demo`: `rpf launch` of the whole pipeline on the demo video, with a
//! live monitor. Services that do not exist yet are named and skipped.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use tokio::sync::mpsc;

use crate::launch::{self, LaunchArgs};
use crate::monitor::{render, Monitor};

#[derive(Debug, Clone, clap::Args)]
pub struct DemoArgs {
    /// Input video.
    #[arg(long, default_value = "../shared/data/demo/zed_following.mp4")]
    pub video: PathBuf,
    #[arg(long, default_value = "demo")]
    pub robot: String,
    /// Endpoint of the demo's own router.
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    pub router: String,
    /// Service config file.
    #[arg(long, default_value = "configs/rpf.toml")]
    pub config: PathBuf,
    /// Loop the video until Ctrl-C.
    #[arg(long = "loop")]
    pub loop_playback: bool,
    /// Stop the camera after this many frames.
    #[arg(long)]
    pub max_frames: Option<u64>,
    /// Seconds between monitor tables.
    #[arg(long, default_value_t = 2.0)]
    pub interval: f64,
}

pub async fn run(args: DemoArgs, log: &str) -> anyhow::Result<ExitCode> {
    if !args.video.is_file() {
        anyhow::bail!("demo video {} not found (is ../shared beside the repo? or pass --video)", args.video.display());
    }
    launch::check_config(&args.config)?;
    let mut camera = format!("camera=--source {} --pace realtime", shlex::try_quote(&args.video.display().to_string())?);
    if args.loop_playback {
        camera += " --loop";
    }
    if let Some(n) = args.max_frames {
        camera += &format!(" --max-frames {n}");
    }
    let launch_args = LaunchArgs {
        services: rpf_proto::topics::SERVICES.map(String::from).to_vec(),
        robot: args.robot.clone(),
        config: args.config.clone(),
        router: args.router.clone(),
        no_router: false,
        // A demo is a new following session: the trainer starts from the pretrained weights.
        extra: vec![camera, "trainer=--fresh".into()],
    };
    let children = launch::plan(&launch_args, log)?;
    let (tx, rx) = mpsc::unbounded_channel();
    let printer = launch::print_events(rx);
    let stop = launch::stop_on_signal();
    // The demo ends when the camera has played the video.
    let pipeline = tokio::spawn(launch::run_plan(children, Some(args.router.clone()), stop, tx, Some("camera".into())));

    launch::wait_for_tcp(&args.router, Duration::from_secs(15)).await?;
    let session = rpf_proto::session::ZenohArgs::client_of(&args.router).open().await?;
    let monitor = Monitor::start(&session, rpf_proto::Keys::new(&args.robot)?).await?;
    let mut ticker = tokio::time::interval(Duration::from_secs_f64(args.interval.max(0.2)));
    ticker.tick().await;
    while !pipeline.is_finished() {
        ticker.tick().await;
        println!("{}", render(&monitor.snapshot(&session).await));
    }
    let report = pipeline.await??;
    let _ = printer.await;
    let last = monitor.snapshot(&session).await;
    let _ = session.close().await;
    let frames = last.topics.iter().find(|t| t.key.ends_with("/camera/frames")).map_or(0, |t| t.messages);
    println!("demo: {frames} frames of {} went through the pipeline", args.video.display());
    let missing = report.missing();
    if !missing.is_empty() {
        println!("demo: not implemented yet, so not in this run: {}", missing.join(", "));
    }
    Ok(ExitCode::SUCCESS)
}
