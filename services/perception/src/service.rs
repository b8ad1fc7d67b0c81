//! Perception as a service: the newest frame in, `Detections` out. It never
//! holds the camera back: frames that arrive while one is processed are
//! replaced by newer ones (keep-newest) and counted as dropped; a frame whose
//! pixels do not decode to its stated size is counted and skipped.

use std::time::Instant;

use rpf_proto::pubsub::{Delivery, PubSubError, Publisher, Subscriber};
use rpf_proto::topics::{DETECTIONS, FRAMES};
use rpf_runtime::Service;

use crate::detection_file::DetectionFile;
use crate::{Perception, RgbImage};

#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error(transparent)]
    PubSub(#[from] PubSubError),
    #[error(transparent)]
    Engine(#[from] rpf_engines::EngineError),
}

/// `boxes`: a detection file to describe instead of running the detector.
pub async fn run(service: &Service, perception: &mut Perception, boxes: Option<&DetectionFile>) -> Result<(), ServiceError> {
    // The input last: once perception is seen subscribed, everything it needs is declared.
    let publ = Publisher::declare(&service.session, &service.keys, DETECTIONS, &service.stats).await?;
    let sub = Subscriber::declare(&service.session, &service.keys, FRAMES, Delivery::KeepNewest(1), &service.stats).await?;
    let mut shutdown = service.shutdown.clone();
    let mut last_seq: Option<u64> = None;
    tracing::info!(detector = %perception.config.detector_model, input = ?perception.detector.input_size(), runs_at = ?perception.detector.mode(), "perception running");
    loop {
        let received = tokio::select! {
            _ = shutdown.wait() => return Ok(()),
            r = sub.recv() => r?,
        };
        let frame = &received.msg;
        if let Some(prev) = last_seq {
            if frame.seq > prev + 1 {
                sub.counters().count_dropped(frame.seq - prev - 1);
            }
        }
        last_seq = Some(frame.seq);
        let started = Instant::now();
        let img = match RgbImage::from_frame(frame) {
            Ok(img) => img,
            Err(e) => {
                sub.counters().count_decode_error();
                tracing::warn!(key = %sub.key(), seq = frame.seq, reason = %rpf_runtime::ErrorChain(&e), "skipped a frame");
                continue;
            }
        };
        let detections = {
            let _span = tracing::debug_span!("perceive", seq = frame.seq).entered();
            tokio::task::block_in_place(|| match boxes {
                Some(file) => perception.process_boxes(&img, frame.seq, file.boxes(frame.seq)),
                None => perception.process(&img, frame.seq),
            })?
        };
        publ.put_with_seq(&detections, frame.seq, received.header.capture_ns).await?;
        service.stats.record_processing(started.elapsed());
    }
}
