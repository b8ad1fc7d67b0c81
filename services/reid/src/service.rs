//! RPF-ReID as a service. Tracks arrive after their frame; the frame's pixels
//! are kept for a short while by sequence number and decoded only when its
//! tracks come. A `TargetState` goes out for every `Tracks`; samples go to the
//! trainer on learning frames; trainer weights are taken between frames and
//! never hold a frame up (a bad update is logged and the old weights stay).

use std::collections::BTreeMap;
use std::time::Instant;

use rpf_proto::pubsub::{Delivery, PubSubError, Publisher, Subscriber};
use rpf_proto::topics::{FRAMES, SAMPLES, TARGET, TRACKS, WEIGHTS};
use rpf_proto::Frame;
use rpf_runtime::Service;

use crate::patch::RgbView;
use crate::target_reid::TargetReid;

/// Frames kept waiting for their tracks.
const FRAME_BUFFER: usize = 32;

#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error(transparent)]
    PubSub(#[from] PubSubError),
}

pub async fn run(service: &Service, reid: &mut TargetReid) -> Result<(), ServiceError> {
    let (s, k, st) = (&service.session, &service.keys, &service.stats);
    let frames = Subscriber::declare(s, k, FRAMES, Delivery::All(FRAME_BUFFER), st).await?;
    let tracks = Subscriber::declare(s, k, TRACKS, Delivery::All(32), st).await?;
    let weights = Subscriber::declare(s, k, WEIGHTS, Delivery::KeepNewest(1), st).await?;
    let target_pub = Publisher::declare(s, k, TARGET, st).await?;
    let samples_pub = Publisher::declare(s, k, SAMPLES, st).await?;
    let mut buffer: BTreeMap<u64, Frame> = BTreeMap::new();
    let mut shutdown = service.shutdown.clone();
    tracing::info!(weights_version = reid.weights_version(), "reid running (pretrained weights until a trainer publishes)");
    loop {
        tokio::select! {
            _ = shutdown.wait() => return Ok(()),
            f = frames.recv() => {
                let f = f?;
                buffer.insert(f.msg.seq, f.msg);
                while buffer.len() > FRAME_BUFFER {
                    buffer.pop_first();
                }
            }
            w = weights.recv() => {
                let w = w?;
                if w.msg.version == reid.weights_version() {
                    // The latched topic repeats the newest version to late joiners.
                    continue;
                }
                match reid.apply_weights(&w.msg) {
                    Ok(()) => tracing::info!(version = w.msg.version, "applied trainer weights"),
                    Err(e) => {
                        weights.counters().count_dropped(1);
                        tracing::warn!(error = %e, "kept the weights in use");
                    }
                }
            }
            t = tracks.recv() => {
                let t = t?;
                let started = Instant::now();
                let seq = t.msg.frame_seq;
                // Frames published before the tracks may still be in flight.
                let mut frame = buffer.remove(&seq);
                if frame.is_none() {
                    while let Ok(Some(f)) = frames.recv_timeout(std::time::Duration::from_millis(50)).await {
                        let fseq = f.msg.seq;
                        if fseq == seq { frame = Some(f.msg); break; }
                        buffer.insert(fseq, f.msg);
                        if fseq > seq { break; }
                    }
                }
                let Some(frame) = frame else {
                    tracks.counters().count_dropped(1);
                    tracing::warn!(seq, "no frame for these tracks; skipped");
                    continue;
                };
                buffer.retain(|s, _| *s > seq);
                let rgb = match rpf_camera::encoding::frame_rgb(&frame) {
                    Ok(rgb) => rgb,
                    Err(reason) => {
                        frames.counters().count_decode_error();
                        tracing::warn!(seq, %reason, "frame does not decode; skipped");
                        continue;
                    }
                };
                let view = RgbView { width: frame.width, height: frame.height, data: &rgb };
                let result = tokio::task::block_in_place(|| reid.process(seq, view, &t.msg.tracks));
                target_pub.put_with_seq(&result.state, seq, t.header.capture_ns).await?;
                if let Some(samples) = result.samples {
                    samples_pub.put_with_seq(&samples, seq, t.header.capture_ns).await?;
                }
                service.stats.record_processing(started.elapsed());
            }
        }
    }
}
