//! ByteTrack, faithful to the reference implementation
//! (github.com/ifzhang/ByteTrack, `yolox/tracker/byte_tracker.py`), including
//! its quirks, so that its output can be reproduced:
//!
//! 1. high-score detections (> `track_thresh`) are matched to tracked and lost
//!    tracks (all Kalman-predicted) on IoU cost fused with the detection score;
//! 2. tracked tracks left over are matched to low-score detections
//!    (`low_thresh` < score < `track_thresh`) on plain IoU; the rest become lost;
//! 3. unconfirmed tracks (one frame old, not predicted) are matched to the high
//!    detections left over; unmatched unconfirmed tracks are removed;
//! 4. remaining high detections above `new_track_thresh` start tracks (confirmed
//!    at once only on the first frame);
//! 5. lost tracks older than the buffer are removed — one frame late, as in the
//!    reference, where they stay in the lost list until the next update;
//!    duplicates between tracked and lost tracks (IoU > 0.85) keep the older one.

use std::collections::HashSet;

use rpf_assignment::assign_with_limit;

use crate::geometry::{iou, iou_matrix, tlwh_to_tlbr};
use crate::kalman::{Cov8, Mean8, XyahKalman};
use crate::{Detection, TrackedObject};

/// ByteTrack's thresholds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ByteTrackParams {
    /// High/low split of detections.
    pub track_thresh: f64,
    /// Detections at or below this are ignored.
    pub low_thresh: f64,
    /// Score needed to start a track.
    pub new_track_thresh: f64,
    /// Cost limits (1 − IoU, fused with the score where `fuse_score`).
    pub match_thresh: f64,
    pub second_match_thresh: f64,
    pub unconfirmed_match_thresh: f64,
    /// Frames a lost track is kept (already scaled by frame rate).
    pub max_time_lost: u32,
    /// Fuse detection scores into the IoU cost (reference: on, except for MOT20).
    pub fuse_score: bool,
    /// Inclusive-pixel IoU (cython_bbox), as the reference.
    pub iou_plus_one: bool,
}

impl ByteTrackParams {
    /// The reference's `tools/demo_track.py` settings at `fps`.
    pub fn reference(fps: f64) -> Self {
        ByteTrackParams {
            track_thresh: 0.5,
            low_thresh: 0.1,
            new_track_thresh: 0.6,
            match_thresh: 0.8,
            second_match_thresh: 0.5,
            unconfirmed_match_thresh: 0.7,
            max_time_lost: buffer_frames(30, fps),
            fuse_score: true,
            iou_plus_one: true,
        }
    }

    /// The OCLReID authors' settings (lost tracks kept 10 frames).
    pub fn oclreid() -> Self {
        ByteTrackParams {
            track_thresh: 0.6,
            low_thresh: 0.1,
            new_track_thresh: 0.7,
            match_thresh: 0.9,
            second_match_thresh: 0.5,
            unconfirmed_match_thresh: 0.7,
            max_time_lost: 10,
            fuse_score: true,
            iou_plus_one: true,
        }
    }
}

/// The reference's `int(frame_rate / 30.0 * track_buffer)`.
pub fn buffer_frames(track_buffer: u32, fps: f64) -> u32 {
    (fps / 30.0 * track_buffer as f64) as u32
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    Tracked,
    Lost,
    Removed,
}

#[derive(Debug, Clone)]
struct STrack {
    id: u64,
    mean: Mean8,
    cov: Cov8,
    state: State,
    is_activated: bool,
    score: f64,
    frame_id: u32,
    start_frame: u32,
    /// Index of the detection matched in the current frame.
    detection: Option<usize>,
}

impl STrack {
    fn tlwh(&self) -> [f64; 4] {
        let w = self.mean[2] * self.mean[3];
        [self.mean[0] - w / 2.0, self.mean[1] - self.mean[3] / 2.0, w, self.mean[3]]
    }
    fn tlbr(&self) -> [f64; 4] {
        tlwh_to_tlbr(self.tlwh())
    }
}

fn xyah(tlwh: [f64; 4]) -> [f64; 4] {
    [tlwh[0] + tlwh[2] / 2.0, tlwh[1] + tlwh[3] / 2.0, tlwh[2] / tlwh[3], tlwh[3]]
}

/// ByteTrack state across frames.
#[derive(Debug, Clone)]
pub struct ByteTrack {
    params: ByteTrackParams,
    kf: XyahKalman,
    frame_id: u32,
    next_id: u64,
    /// All tracks ever started; the lists below index into it.
    tracks: Vec<STrack>,
    tracked: Vec<usize>,
    lost: Vec<usize>,
    removed: HashSet<usize>,
}

/// Union keeping `a`'s order, then `b`'s new entries (`joint_stracks`).
fn joint(a: &[usize], b: &[usize]) -> Vec<usize> {
    let mut out = a.to_vec();
    for x in b {
        if !out.contains(x) {
            out.push(*x);
        }
    }
    out
}

impl ByteTrack {
    pub fn new(params: ByteTrackParams) -> Self {
        ByteTrack {
            params,
            kf: XyahKalman::default(),
            frame_id: 0,
            next_id: 0,
            tracks: Vec::new(),
            tracked: Vec::new(),
            lost: Vec::new(),
            removed: HashSet::new(),
        }
    }

    fn cost(&self, tracks: &[usize], dets: &[[f64; 4]], scores: Option<&[f64]>) -> Vec<f64> {
        let tb: Vec<[f64; 4]> = tracks.iter().map(|t| self.tracks[*t].tlbr()).collect();
        let ious = iou_matrix(&tb, dets, self.params.iou_plus_one);
        let m = dets.len();
        ious.iter()
            .enumerate()
            .map(|(k, iou)| match scores {
                Some(s) => 1.0 - iou * s[k % m],
                None => 1.0 - iou,
            })
            .collect()
    }

    fn update_track(&mut self, t: usize, det: &Detection) {
        let frame = self.frame_id;
        let tr = &mut self.tracks[t];
        self.kf.update(&mut tr.mean, &mut tr.cov, xyah(det.tlwh));
        tr.state = State::Tracked;
        tr.is_activated = true;
        tr.score = det.score;
        tr.frame_id = frame;
        tr.detection = Some(det.index);
    }

    /// A matched track: a tracked one is updated (`activated`), a lost one re-activated (`refound`).
    fn take_match(&mut self, t: usize, det: &Detection, activated: &mut Vec<usize>, refound: &mut Vec<usize>) {
        if self.tracks[t].state == State::Tracked {
            activated.push(t);
        } else {
            refound.push(t);
        }
        self.update_track(t, det);
    }

    /// One frame. Returns the confirmed tracks updated in this frame.
    pub fn update(&mut self, detections: &[Detection]) -> Vec<TrackedObject> {
        self.frame_id += 1;
        let p = self.params;
        for t in &mut self.tracks {
            t.detection = None;
        }
        let high: Vec<&Detection> = detections.iter().filter(|d| d.score > p.track_thresh).collect();
        let second: Vec<&Detection> = detections.iter().filter(|d| d.score > p.low_thresh && d.score < p.track_thresh).collect();

        let (unconfirmed, confirmed): (Vec<usize>, Vec<usize>) = self.tracked.iter().partition(|t| !self.tracks[**t].is_activated);

        // Step 2: first association, high-score detections, all predicted tracks.
        let pool = joint(&confirmed, &self.lost);
        for &t in &pool {
            let tr = &mut self.tracks[t];
            if tr.state != State::Tracked {
                tr.mean[7] = 0.0;
            }
            self.kf.predict(&mut tr.mean, &mut tr.cov);
        }
        let high_boxes: Vec<[f64; 4]> = high.iter().map(|d| tlwh_to_tlbr(d.tlwh)).collect();
        let high_scores: Vec<f64> = high.iter().map(|d| d.score).collect();
        let cost = self.cost(&pool, &high_boxes, p.fuse_score.then_some(&high_scores[..]));
        let first = assign_with_limit(&cost, pool.len(), high.len(), p.match_thresh);
        let mut activated = Vec::new();
        let mut refound = Vec::new();
        for &(ti, di) in &first.matches {
            self.take_match(pool[ti], high[di], &mut activated, &mut refound);
        }

        // Step 3: second association, low-score detections, still-tracked leftovers.
        let r_tracked: Vec<usize> = first.unmatched_rows.iter().map(|i| pool[*i]).filter(|t| self.tracks[*t].state == State::Tracked).collect();
        let second_boxes: Vec<[f64; 4]> = second.iter().map(|d| tlwh_to_tlbr(d.tlwh)).collect();
        let cost = self.cost(&r_tracked, &second_boxes, None);
        let second_round = assign_with_limit(&cost, r_tracked.len(), second.len(), p.second_match_thresh);
        for &(ti, di) in &second_round.matches {
            self.take_match(r_tracked[ti], second[di], &mut activated, &mut refound);
        }
        let mut newly_lost = Vec::new();
        for &ti in &second_round.unmatched_rows {
            let t = r_tracked[ti];
            if self.tracks[t].state != State::Lost {
                self.tracks[t].state = State::Lost;
                newly_lost.push(t);
            }
        }

        // Unconfirmed tracks against the high detections left over.
        let left: Vec<&Detection> = first.unmatched_cols.iter().map(|i| high[*i]).collect();
        let left_boxes: Vec<[f64; 4]> = left.iter().map(|d| tlwh_to_tlbr(d.tlwh)).collect();
        let left_scores: Vec<f64> = left.iter().map(|d| d.score).collect();
        let cost = self.cost(&unconfirmed, &left_boxes, p.fuse_score.then_some(&left_scores[..]));
        let third = assign_with_limit(&cost, unconfirmed.len(), left.len(), p.unconfirmed_match_thresh);
        for &(ti, di) in &third.matches {
            let t = unconfirmed[ti];
            self.update_track(t, left[di]);
            activated.push(t);
        }
        let mut newly_removed = Vec::new();
        for &ti in &third.unmatched_rows {
            let t = unconfirmed[ti];
            self.tracks[t].state = State::Removed;
            newly_removed.push(t);
        }

        // Step 4: new tracks.
        for &di in &third.unmatched_cols {
            let det = left[di];
            if det.score < p.new_track_thresh {
                continue;
            }
            self.next_id += 1;
            let (mean, cov) = self.kf.initiate(xyah(det.tlwh));
            self.tracks.push(STrack {
                id: self.next_id,
                mean,
                cov,
                state: State::Tracked,
                is_activated: self.frame_id == 1,
                score: det.score,
                frame_id: self.frame_id,
                start_frame: self.frame_id,
                detection: Some(det.index),
            });
            activated.push(self.tracks.len() - 1);
        }

        // Step 5: lost-track timeouts and list bookkeeping, in the reference's order.
        for &t in &self.lost {
            if self.frame_id - self.tracks[t].frame_id > p.max_time_lost {
                self.tracks[t].state = State::Removed;
                newly_removed.push(t);
            }
        }
        let still: Vec<usize> = self.tracked.iter().copied().filter(|t| self.tracks[*t].state == State::Tracked).collect();
        self.tracked = joint(&joint(&still, &activated), &refound);
        let mut lost: Vec<usize> = self.lost.iter().copied().filter(|t| !self.tracked.contains(t)).collect();
        lost.extend(newly_lost);
        lost.retain(|t| !self.removed.contains(t));
        self.removed.extend(newly_removed);
        self.lost = lost;
        self.remove_duplicates();

        self.tracked
            .iter()
            .map(|t| &self.tracks[*t])
            .filter(|t| t.is_activated)
            .map(|t| TrackedObject { id: t.id, tlwh: t.tlwh(), score: t.score, detection: t.detection })
            .collect()
    }

    /// Tracked/lost pairs closer than 0.15 IoU distance: drop the younger.
    fn remove_duplicates(&mut self) {
        let mut dup_tracked = HashSet::new();
        let mut dup_lost = HashSet::new();
        for (i, &a) in self.tracked.iter().enumerate() {
            for (j, &b) in self.lost.iter().enumerate() {
                let (ta, tb) = (&self.tracks[a], &self.tracks[b]);
                if 1.0 - iou(ta.tlbr(), tb.tlbr(), self.params.iou_plus_one) < 0.15 {
                    if ta.frame_id - ta.start_frame > tb.frame_id - tb.start_frame {
                        dup_lost.insert(j);
                    } else {
                        dup_tracked.insert(i);
                    }
                }
            }
        }
        let keep =
            |list: &[usize], dups: &HashSet<usize>| -> Vec<usize> { list.iter().enumerate().filter(|(i, _)| !dups.contains(i)).map(|(_, t)| *t).collect() };
        self.tracked = keep(&self.tracked, &dup_tracked);
        self.lost = keep(&self.lost, &dup_lost);
    }
}
