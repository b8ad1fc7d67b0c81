//! OC-SORT (Cao et al. 2023; github.com/noahcao/OC_SORT), SORT made
//! observation-centric:
//!
//! - observation-centric re-update (ORU): when a lost track is matched again,
//!   its filter is rolled back to when it was lost and re-run over a virtual
//!   trajectory interpolated between the last and the new observation;
//! - observation-centric momentum (OCM): the association cost adds the
//!   agreement between a track's observed direction of motion and the direction
//!   to each detection (weight `inertia`);
//! - observation-centric recovery (OCR): detections and tracks left over are
//!   matched a second time against the tracks' last observations.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::geometry::{iou_matrix, tlbr_to_tlwh, tlwh_to_tlbr};
use crate::kalman::{tlbr_to_xysr, XysrKalman};
use crate::sort::match_iou;
use crate::{Detection, TrackedObject};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OcSortParams {
    /// Detections above this score are associated; lower ones are ignored.
    pub det_thresh: f64,
    pub max_age: u32,
    pub min_hits: u32,
    pub iou_threshold: f64,
    /// Frames back the motion direction is measured over.
    pub delta_t: u32,
    /// Weight of the direction-consistency term.
    pub inertia: f64,
}

impl Default for OcSortParams {
    /// OC-SORT's MOT17 settings.
    fn default() -> Self {
        OcSortParams { det_thresh: 0.6, max_age: 30, min_hits: 3, iou_threshold: 0.3, delta_t: 3, inertia: 0.2 }
    }
}

/// A track's filter and observation history as they were when it was last seen (OC-SORT's re-update).
type FrozenState = (XysrKalman, Vec<Option<[f64; 4]>>);

/// A Kalman filter that remembers its observations for ORU.
#[derive(Debug, Clone)]
struct OruKalman {
    kf: XysrKalman,
    history: Vec<Option<[f64; 4]>>,
    observed: bool,
    frozen: Option<Box<FrozenState>>,
}

impl OruKalman {
    fn new(tlbr: [f64; 4]) -> Self {
        OruKalman { kf: XysrKalman::new(tlbr), history: Vec::new(), observed: false, frozen: None }
    }

    fn update(&mut self, z: Option<[f64; 4]>) {
        self.history.push(z);
        let Some(z) = z else {
            if self.observed {
                self.frozen = Some(Box::new((self.kf.clone(), self.history.clone())));
            }
            self.observed = false;
            return;
        };
        if !self.observed {
            self.re_update();
        }
        self.observed = true;
        self.kf.update(z);
    }

    /// Back to the filter as it was when observations stopped, then forward
    /// over boxes interpolated (in cx, cy, w, h) up to the new observation.
    fn re_update(&mut self) {
        let Some(frozen) = self.frozen.take() else { return };
        let new_history = std::mem::take(&mut self.history);
        let (kf, mut saved_history) = *frozen;
        self.kf = kf;
        saved_history.pop();
        self.history = saved_history;
        let seen: Vec<usize> = new_history.iter().enumerate().filter(|(_, z)| z.is_some()).map(|(i, _)| i).collect();
        if seen.len() < 2 {
            return;
        }
        let (i1, i2) = (seen[seen.len() - 2], seen[seen.len() - 1]);
        let (b1, b2) = (new_history[i1].expect("seen"), new_history[i2].expect("seen"));
        let wh = |b: [f64; 4]| ((b[2] * b[3]).sqrt(), (b[2] / b[3]).sqrt());
        let ((w1, h1), (w2, h2)) = (wh(b1), wh(b2));
        let gap = (i2 - i1) as f64;
        let (dx, dy, dw, dh) = ((b2[0] - b1[0]) / gap, (b2[1] - b1[1]) / gap, (w2 - w1) / gap, (h2 - h1) / gap);
        let steps = i2 - i1;
        for i in 0..steps {
            let k = (i + 1) as f64;
            let (w, h) = (w1 + k * dw, h1 + k * dh);
            let z = [b1[0] + k * dx, b1[1] + k * dy, w * h, w / h];
            self.history.push(Some(z));
            self.kf.update(z);
            if i + 1 != steps {
                self.kf.predict();
            }
        }
    }
}

#[derive(Debug, Clone)]
struct OcTrack {
    id: u64,
    kf: OruKalman,
    time_since_update: u32,
    hit_streak: u32,
    age: u32,
    /// Observed boxes `[x1, y1, x2, y2, score]` by track age.
    observations: BTreeMap<u32, [f64; 5]>,
    last_observation: Option<[f64; 5]>,
    /// Unit direction (dy, dx) of observed motion.
    velocity: Option<[f64; 2]>,
    detection: Option<usize>,
}

fn centre(b: &[f64]) -> (f64, f64) {
    ((b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0)
}

/// Unit (dy, dx) from `a` to `b`.
fn direction(a: &[f64], b: &[f64]) -> [f64; 2] {
    let ((x1, y1), (x2, y2)) = (centre(a), centre(b));
    let norm = ((y2 - y1).powi(2) + (x2 - x1).powi(2)).sqrt() + 1e-6;
    [(y2 - y1) / norm, (x2 - x1) / norm]
}

impl OcTrack {
    fn observe(&mut self, det: [f64; 5], delta_t: u32, index: usize) {
        if let Some(last) = self.last_observation {
            let previous = (1..=delta_t).rev().find_map(|dt| self.age.checked_sub(dt).and_then(|a| self.observations.get(&a))).copied().unwrap_or(last);
            self.velocity = Some(direction(&previous, &det));
        }
        self.last_observation = Some(det);
        self.observations.insert(self.age, det);
        self.time_since_update = 0;
        self.hit_streak += 1;
        self.kf.update(Some(tlbr_to_xysr([det[0], det[1], det[2], det[3]])));
        self.detection = Some(index);
    }

    /// The observation `delta_t` frames back (or the closest before it, or the newest).
    fn previous_observation(&self, delta_t: u32) -> Option<[f64; 5]> {
        if self.observations.is_empty() {
            return None;
        }
        (1..=delta_t)
            .rev()
            .find_map(|dt| self.age.checked_sub(dt).and_then(|a| self.observations.get(&a)))
            .or_else(|| self.observations.values().next_back())
            .copied()
    }
}

#[derive(Debug, Clone)]
pub struct OcSort {
    params: OcSortParams,
    tracks: Vec<OcTrack>,
    frame_count: u32,
    next_id: u64,
}

impl OcSort {
    pub fn new(params: OcSortParams) -> OcSort {
        OcSort { params, tracks: Vec::new(), frame_count: 0, next_id: 0 }
    }

    pub fn update(&mut self, detections: &[Detection]) -> Vec<TrackedObject> {
        self.frame_count += 1;
        let p = self.params;
        let dets: Vec<&Detection> = detections.iter().filter(|d| d.score > p.det_thresh).collect();
        let det_boxes: Vec<[f64; 4]> = dets.iter().map(|d| tlwh_to_tlbr(d.tlwh)).collect();
        for t in &mut self.tracks {
            let x = &mut t.kf.kf.x;
            if x[6] + x[2] <= 0.0 {
                x[6] = 0.0;
            }
            t.kf.kf.predict();
            t.age += 1;
            if t.time_since_update > 0 {
                t.hit_streak = 0;
            }
            t.time_since_update += 1;
            t.detection = None;
        }
        self.tracks.retain(|t| t.kf.kf.tlbr().iter().all(|v| v.is_finite()));
        let trk_boxes: Vec<[f64; 4]> = self.tracks.iter().map(|t| t.kf.kf.tlbr()).collect();
        let (n, m) = (dets.len(), self.tracks.len());

        // First round: IoU plus direction consistency (OCM).
        let ious = iou_matrix(&det_boxes, &trk_boxes, false);
        let mut cost = ious.clone();
        for (j, t) in self.tracks.iter().enumerate() {
            let (Some(v), Some(prev)) = (t.velocity, t.previous_observation(p.delta_t)) else { continue };
            for (i, d) in det_boxes.iter().enumerate() {
                let dir = direction(&prev, d);
                let cos = (v[1] * dir[1] + v[0] * dir[0]).clamp(-1.0, 1.0);
                let angle = (std::f64::consts::FRAC_PI_2 - cos.acos().abs()) / std::f64::consts::PI;
                cost[i * m + j] += angle * p.inertia * dets[i].score;
            }
        }
        let mut det_used = vec![false; n];
        let mut trk_used = vec![false; m];
        let first: Vec<(usize, usize)> = if n > 0 && m > 0 {
            let neg: Vec<f64> = cost.iter().map(|v| -v).collect();
            rpf_assignment::solve(&neg, n, m)
                .into_iter()
                .enumerate()
                .filter_map(|(r, c)| c.map(|c| (r, c)))
                .filter(|(r, c)| ious[r * m + c] >= p.iou_threshold)
                .collect()
        } else {
            vec![]
        };
        for (d, t) in first {
            det_used[d] = true;
            trk_used[t] = true;
            let b = det_boxes[d];
            self.tracks[t].observe([b[0], b[1], b[2], b[3], dets[d].score], p.delta_t, dets[d].index);
        }

        // Second round (OCR): leftovers against the tracks' last observations.
        let left_d: Vec<usize> = (0..n).filter(|d| !det_used[*d]).collect();
        let left_t: Vec<usize> = (0..m).filter(|t| !trk_used[*t] && self.tracks[*t].last_observation.is_some()).collect();
        if !left_d.is_empty() && !left_t.is_empty() {
            let lb: Vec<[f64; 4]> = left_d.iter().map(|d| det_boxes[*d]).collect();
            let tb: Vec<[f64; 4]> = left_t
                .iter()
                .map(|t| {
                    let o = self.tracks[*t].last_observation.expect("filtered");
                    [o[0], o[1], o[2], o[3]]
                })
                .collect();
            let ious = iou_matrix(&lb, &tb, false);
            for (a, b) in match_iou(&ious, lb.len(), tb.len(), p.iou_threshold) {
                let (d, t) = (left_d[a], left_t[b]);
                det_used[d] = true;
                trk_used[t] = true;
                let bx = det_boxes[d];
                self.tracks[t].observe([bx[0], bx[1], bx[2], bx[3], dets[d].score], p.delta_t, dets[d].index);
            }
        }
        for (t, used) in trk_used.iter().enumerate() {
            if !used {
                self.tracks[t].kf.update(None);
            }
        }
        for d in (0..n).filter(|d| !det_used[*d]) {
            self.tracks.push(OcTrack {
                id: self.next_id,
                kf: OruKalman::new(det_boxes[d]),
                time_since_update: 0,
                hit_streak: 0,
                age: 0,
                observations: BTreeMap::new(),
                last_observation: None,
                velocity: None,
                detection: Some(dets[d].index),
            });
            self.next_id += 1;
        }
        let frame = self.frame_count;
        let mut out = Vec::new();
        for t in self.tracks.iter().rev() {
            let tlbr = match t.last_observation {
                Some(o) => [o[0], o[1], o[2], o[3]],
                None => t.kf.kf.tlbr(),
            };
            if t.time_since_update < 1 && (t.hit_streak >= p.min_hits || frame <= p.min_hits) {
                let score = t.last_observation.map_or(0.0, |o| o[4]);
                out.push(TrackedObject { id: t.id + 1, tlwh: tlbr_to_tlwh(tlbr), score, detection: t.detection });
            }
        }
        self.tracks.retain(|t| t.time_since_update <= p.max_age);
        out
    }
}
