//! The tracker as a service: `Detections` in, `Tracks` out, one for one, with
//! the frame's capture time carried through.

use std::collections::HashMap;
use std::time::Instant;

use rpf_proto::pubsub::{Delivery, PubSubError, Publisher, Subscriber};
use rpf_proto::topics::{DETECTIONS, TRACKS};
use rpf_proto::{BBox, Detections, Track, Tracks};
use rpf_runtime::Service;

use crate::track_orientation::TrackOrientation;
use crate::{Detection, MultiTracker, TrackedObject, TrackerConfig, TrackerError};

/// Turns one frame's detections into tracker input. A box with a non-finite
/// value or no area is left out: the Kalman state would carry NaN (a 0 height
/// divides the aspect ratio) into every later frame of that track, and on to
/// the follower.
pub fn tracker_input(d: &Detections) -> Vec<Detection> {
    d.persons
        .iter()
        .enumerate()
        .map(|(i, p)| Detection { tlwh: [p.bbox.x as f64, p.bbox.y as f64, p.bbox.w as f64, p.bbox.h as f64], score: p.score as f64, index: i })
        .filter(usable)
        .collect()
}

fn usable(d: &Detection) -> bool {
    d.tlwh.iter().all(|v| v.is_finite()) && d.score.is_finite() && d.tlwh[2] > 0.0 && d.tlwh[3] > 0.0
}

/// Frame-to-frame state of the service around the tracker.
pub struct TrackerNode {
    tracker: MultiTracker,
    first_seen: HashMap<u64, u64>,
    orientation: TrackOrientation,
}

impl TrackerNode {
    pub fn new(config: &TrackerConfig) -> Result<Self, TrackerError> {
        Ok(TrackerNode {
            tracker: MultiTracker::from_config(config)?,
            first_seen: HashMap::new(),
            orientation: TrackOrientation::new(config.orientation, config.fps as f32),
        })
    }

    /// Tracks of one frame, each with the detection (keypoints, parts, orientation) it matched
    /// and the track's own orientation.
    pub fn process(&mut self, d: &Detections) -> Tracks {
        let out: Vec<TrackedObject> = self.tracker.update(&tracker_input(d));
        let tracks = out
            .iter()
            .map(|t| {
                let first = *self.first_seen.entry(t.id).or_insert(d.frame_seq);
                Track {
                    id: t.id,
                    bbox: BBox { x: t.tlwh[0] as f32, y: t.tlwh[1] as f32, w: t.tlwh[2] as f32, h: t.tlwh[3] as f32 },
                    age: (d.frame_seq - first) as u32,
                    detection: t.detection.and_then(|i| d.persons.get(i).cloned()).unwrap_or_default(),
                    ..Default::default()
                }
            })
            .collect();
        let mut tracks = Tracks { frame_seq: d.frame_seq, image_width: d.image_width, image_height: d.image_height, tracks };
        self.orientation.apply(&mut tracks);
        tracks
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error(transparent)]
    Tracker(#[from] TrackerError),
    #[error(transparent)]
    PubSub(#[from] PubSubError),
}

/// Publishes `Tracks` for every `Detections` until shutdown.
pub async fn run(service: &Service, config: &TrackerConfig) -> Result<(), ServiceError> {
    let mut node = TrackerNode::new(config)?;
    // The input last: once the tracker is seen subscribed, its output is declared too.
    let publ = Publisher::declare(&service.session, &service.keys, TRACKS, &service.stats).await?;
    let sub = Subscriber::declare(&service.session, &service.keys, DETECTIONS, Delivery::All(32), &service.stats).await?;
    let mut shutdown = service.shutdown.clone();
    tracing::info!(algorithm = %config.algorithm, preset = %config.preset, "tracker running");
    loop {
        let received = tokio::select! {
            _ = shutdown.wait() => return Ok(()),
            r = sub.recv() => r?,
        };
        let started = Instant::now();
        let tracks = node.process(&received.msg);
        publ.put_with_seq(&tracks, received.msg.frame_seq, received.header.capture_ns).await?;
        service.stats.record_processing(started.elapsed());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rpf_proto::PersonDetection;

    #[test]
    fn non_finite_or_empty_boxes_never_reach_the_tracker() {
        let person = |x: f32, w: f32, h: f32, score: f32| PersonDetection { bbox: BBox { x, y: 10.0, w, h }, score, ..Default::default() };
        let d = Detections {
            frame_seq: 0,
            image_width: 640,
            image_height: 360,
            persons: vec![
                person(f32::NAN, 20.0, 40.0, 0.9),
                person(10.0, 20.0, 40.0, 0.9),
                person(10.0, f32::INFINITY, 40.0, 0.9),
                person(10.0, 20.0, 0.0, 0.9),
                person(10.0, 20.0, 40.0, f32::NAN),
                person(300.0, 20.0, 40.0, 0.8),
            ],
        };
        let input = tracker_input(&d);
        assert_eq!(input.iter().map(|d| d.index).collect::<Vec<_>>(), vec![1, 5], "indices still name the caller's detections");
        let mut node = TrackerNode::new(&TrackerConfig::default()).unwrap();
        for seq in 0..5 {
            let t = node.process(&Detections { frame_seq: seq, ..d.clone() });
            assert!(t.tracks.iter().all(|t| [t.bbox.x, t.bbox.y, t.bbox.w, t.bbox.h].iter().all(|v| v.is_finite())), "{t:?}");
        }
    }
}
