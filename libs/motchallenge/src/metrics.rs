//! CLEAR-MOT and identity metrics, following py-motmetrics 1.4
//! (`compare_to_groundtruth(gt, res, 'iou', distth=0.5)` + `MOTAccumulator`):
//!
//! - distance = 1 − IoU (no +1 pixel convention), pairs with distance > 0.5 cannot match;
//! - per frame, each object's last correspondence is kept first when still
//!   valid; the rest are assigned with the most valid pairs at the least total
//!   distance; an object assigned to another hypothesis than its last one is an
//!   ID switch;
//! - IDF1 from the global one-to-one identity assignment that maximises the
//!   number of frames where a gt id and a result id overlap (IoU ≥ 0.5).
//!
//! Ground-truth rows whose flag (7th column) is 0 are ignored. MOTP is reported
//! as py-motmetrics does: the mean distance (1 − IoU) of matched pairs.

use std::collections::{BTreeMap, BTreeSet, HashMap};

use serde::Serialize;

use crate::format::MotRow;

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MotMetrics {
    pub num_frames: usize,
    pub num_objects: usize,
    pub num_predictions: usize,
    pub num_unique_objects: usize,
    pub num_matches: usize,
    pub idsw: usize,
    pub fp: usize,
    #[serde(rename = "fn")]
    pub fn_: usize,
    pub num_fragmentations: usize,
    pub mostly_tracked: usize,
    pub partially_tracked: usize,
    pub mostly_lost: usize,
    pub mota: f64,
    pub motp: f64,
    pub idf1: f64,
    pub idp: f64,
    pub idr: f64,
    pub idtp: usize,
    pub idfp: usize,
    pub idfn: usize,
}

/// IoU of two `x,y,w,h` boxes.
pub fn iou(a: &MotRow, b: &MotRow) -> f64 {
    let iw = (a.x + a.w).min(b.x + b.w) - a.x.max(b.x);
    let ih = (a.y + a.h).min(b.y + b.h) - a.y.max(b.y);
    if iw <= 0.0 || ih <= 0.0 {
        return 0.0;
    }
    let inter = iw * ih;
    let union = a.w * a.h + b.w * b.h - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Event {
    Match,
    Switch,
    Miss,
}

/// Scores `res` against `gt` (flag-0 gt rows ignored) with IoU threshold `iou_threshold`.
pub fn evaluate(gt: &[MotRow], res: &[MotRow], iou_threshold: f64) -> MotMetrics {
    let max_dist = 1.0 - iou_threshold;
    let mut gt_by_frame: BTreeMap<u32, Vec<&MotRow>> = BTreeMap::new();
    for r in gt.iter().filter(|r| r.score != 0.0) {
        gt_by_frame.entry(r.frame).or_default().push(r);
    }
    let mut res_by_frame: BTreeMap<u32, Vec<&MotRow>> = BTreeMap::new();
    for r in res {
        res_by_frame.entry(r.frame).or_default().push(r);
    }
    let frames: BTreeSet<u32> = gt_by_frame.keys().chain(res_by_frame.keys()).copied().collect();

    let mut assigned: HashMap<i64, i64> = HashMap::new(); // object → hypothesis
    let mut events: BTreeMap<i64, Vec<Event>> = BTreeMap::new(); // per object, in frame order
    let mut pair_tp: HashMap<(i64, i64), usize> = HashMap::new();
    let mut obj_count: BTreeMap<i64, usize> = BTreeMap::new();
    let mut hyp_count: BTreeMap<i64, usize> = BTreeMap::new();
    let (mut matches, mut switches, mut fps, mut misses) = (0usize, 0usize, 0usize, 0usize);
    let mut dist_sum = 0.0;
    let empty = Vec::new();

    for &f in &frames {
        let objs = gt_by_frame.get(&f).unwrap_or(&empty);
        let hyps = res_by_frame.get(&f).unwrap_or(&empty);
        let (n, m) = (objs.len(), hyps.len());
        let mut dist = vec![f64::NAN; n * m];
        for (i, o) in objs.iter().enumerate() {
            *obj_count.entry(o.id).or_default() += 1;
            for (j, h) in hyps.iter().enumerate() {
                let d = 1.0 - iou(o, h);
                if d <= max_dist {
                    dist[i * m + j] = d;
                    *pair_tp.entry((o.id, h.id)).or_default() += 1;
                }
            }
        }
        for h in hyps {
            *hyp_count.entry(h.id).or_default() += 1;
        }
        let mut o_done = vec![false; n];
        let mut h_done = vec![false; m];
        let mut record = |o: i64, e: Event| events.entry(o).or_default().push(e);
        if n > 0 && m > 0 {
            // 1. Keep last frame's correspondences that are still valid.
            for i in 0..n {
                let o = objs[i].id;
                // The object's last correspondence, however many frames ago
                // (py-motmetrics 1.4; later versions keep only last frame's).
                let Some(&hprev) = assigned.get(&o) else { continue };
                let Some(j) = (0..m).find(|&j| !h_done[j] && hyps[j].id == hprev) else { continue };
                let d = dist[i * m + j];
                if d.is_finite() {
                    o_done[i] = true;
                    h_done[j] = true;
                    matches += 1;
                    dist_sum += d;
                    record(o, Event::Match);
                }
            }
            // 2. Assign the rest.
            let mut masked = dist.clone();
            for i in 0..n {
                for j in 0..m {
                    if o_done[i] || h_done[j] {
                        masked[i * m + j] = f64::NAN;
                    }
                }
            }
            for (i, j) in rpf_assignment::assign_finite(&masked, n, m) {
                let (o, h) = (objs[i].id, hyps[j].id);
                let switch = assigned.get(&o).is_some_and(|prev| *prev != h);
                if switch {
                    switches += 1;
                } else {
                    matches += 1;
                }
                dist_sum += masked[i * m + j];
                o_done[i] = true;
                h_done[j] = true;
                assigned.insert(o, h);
                record(o, if switch { Event::Switch } else { Event::Match });
            }
        }
        for i in (0..n).filter(|i| !o_done[*i]) {
            misses += 1;
            record(objs[i].id, Event::Miss);
        }
        fps += h_done.iter().filter(|d| !**d).count();
    }

    let num_objects: usize = obj_count.values().sum();
    let num_predictions: usize = hyp_count.values().sum();
    let detected = matches + switches;

    let (mut mt, mut pt, mut ml, mut frag) = (0, 0, 0, 0);
    for ev in events.values() {
        let tracked = ev.iter().filter(|e| **e != Event::Miss).count();
        let ratio = tracked as f64 / ev.len() as f64;
        if ratio >= 0.8 {
            mt += 1;
        } else if ratio >= 0.2 {
            pt += 1;
        } else {
            ml += 1;
        }
        // Tracked → missed transitions between the first and last tracked frame.
        if let (Some(first), Some(last)) = (ev.iter().position(|e| *e != Event::Miss), ev.iter().rposition(|e| *e != Event::Miss)) {
            frag += ev[first..=last].windows(2).filter(|w| w[0] != Event::Miss && w[1] == Event::Miss).count();
        }
    }

    // Global identity assignment maximising overlapping frames.
    let oids: Vec<i64> = obj_count.keys().copied().collect();
    let hids: Vec<i64> = hyp_count.keys().copied().collect();
    let cost: Vec<f64> = oids.iter().flat_map(|o| hids.iter().map(move |h| (*o, *h))).map(|k| -(pair_tp.get(&k).copied().unwrap_or(0) as f64)).collect();
    let idtp: usize = rpf_assignment::solve(&cost, oids.len(), hids.len())
        .iter()
        .enumerate()
        .filter_map(|(i, j)| j.map(|j| pair_tp.get(&(oids[i], hids[j])).copied().unwrap_or(0)))
        .sum();
    let idfp = num_predictions - idtp;
    let idfn = num_objects - idtp;
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { 0.0 };

    MotMetrics {
        num_frames: frames.len(),
        num_objects,
        num_predictions,
        num_unique_objects: oids.len(),
        num_matches: matches,
        idsw: switches,
        fp: fps,
        fn_: misses,
        num_fragmentations: frag,
        mostly_tracked: mt,
        partially_tracked: pt,
        mostly_lost: ml,
        mota: 1.0 - ratio((misses + switches + fps) as f64, num_objects as f64),
        motp: ratio(dist_sum, detected as f64),
        idf1: ratio(2.0 * idtp as f64, (num_objects + num_predictions) as f64),
        idp: ratio(idtp as f64, num_predictions as f64),
        idr: ratio(idtp as f64, num_objects as f64),
        idtp,
        idfp,
        idfn,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn b(frame: u32, id: i64, x: f64) -> MotRow {
        MotRow { frame, id, x, y: 0.0, w: 10.0, h: 10.0, score: 1.0 }
    }

    #[test]
    fn a_perfect_result_scores_one() {
        let gt: Vec<MotRow> = (1..=5).flat_map(|f| [b(f, 1, 0.0), b(f, 2, 50.0)]).collect();
        let m = evaluate(&gt, &gt, 0.5);
        assert_eq!((m.mota, m.idf1, m.idsw, m.fp, m.fn_), (1.0, 1.0, 0, 0, 0));
        assert_eq!(m.mostly_tracked, 2);
    }

    #[test]
    fn a_swapped_identity_is_one_switch_and_costs_idf1() {
        let gt: Vec<MotRow> = (1..=4).map(|f| b(f, 1, 0.0)).collect();
        let res: Vec<MotRow> = (1..=4).map(|f| b(f, if f <= 2 { 7 } else { 8 }, 0.0)).collect();
        let m = evaluate(&gt, &res, 0.5);
        assert_eq!((m.idsw, m.num_matches, m.fp, m.fn_), (1, 3, 0, 0));
        assert!((m.mota - 0.75).abs() < 1e-12);
        assert!((m.idf1 - 0.5).abs() < 1e-12); // 2·2 / (4 + 4)
    }

    #[test]
    fn misses_false_positives_fragmentation_and_flag_zero() {
        let mut gt: Vec<MotRow> = (1..=5).map(|f| b(f, 1, 0.0)).collect();
        gt.push(MotRow { score: 0.0, ..b(3, 9, 200.0) }); // not counted
                                                          // Frame 3 missed, frame 4 boxed far away (an FP and a miss).
        let res: Vec<MotRow> = (1..=5).filter(|f| *f != 3).map(|f| b(f, 5, if f == 4 { 100.0 } else { 0.0 })).collect();
        let m = evaluate(&gt, &res, 0.5);
        assert_eq!((m.num_objects, m.fn_, m.fp, m.idsw, m.num_fragmentations), (5, 2, 1, 0, 1));
        assert!((m.mota - (1.0 - 3.0 / 5.0)).abs() < 1e-12);
    }
}
