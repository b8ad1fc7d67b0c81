//! The whole pipeline in one process, in lock-step: per frame perception (or a
//! detection file plus keypoints), tracking, ReID and — for `ocl` — a
//! configured number of trainer steps, weights handed to reid every few frames.
//! Same libraries as the services, no transport, fixed seeds: two runs give
//! the same result.

use std::time::Instant;

use rpf_perception::detector::PersonBox;
use rpf_perception::image::RgbImage;
use rpf_perception::{Perception, PerceptionConfig};
use rpf_proto::{BBox, Detections, LifecycleState, PersonDetection, Tracks};

use crate::following_metrics::FrameDecision;
use crate::frame_state::FrameState;
use crate::sequence_cache::{CachedFrame, SequenceCache};
use rpf_reid::part_features::PartFeatures;
use rpf_reid::patch::RgbView;
use rpf_reid::target_reid::TargetReid;
use rpf_reid::target_selection::InitialTarget;
use rpf_reid::ReidConfig;
use rpf_tracker::service::TrackerNode;
use rpf_tracker::TrackerConfig;
use rpf_trainer::online_trainer::OnlineTrainer;
use rpf_trainer::TrainerConfig;
use serde::Serialize;

rpf_proto::named_enum! {
    /// What follows the target: `--reid`.
    pub enum ReidMode ("--reid") {
        /// The tracker alone, locked on the first track (never recovers).
        None = "none",
        /// RPF-ReID with the pretrained extractor.
        Fixed = "fixed",
        /// RPF-ReID with the online-continual-learning trainer.
        Ocl = "ocl",
    }
}

#[derive(Debug, thiserror::Error)]
pub enum LockstepError {
    #[error("perception: {0}")]
    Perception(#[from] rpf_engines::EngineError),
    #[error("tracker: {0}")]
    Tracker(#[from] rpf_tracker::TrackerError),
    #[error("reid: {0}")]
    Reid(#[from] rpf_reid::target_reid::ReidError),
    #[error("trainer: {0}")]
    Trainer(#[from] rpf_trainer::online_trainer::TrainerError),
    #[error("frame {0}: {1}")]
    Frame(u64, String),
}

#[derive(Debug, Clone)]
pub struct FollowSetup {
    pub mode: ReidMode,
    pub tracker: TrackerConfig,
    pub perception: PerceptionConfig,
    pub reid: ReidConfig,
    pub trainer: TrainerConfig,
    /// Trainer steps per frame (fractions accumulate: 0.5 = one step every other frame).
    pub steps_per_frame: f64,
    /// Frames between handing the trainer's weights to reid.
    pub publish_every: u64,
    /// Where perception's and the pretrained extractor's per-frame results are cached (`None`: no cache).
    pub cache_dir: Option<std::path::PathBuf>,
}

/// What the pipeline says about one frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameOutput {
    pub target_track: Option<u64>,
    pub bbox: Option<BBox>,
    pub state: FrameState,
    pub confidence: f32,
    pub weights_version: u64,
    /// Every track of the frame: (id, box).
    pub tracks: Vec<(u64, BBox)>,
    /// Every person box the tracker was given.
    pub detections: Vec<BBox>,
    /// How reid decided (absent for the tracker alone and before the target is chosen).
    pub decision: Option<FrameDecision>,
}

impl FrameOutput {
    /// No target in this frame (not chosen yet).
    fn untargeted(tracks: &Tracks, detections: Vec<BBox>) -> FrameOutput {
        FrameOutput {
            target_track: None,
            bbox: None,
            state: FrameState::Initial,
            confidence: 0.0,
            weights_version: 0,
            tracks: track_boxes(tracks),
            detections,
            decision: None,
        }
    }
}

fn detection_boxes(d: &Detections) -> Vec<BBox> {
    d.persons.iter().map(|p| p.bbox).collect()
}

fn track_boxes(tracks: &Tracks) -> Vec<(u64, BBox)> {
    tracks.tracks.iter().map(|t| (t.id, t.bbox)).collect()
}

/// Milliseconds per stage, per frame.
#[derive(Debug, Clone, Default, Serialize)]
pub struct StageTimes {
    pub perception_ms: Vec<f64>,
    pub tracking_ms: Vec<f64>,
    pub reid_ms: Vec<f64>,
    pub ocl_step_ms: Vec<f64>,
    /// The trainer's steps where `ocl_step_ms` is not one timing per step
    /// (realtime: one figure from its steps per second); `None`: its length.
    pub ocl_steps: Option<u64>,
}

pub struct LockstepFollower {
    setup: FollowSetup,
    perception: Option<Perception>,
    tracker: TrackerNode,
    reid: Option<TargetReid>,
    trainer: Option<OnlineTrainer>,
    /// `--reid none`: the track locked on.
    locked: Option<u64>,
    step_credit: f64,
    stepped_since_publish: bool,
    pub times: StageTimes,
    /// The sequence's cache: complete tracks for every frame when it was read,
    /// being built (one frame per `process`) when it was not.
    cache: SequenceCache,
    /// The cache was read from disk (tracks for every frame are in it).
    cache_complete: bool,
    /// Describe (keypoints, parts, orientation) every person of every frame, target or not.
    describe_all: bool,
    /// Tracks read from the cache get their orientation here, so that the
    /// cache need not change with the orientation's settings.
    orientation: rpf_tracker::track_orientation::TrackOrientation,
}

/// The track the target is locked on at start: best IoU ≥ 0.5 with its labelled box.
pub fn lock_track(tracks: &Tracks, target: &BBox) -> Option<u64> {
    rpf_reid::target_selection::best_overlap(tracks.tracks.iter().map(|t| (t.id, &t.bbox)), target)
}

impl LockstepFollower {
    /// `needs_detector`: no detection file, so perception detects too.
    /// `cache`: `(key, frames)` of the sequence cache to use (see [`crate::sequence_cache`]), or `None`.
    pub fn new(setup: &FollowSetup, needs_detector: bool, cache: Option<(u64, usize)>) -> Result<LockstepFollower, LockstepError> {
        let loaded = match (&setup.cache_dir, cache) {
            (Some(dir), Some((key, frames))) => SequenceCache::load(dir, key, frames),
            _ => None,
        };
        let cache_complete = loaded.is_some();
        let cache = loaded.unwrap_or(SequenceCache { key: cache.map_or(0, |c| c.0), frames: vec![], dirty: false });
        let needs_keypoints = setup.mode != ReidMode::None;
        // A cache being built describes every frame (keypoints, parts, orientation), so it serves every method.
        let building = !cache_complete && setup.cache_dir.is_some() && cache.key != 0;
        let perception = (!cache_complete && (needs_detector || needs_keypoints || building)).then(|| Perception::load(&setup.perception)).transpose()?;
        let device = rpf_engines::torch::select_device();
        let reid = (setup.mode != ReidMode::None).then(|| TargetReid::new(&setup.reid, InitialTarget::TrackId(u64::MAX), device)).transpose()?;
        let trainer = (setup.mode == ReidMode::Ocl).then(|| OnlineTrainer::new(&setup.trainer, &setup.reid.model_spec(), device)).transpose()?;
        Ok(LockstepFollower {
            setup: setup.clone(),
            perception,
            tracker: TrackerNode::new(&setup.tracker)?,
            reid,
            trainer,
            locked: None,
            step_credit: 0.0,
            stepped_since_publish: false,
            times: StageTimes::default(),
            cache,
            cache_complete,
            describe_all: false,
            orientation: rpf_tracker::track_orientation::TrackOrientation::new(setup.tracker.orientation, setup.tracker.fps as f32),
        })
    }

    /// Every frame's persons get keypoints, parts and orientation (what an
    /// evaluation of those needs), not only once a target is chosen.
    pub fn describe_every_frame(&mut self) -> Result<(), LockstepError> {
        if self.perception.is_none() && !self.cache_complete {
            self.perception = Some(Perception::load(&self.setup.perception)?);
        }
        self.describe_all = true;
        Ok(())
    }

    /// The tracker's output for `frame` (cached or computed), nothing else.
    pub fn tracks(&mut self, frame: u64, image: Option<&RgbImage>, boxes: Option<&[PersonBox]>) -> Result<(Tracks, Vec<BBox>), LockstepError> {
        self.tracked(frame, image, boxes, None)
    }

    /// Whether `process` needs each frame's pixels: not when the cache holds
    /// the tracks and, for the fixed extractor, every frame's features.
    pub fn needs_images(&self) -> bool {
        match (self.cache_complete, self.setup.mode) {
            (false, _) => self.perception.is_some() || self.reid.is_some(),
            (true, ReidMode::None) => false,
            (true, ReidMode::Fixed) => self.cache.frames.iter().any(|f| f.features.is_none() && !f.tracks.tracks.is_empty()),
            (true, ReidMode::Ocl) => true,
        }
    }

    /// Writes the cache if it was built or extended in this run (the whole sequence must have been run).
    pub fn save_cache(&mut self, frames: usize) -> Result<Option<std::path::PathBuf>, rpf_runtime::state_file::StateFileError> {
        let Some(dir) = &self.setup.cache_dir else { return Ok(None) };
        let built = !self.cache_complete && self.cache.frames.len() >= frames && frames > 0;
        if !(built || (self.cache_complete && self.cache.dirty)) {
            return Ok(None);
        }
        self.cache.dirty = false;
        self.cache.save(dir).map(Some)
    }

    /// The tracker's output for `frame`: from the cache, or perception and the tracker (recorded into the cache being built).
    fn tracked(&mut self, frame: u64, image: Option<&RgbImage>, boxes: Option<&[PersonBox]>, init: Option<BBox>) -> Result<(Tracks, Vec<BBox>), LockstepError> {
        if self.cache_complete {
            let c = self.cache.frames.get(frame as usize).ok_or_else(|| LockstepError::Frame(frame, "beyond the sequence cache".into()))?;
            let mut tracks = c.tracks.clone();
            self.orientation.apply(&mut tracks);
            return Ok((tracks, c.detections.clone()));
        }
        let t0 = Instant::now();
        let (w, h) = image.map_or((0, 0), |i| (i.width, i.height));
        // Keypoints only matter to ReID, and only once there is a target; when
        // a cache is being built every frame is described, so it serves any task.
        let building = self.setup.cache_dir.is_some() && self.cache.frames.len() as u64 == frame;
        let describe = building || self.describe_all || self.reid.as_ref().is_some_and(|r| r.state() != LifecycleState::Initial || init.is_some());
        let detected;
        let boxes = match (boxes, &mut self.perception, image) {
            (None, Some(p), Some(img)) if !describe => {
                detected = p.detector.detect(img)?;
                Some(detected.as_slice())
            }
            _ => boxes,
        };
        let perception = if describe { self.perception.as_mut() } else { None };
        let detections = match (boxes, perception, image) {
            (Some(b), Some(p), Some(img)) => p.process_boxes(img, frame, b)?,
            (Some(b), _, _) => Detections {
                frame_seq: frame,
                image_width: w,
                image_height: h,
                persons: b
                    .iter()
                    .map(|b| PersonDetection {
                        bbox: BBox { x: b.x1, y: b.y1, w: b.x2 - b.x1, h: b.y2 - b.y1 },
                        score: b.score,
                        low_score: b.score < self.setup.perception.high_score,
                        ..Default::default()
                    })
                    .collect(),
            },
            (None, Some(p), Some(img)) => p.process(img, frame)?,
            _ => return Err(LockstepError::Frame(frame, "no detections and no image to detect on".into())),
        };
        let t1 = Instant::now();
        let tracks = self.tracker.process(&detections);
        self.times.perception_ms.push((t1 - t0).as_secs_f64() * 1e3);
        self.times.tracking_ms.push(t1.elapsed().as_secs_f64() * 1e3);
        let boxes = detection_boxes(&detections);
        if building {
            self.cache.frames.push(CachedFrame { tracks: tracks.clone(), detections: boxes.clone(), features: None });
        }
        Ok((tracks, boxes))
    }

    /// One frame. `boxes`: detections from a file (else perception detects);
    /// `init`: the target's labelled box while it is not locked yet.
    pub fn process(&mut self, frame: u64, image: Option<&RgbImage>, boxes: Option<&[PersonBox]>, init: Option<BBox>) -> Result<FrameOutput, LockstepError> {
        let (tracks, detection_boxes) = self.tracked(frame, image, boxes, init)?;
        let t2 = Instant::now();
        let Some(reid) = self.reid.as_mut() else {
            // The tracker alone: lock once, then follow that id.
            if self.locked.is_none() {
                self.locked = init.and_then(|b| lock_track(&tracks, &b));
            }
            let Some(locked) = self.locked else { return Ok(FrameOutput::untargeted(&tracks, detection_boxes)) };
            let t = tracks.tracks.iter().find(|t| t.id == locked);
            return Ok(FrameOutput {
                target_track: t.map(|t| t.id),
                bbox: t.map(|t| t.bbox),
                state: FrameState::Locked,
                confidence: t.map_or(0.0, |_| 1.0),
                weights_version: 0,
                tracks: track_boxes(&tracks),
                detections: detection_boxes,
                decision: None,
            });
        };
        if reid.state() == LifecycleState::Initial {
            match init.and_then(|b| lock_track(&tracks, &b)) {
                Some(id) => reid.set_initial_target(InitialTarget::TrackId(id)),
                None => return Ok(FrameOutput::untargeted(&tracks, detection_boxes)),
            }
        }
        // The pretrained extractor's features come from the cache when it has them.
        // Cached features are computed as for an unknown orientation (both halves) and
        // given this run's track orientations here, so they serve any orientation setting.
        let oriented = |f: &[PartFeatures]| -> Vec<PartFeatures> { f.iter().zip(&tracks.tracks).map(|(f, t)| f.for_orientation(t.orientation)).collect() };
        let cached = self.cache.frames.get_mut(frame as usize);
        let result = match (cached, reid.weights_version(), image) {
            (Some(CachedFrame { features: Some(f), .. }), 0, None) => {
                reid.process_features(frame, (tracks.image_width, tracks.image_height), &tracks.tracks, vec![], oriented(f), None)
            }
            (cached, version, Some(img)) => {
                let view = RgbView { width: img.width, height: img.height, data: &img.data };
                // The pretrained features double as the anchor's once trainer weights are in use.
                let anchor = match &cached {
                    Some(CachedFrame { features: Some(f), .. }) if version > 0 => Some(oriented(f)),
                    _ => None,
                };
                let (patches, feats) = match cached {
                    Some(CachedFrame { features: Some(f), .. }) if version == 0 && self.setup.mode == ReidMode::Fixed => (vec![], oriented(f)),
                    Some(c) if version == 0 => {
                        let unknown: Vec<rpf_proto::Track> =
                            tracks.tracks.iter().map(|t| rpf_proto::Track { orientation: rpf_proto::Orientation::Unknown, ..t.clone() }).collect();
                        let (p, f) = reid.frame_features(view, &unknown);
                        let feats = oriented(&f);
                        c.features = Some(f);
                        self.cache.dirty = true;
                        (p, feats)
                    }
                    _ => reid.frame_features(view, &tracks.tracks),
                };
                reid.process_features(frame, (img.width, img.height), &tracks.tracks, patches, feats, anchor)
            }
            _ => return Err(LockstepError::Frame(frame, "ReID needs the frame's pixels".into())),
        };
        let t3 = Instant::now();
        self.times.reid_ms.push((t3 - t2).as_secs_f64() * 1e3);
        if let Some(trainer) = self.trainer.as_mut() {
            if let Some(samples) = &result.samples {
                trainer.add_samples(samples);
            }
            self.step_credit += self.setup.steps_per_frame;
            while self.step_credit >= 1.0 {
                self.step_credit -= 1.0;
                let s = Instant::now();
                if trainer.step().is_some() {
                    self.stepped_since_publish = true;
                    self.times.ocl_step_ms.push(s.elapsed().as_secs_f64() * 1e3);
                }
            }
            if self.stepped_since_publish && (frame + 1).is_multiple_of(self.setup.publish_every.max(1)) {
                let w = trainer.export_weights();
                reid.apply_weights(&w)?;
                // Lock-step: the new weights are in use from the next frame on.
                reid.wait_for_weights();
                self.stepped_since_publish = false;
            }
        }
        let s = &result.state;
        let boxes = track_boxes(&tracks);
        Ok(FrameOutput {
            target_track: s.target_id,
            bbox: s.bbox,
            state: s.state.into(),
            confidence: s.confidence,
            weights_version: s.weights_version,
            decision: Some(FrameDecision::from_state(s, &boxes)),
            tracks: boxes,
            detections: detection_boxes,
        })
    }
}
