//! SORT (Bewley et al. 2016; github.com/abewley/sort): a Kalman filter per
//! track over (cx, cy, area, aspect), Hungarian matching on IoU, tracks
//! reported after `min_hits` consecutive matches and dropped after `max_age`
//! frames unmatched.

use serde::{Deserialize, Serialize};

use crate::geometry::{iou_matrix, tlbr_to_tlwh, tlwh_to_tlbr};
use crate::kalman::{tlbr_to_xysr, XysrKalman};
use crate::{Detection, TrackedObject};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SortParams {
    /// Frames a track survives unmatched.
    pub max_age: u32,
    /// Consecutive matches before a track is reported.
    pub min_hits: u32,
    /// Minimum IoU of a match.
    pub iou_threshold: f64,
}

impl Default for SortParams {
    /// SORT's published defaults.
    fn default() -> Self {
        SortParams { max_age: 1, min_hits: 3, iou_threshold: 0.3 }
    }
}

#[derive(Debug, Clone)]
struct SortTrack {
    id: u64,
    kf: XysrKalman,
    time_since_update: u32,
    hit_streak: u32,
    detection: Option<usize>,
}

#[derive(Debug, Clone)]
pub struct Sort {
    params: SortParams,
    tracks: Vec<SortTrack>,
    frame_count: u32,
    next_id: u64,
}

/// Matches detections (rows) to predicted boxes (cols) on `-IoU`, keeping pairs with
/// IoU ≥ threshold; the unique-overlap shortcut of the reference is implied by optimality.
pub(crate) fn match_iou(cost_iou: &[f64], rows: usize, cols: usize, threshold: f64) -> Vec<(usize, usize)> {
    if rows == 0 || cols == 0 {
        return vec![];
    }
    let neg: Vec<f64> = cost_iou.iter().map(|v| -v).collect();
    rpf_assignment::solve(&neg, rows, cols)
        .into_iter()
        .enumerate()
        .filter_map(|(r, c)| c.map(|c| (r, c)))
        .filter(|(r, c)| cost_iou[r * cols + c] >= threshold)
        .collect()
}

impl Sort {
    pub fn new(params: SortParams) -> Sort {
        Sort { params, tracks: Vec::new(), frame_count: 0, next_id: 0 }
    }

    pub fn update(&mut self, detections: &[Detection]) -> Vec<TrackedObject> {
        self.frame_count += 1;
        for t in &mut self.tracks {
            if t.kf.x[6] + t.kf.x[2] <= 0.0 {
                t.kf.x[6] = 0.0;
            }
            t.kf.predict();
            if t.time_since_update > 0 {
                t.hit_streak = 0;
            }
            t.time_since_update += 1;
            t.detection = None;
        }
        self.tracks.retain(|t| t.kf.tlbr().iter().all(|v| v.is_finite()));
        let det_boxes: Vec<[f64; 4]> = detections.iter().map(|d| tlwh_to_tlbr(d.tlwh)).collect();
        let trk_boxes: Vec<[f64; 4]> = self.tracks.iter().map(|t| t.kf.tlbr()).collect();
        let ious = iou_matrix(&det_boxes, &trk_boxes, false);
        let matches = match_iou(&ious, det_boxes.len(), trk_boxes.len(), self.params.iou_threshold);
        let mut det_used = vec![false; detections.len()];
        for &(d, t) in &matches {
            det_used[d] = true;
            let tr = &mut self.tracks[t];
            tr.time_since_update = 0;
            tr.hit_streak += 1;
            tr.kf.update(tlbr_to_xysr(det_boxes[d]));
            tr.detection = Some(detections[d].index);
        }
        for (d, det) in detections.iter().enumerate() {
            if !det_used[d] {
                self.tracks.push(SortTrack {
                    id: self.next_id,
                    kf: XysrKalman::new(det_boxes[d]),
                    time_since_update: 0,
                    hit_streak: 0,
                    detection: Some(det.index),
                });
                self.next_id += 1;
            }
        }
        let p = self.params;
        let frame = self.frame_count;
        let mut out = Vec::new();
        for t in self.tracks.iter().rev() {
            if t.time_since_update < 1 && (t.hit_streak >= p.min_hits || frame <= p.min_hits) {
                let score = t.detection.map_or(0.0, |i| detections.iter().find(|d| d.index == i).map_or(0.0, |d| d.score));
                out.push(TrackedObject { id: t.id + 1, tlwh: tlbr_to_tlwh(t.kf.tlbr()), score, detection: t.detection });
            }
        }
        self.tracks.retain(|t| t.time_since_update <= p.max_age);
        out
    }
}
