//! A track's orientation: the pose's per-frame reading, the track's motion,
//! and time.
//!
//! - **pose**: perception's orientation of the matched detection, signed
//!   (+ front, − back) by its confidence (`rpf_perception::orientation`);
//! - **motion**: a person walking towards the camera shows their front, one
//!   walking away their back, and that needs no appearance at all. Towards the
//!   camera the box grows and its foot point moves down the image; the cue is
//!   (Δ foot y + Δ height) / height per second over the last `motion_window`
//!   matched frames, full at `approach_full` and nothing below a tenth of it
//!   (sideways walking, a robot keeping its distance). Off by default
//!   (`approach_full = 0`): see [`OrientationParams::default`];
//! - **time**: orientation changes slowly, so the track keeps an exponential
//!   mean of the frame votes (weight `smoothing` for the newest, more for a
//!   confident one: a clear view of a turn is not delayed; the first
//!   vote sets it, so a new track is not "unknown" while the mean ramps up).
//!   Frames with no vote leave it alone.
//!
//! The track says [`Orientation::Unknown`] while the mean is below
//! `min_confidence`: the cues disagree or there were none.

use std::collections::{HashMap, VecDeque};

use rpf_proto::{BBox, Orientation};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OrientationParams {
    /// Weight of the newest frame's vote in the track's mean.
    pub smoothing: f32,
    /// Matched frames the motion cue looks back over.
    pub motion_window: usize,
    /// Approach rate (box heights per second) at which motion is fully confident; 0 turns the motion cue off.
    pub approach_full: f32,
    /// Below this the track's orientation is unknown.
    pub min_confidence: f32,
}

impl Default for OrientationParams {
    fn default() -> Self {
        // Motion off: on the labelled PETS09 crops it gained one crop on the design set and lost one
        // on the held-out set (README, "Orientation"), and on a moving robot the box's growth is the
        // robot's own motion as much as the person's.
        OrientationParams { smoothing: 0.3, motion_window: 5, approach_full: 0.0, min_confidence: 0.2 }
    }
}

#[derive(Debug, Clone, Default)]
struct TrackState {
    /// The signed mean of the votes (+ front).
    mean: f32,
    /// A vote has been cast (the first one sets the mean: no ramp up from "unknown").
    voted: bool,
    /// (frame, foot y, height) of the last matched frames.
    history: VecDeque<(u64, f32, f32)>,
}

/// Orientation of every live track.
#[derive(Debug, Clone, Default)]
pub struct TrackOrientation {
    params: OrientationParams,
    fps: f32,
    tracks: HashMap<u64, TrackState>,
}

/// One track's orientation in one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrientationEstimate {
    pub orientation: Orientation,
    pub confidence: f32,
    /// The motion cue of this frame, signed (+ towards the camera), if any.
    pub motion: Option<f32>,
}

fn signed(o: Orientation, confidence: f32) -> Option<f32> {
    match o {
        Orientation::Front => Some(confidence),
        Orientation::Back => Some(-confidence),
        Orientation::Unknown => None,
    }
}

impl TrackOrientation {
    pub fn new(params: OrientationParams, fps: f32) -> Self {
        TrackOrientation { params, fps: fps.max(1e-3), tracks: HashMap::new() }
    }

    /// One track in one frame: its box, and its matched detection's orientation (`None`: no detection matched).
    pub fn update(&mut self, id: u64, frame: u64, bbox: &BBox, pose: Option<(Orientation, f32)>) -> OrientationEstimate {
        let p = self.params;
        let fps = self.fps;
        let s = self.tracks.entry(id).or_default();
        let mut motion = None;
        if pose.is_some() && p.approach_full > 0.0 {
            s.history.push_back((frame, bbox.y + bbox.h, bbox.h));
            while s.history.len() > p.motion_window.max(2) {
                s.history.pop_front();
            }
            if let (Some(&(f0, y0, h0)), Some(&(f1, y1, h1))) = (s.history.front(), s.history.back()) {
                if f1 > f0 && h1 > 0.0 {
                    let seconds = (f1 - f0) as f32 / fps;
                    let rate = ((y1 - y0) + (h1 - h0)) / h1 / seconds;
                    if rate.abs() >= 0.1 * p.approach_full {
                        motion = Some((rate / p.approach_full).clamp(-1.0, 1.0));
                    }
                }
            }
        }
        let votes: Vec<f32> = [pose.and_then(|(o, c)| signed(o, c)), motion].into_iter().flatten().collect();
        if !votes.is_empty() {
            let vote = votes.iter().sum::<f32>() / votes.len() as f32;
            // A confident vote counts for more than a doubtful one.
            let weight = p.smoothing.max(vote.abs()).min(1.0);
            s.mean = if s.voted { s.mean + weight * (vote - s.mean) } else { vote };
            s.voted = true;
        }
        let m = s.mean;
        let orientation = if m.abs() < p.min_confidence {
            Orientation::Unknown
        } else if m > 0.0 {
            Orientation::Front
        } else {
            Orientation::Back
        };
        OrientationEstimate { orientation, confidence: m.abs().min(1.0), motion }
    }

    /// Every track of a frame: sets its `orientation` from its detection, its box and its past.
    /// Tracks without a matched detection in this frame have a default (empty) detection box.
    pub fn apply(&mut self, tracks: &mut rpf_proto::Tracks) {
        for t in &mut tracks.tracks {
            let matched = t.detection.bbox.w > 0.0;
            // A pose carried over from an earlier frame is not a new look at the person.
            let observed = matched && t.detection.keypoint_status != rpf_proto::KeypointStatus::Reused;
            let pose = observed.then_some((t.detection.orientation, t.detection.orientation_confidence));
            let o = self.update(t.id, tracks.frame_seq, &t.bbox, pose);
            t.orientation = o.orientation;
            t.orientation_confidence = o.confidence;
        }
        if self.tracks.len() > 256 {
            let live: Vec<u64> = tracks.tracks.iter().map(|t| t.id).collect();
            self.retain(&live);
        }
    }

    /// Forget tracks not in `live`.
    pub fn retain(&mut self, live: &[u64]) {
        self.tracks.retain(|id, _| live.contains(id));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn b(y: f32, h: f32) -> BBox {
        BBox { x: 0.0, y, w: h / 2.0, h }
    }

    #[test]
    fn a_person_walking_towards_the_camera_turns_front_without_any_pose() {
        let motion = OrientationParams { approach_full: 0.5, ..Default::default() };
        let mut t = TrackOrientation::new(motion, 10.0);
        let mut last = None;
        for f in 0..10u64 {
            // Growing by 2 px and moving down by 3 px a frame at 100 px: 0.5 heights a second.
            let h = 100.0 + 2.0 * f as f32;
            last = Some(t.update(1, f, &b(3.0 * f as f32, h), Some((Orientation::Unknown, 0.0))));
        }
        let e = last.unwrap();
        assert_eq!(e.orientation, Orientation::Front, "{e:?}");
        assert!(e.motion.unwrap() > 0.5);
        // Walking away: back.
        let mut t = TrackOrientation::new(motion, 10.0);
        for f in 0..10u64 {
            let h = 120.0 - 2.0 * f as f32;
            last = Some(t.update(1, f, &b(100.0 - 3.0 * f as f32, h), Some((Orientation::Unknown, 0.0))));
        }
        assert_eq!(last.unwrap().orientation, Orientation::Back);
        // The default leaves motion out.
        let mut t = TrackOrientation::new(OrientationParams::default(), 10.0);
        for f in 0..10u64 {
            last = Some(t.update(1, f, &b(3.0 * f as f32, 100.0 + 2.0 * f as f32), Some((Orientation::Unknown, 0.0))));
        }
        assert_eq!((last.unwrap().orientation, last.unwrap().motion), (Orientation::Unknown, None));
    }

    #[test]
    fn a_doubtful_contrary_frame_does_not_flip_a_settled_track_but_a_clear_one_does() {
        let mut t = TrackOrientation::new(OrientationParams::default(), 10.0);
        for f in 0..10u64 {
            t.update(1, f, &b(0.0, 100.0), Some((Orientation::Back, 0.9)));
        }
        let e = t.update(1, 10, &b(0.0, 100.0), Some((Orientation::Front, 0.3)));
        assert_eq!(e.orientation, Orientation::Back, "{e:?}");
        // The person turned and the pose shows it clearly: the track follows at once.
        let e = t.update(1, 11, &b(0.0, 100.0), Some((Orientation::Front, 0.95)));
        assert_eq!(e.orientation, Orientation::Front, "{e:?}");
        // A standing person whose pose says little: unknown.
        let e = t.update(2, 0, &b(0.0, 100.0), Some((Orientation::Unknown, 0.1)));
        assert_eq!(e.orientation, Orientation::Unknown);
        let e = t.update(3, 0, &b(0.0, 100.0), Some((Orientation::Front, 0.1)));
        assert_eq!(e.orientation, Orientation::Unknown, "{e:?}");
    }

    #[test]
    fn a_carried_pose_is_not_counted_as_a_new_look() {
        let track = |status: rpf_proto::KeypointStatus, o: Orientation, c: f32| rpf_proto::Track {
            id: 7,
            bbox: b(0.0, 100.0),
            detection: rpf_proto::PersonDetection {
                bbox: b(0.0, 100.0),
                keypoint_status: status,
                orientation: o,
                orientation_confidence: c,
                ..Default::default()
            },
            ..Default::default()
        };
        let frame = |seq: u64, t: rpf_proto::Track| rpf_proto::Tracks { frame_seq: seq, tracks: vec![t], ..Default::default() };
        let mut t = TrackOrientation::new(OrientationParams::default(), 10.0);
        let mut f = frame(0, track(rpf_proto::KeypointStatus::Computed, Orientation::Front, 0.5));
        t.apply(&mut f);
        let settled = f.tracks[0].orientation_confidence;
        // The same pose carried to the next frames does not make the track more certain…
        for seq in 1..3 {
            let mut f = frame(seq, track(rpf_proto::KeypointStatus::Reused, Orientation::Front, 0.5));
            t.apply(&mut f);
            assert_eq!((f.tracks[0].orientation, f.tracks[0].orientation_confidence), (Orientation::Front, settled));
        }
        // …while a computed one is a new look and moves the mean.
        let mut f = frame(3, track(rpf_proto::KeypointStatus::Computed, Orientation::Front, 0.9));
        t.apply(&mut f);
        assert!(f.tracks[0].orientation_confidence > settled);
    }
}
