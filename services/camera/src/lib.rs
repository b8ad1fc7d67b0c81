//! The camera service: reads frames from a source and publishes them on
//! `rpf/<robot>/camera/frames`, each with a sequence number and capture time.
//!
//! - [`source`]: video files and V4L2 cameras (through ffmpeg), MOTChallenge
//!   image folders, plain image folders;
//! - [`pacing`]: the recorded frame rate, or as fast as subscribers take frames;
//! - [`encoding`]: JPEG or raw RGB on the wire (JPEG files pass through unchanged).

pub mod config;
pub mod encoding;
pub mod pacing;
pub mod source;

use std::time::{Duration, Instant};

use rpf_proto::pubsub::Publisher;
use rpf_proto::topics::{Qos, FRAMES};
use rpf_runtime::Service;

pub use config::{CameraConfig, FrameEncoding, Pace};
pub use source::{open_source, FrameSource, Pixels, SourceError, SourceFrame, SourceInfo, SourceSpec};

#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    #[error(transparent)]
    Source(#[from] SourceError),
    #[error(transparent)]
    Publish(#[from] rpf_proto::pubsub::PubSubError),
    #[error("frame {index} of {source_name}")]
    Encode {
        source_name: String,
        index: u64,
        #[source]
        source: rpf_imaging::encoding::PixelError,
    },
}

/// What a finished run did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunSummary {
    pub published: u64,
    pub interrupted: bool,
}

/// Opens the source `config.source` names; fails naming it when it cannot be read.
pub fn open_configured_source(config: &CameraConfig) -> Result<Box<dyn FrameSource>, SourceError> {
    open_source(&SourceSpec::parse(&config.source)?, config)
}

/// Publishes frames from `source` until it ends (or forever when looping) or
/// shutdown is requested.
pub async fn run(service: &Service, config: &CameraConfig, source: Box<dyn FrameSource>) -> Result<RunSummary, CameraError> {
    let info = source.info().clone();
    tracing::info!(source = %info.description, width = info.width, height = info.height, fps = info.fps,
        frames = ?info.frames, pace = ?config.pace, encoding = ?config.encoding, "camera source opened");

    // Frames as fast as subscribers take them need a publisher that waits for them.
    let qos = match config.pace {
        Pace::Realtime => Qos::Realtime,
        Pace::Max => Qos::Reliable,
    };
    let publisher = Publisher::declare_with_qos(&service.session, &service.keys, FRAMES, qos, &service.stats).await?;
    if config.wait_for_subscribers_s > 0.0 {
        let ok = publisher.wait_for_subscribers(Duration::from_secs_f64(config.wait_for_subscribers_s)).await?;
        if !ok {
            tracing::warn!(waited_s = config.wait_for_subscribers_s, "no subscriber appeared; publishing anyway");
        }
    }

    let mut frames = source::spawn_reader(source, config.loop_playback, config.max_frames);
    let mut pacer = pacing::Pacer::new(config.pace, config.fps.unwrap_or(info.fps), info.live);
    let mut shutdown = service.shutdown.clone();
    let mut seq = 0u64;
    loop {
        let next = tokio::select! {
            _ = shutdown.wait() => return Ok(RunSummary { published: seq, interrupted: true }),
            f = frames.recv() => f,
        };
        let Some(next) = next else { break };
        let frame = next?;
        pacer.wait(frame.index_in_run).await;
        let started = Instant::now();
        let capture_ns = rpf_proto::now_ns();
        let msg = encoding::to_message(frame, seq, &info.description, config)?;
        publisher.put_with_seq(&msg, seq, capture_ns).await?;
        service.stats.record_processing(started.elapsed());
        seq += 1;
    }
    tracing::info!(published = seq, "camera source finished");
    Ok(RunSummary { published: seq, interrupted: false })
}
