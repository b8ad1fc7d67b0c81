//! How well one target was followed, frame by frame against its labels:
//!
//! - success rate (the paper's): the output box's centre within 50 px (inclusive)
//!   of the ground-truth centre, over the frames where the target is present;
//! - success at IoU ≥ 0.5, over the same frames;
//! - wrong-target rate: frames with an output box that is not the target — the
//!   target absent, or the output not a success — over all scored frames;
//! - re-acquisition: after each absence, frames from the target's return to the
//!   first success (`None`: never within the sequence);
//! - id switches: how often the followed track id changes;
//! - why frames failed ([`FailureBreakdown`]): the target not detected, the
//!   target detected but no output (re-identification too slow), the followed
//!   track moved to someone else (a tracker id switch reid did not catch), a
//!   wrong person re-identified, or an output while the target is absent.

use rpf_proto::BBox;
use serde::{Deserialize, Serialize};

pub const SUCCESS_CENTRE_PX: f32 = 50.0;

/// One scored frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameRecord {
    /// 0-based frame index of the source.
    pub frame: u64,
    pub gt: Option<BBox>,
    pub output: Option<BBox>,
    pub output_track: Option<u64>,
    pub state: crate::frame_state::FrameState,
    pub confidence: f32,
    /// Whether a person box of this frame (detector or detection file) has IoU ≥ 0.5 with
    /// the ground truth; `None` when the target is absent or it is not known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target_detected: Option<bool>,
    /// How reid decided this frame (absent for the tracker alone).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub decision: Option<FrameDecision>,
    /// Left out of every score: the labels mark this frame "do not count" (MOTChallenge flag 0).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub ignored: bool,
}

/// Everything reid weighed in one frame: what `frames.jsonl` shows per frame.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct FrameDecision {
    /// The rule that decided, in words.
    pub reason: String,
    /// The frame's samples went to memory and training.
    pub learned: bool,
    pub weights_version: u64,
    /// The short-term memory the classifiers were fit on.
    pub memory: rpf_proto::MemoryComposition,
    /// Every track: id, box, confidence, per-part scores and the evidence the rule used.
    pub tracks: Vec<TrackDecision>,
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TrackDecision {
    pub id: u64,
    pub bbox: Option<BBox>,
    pub confidence: f32,
    pub evidence: f32,
    /// Highest whole-body cosine similarity to a target / other sample in reid's memory.
    pub target_similarity: f32,
    pub other_similarity: f32,
    /// The pretrained anchor's confidence, where reid computed it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub anchor: Option<f32>,
    /// {front, back} × {head, torso, legs, feet, whole}; null where not visible or not fitted.
    pub parts: [Option<f32>; 10],
}

impl FrameDecision {
    /// From reid's published state and the frame's track boxes.
    pub fn from_state(s: &rpf_proto::TargetState, boxes: &[(u64, BBox)]) -> FrameDecision {
        FrameDecision {
            reason: s.decision.clone(),
            learned: s.learned,
            weights_version: s.weights_version,
            memory: s.memory,
            tracks: s
                .scores
                .iter()
                .map(|t| TrackDecision {
                    id: t.track_id,
                    bbox: boxes.iter().find(|(id, _)| *id == t.track_id).map(|(_, b)| *b),
                    confidence: t.score,
                    evidence: t.evidence,
                    target_similarity: t.target_similarity,
                    other_similarity: t.other_similarity,
                    anchor: t.anchor,
                    parts: t.parts,
                })
                .collect(),
        }
    }
}

/// Failed frames by cause (each failed frame counted once, in this order of precedence).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FailureBreakdown {
    /// Target present, output on someone else, on a track that had been the target earlier:
    /// the tracker's id moved to another person and the confidence stayed above δ_sw.
    pub id_switch: usize,
    /// Target present, output on someone else, on a track that never was the target.
    pub wrong_reidentification: usize,
    /// Target present, no output, and no person box on the target: a detector miss.
    pub not_detected: usize,
    /// Target present and detected, no output: re-identification too slow (or not yet locked).
    pub not_reidentified: usize,
    /// Target absent, output on someone.
    pub output_while_absent: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reacquisition {
    /// First frame the target is back after an absence.
    pub returned_at: u64,
    /// Frames until the output is a success again.
    pub frames: Option<u64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FollowMetrics {
    pub frames: usize,
    pub target_frames: usize,
    pub success_rate: f64,
    pub success_iou50: f64,
    pub wrong_target_rate: f64,
    pub wrong_target_frames: usize,
    pub reacquisitions: Vec<Reacquisition>,
    pub id_switches: usize,
    pub failures: FailureBreakdown,
}

fn failures(records: &[&FrameRecord]) -> FailureBreakdown {
    let mut f = FailureBreakdown::default();
    let mut was_target = std::collections::HashSet::new();
    for r in records {
        let ok = is_success(r.output.as_ref(), r.gt.as_ref());
        match (r.gt.is_some(), r.output.is_some(), ok) {
            (_, _, true) => {
                if let Some(t) = r.output_track {
                    was_target.insert(t);
                }
            }
            (false, true, _) => f.output_while_absent += 1,
            (false, false, _) => {}
            (true, true, false) => match r.output_track {
                Some(t) if was_target.contains(&t) => f.id_switch += 1,
                _ => f.wrong_reidentification += 1,
            },
            (true, false, _) if r.target_detected == Some(false) => f.not_detected += 1,
            (true, false, _) => f.not_reidentified += 1,
        }
    }
    f
}

pub fn centre_distance(a: &BBox, b: &BBox) -> f32 {
    let (ax, ay) = a.center();
    let (bx, by) = b.center();
    ((ax - bx).powi(2) + (ay - by).powi(2)).sqrt()
}

pub fn is_success(output: Option<&BBox>, gt: Option<&BBox>) -> bool {
    matches!((output, gt), (Some(o), Some(g)) if centre_distance(o, g) <= SUCCESS_CENTRE_PX)
}

pub fn score(records: &[FrameRecord]) -> FollowMetrics {
    let records: Vec<&FrameRecord> = records.iter().filter(|r| !r.ignored).collect();
    let records = records.as_slice();
    let target_frames = records.iter().filter(|r| r.gt.is_some()).count();
    let success = records.iter().filter(|r| is_success(r.output.as_ref(), r.gt.as_ref())).count();
    let iou50 = records.iter().filter(|r| matches!((&r.output, &r.gt), (Some(o), Some(g)) if o.iou(g) >= 0.5)).count();
    let wrong = records.iter().filter(|r| r.output.is_some() && !is_success(r.output.as_ref(), r.gt.as_ref())).count();
    let mut reacquisitions = Vec::new();
    let mut was_absent = false;
    for (i, r) in records.iter().enumerate() {
        if r.gt.is_none() {
            was_absent = true;
        } else if was_absent {
            was_absent = false;
            let frames = records[i..].iter().position(|x| is_success(x.output.as_ref(), x.gt.as_ref())).map(|n| n as u64);
            reacquisitions.push(Reacquisition { returned_at: r.frame, frames });
        }
    }
    let ids: Vec<u64> = records.iter().filter_map(|r| r.output_track).collect();
    let id_switches = ids.windows(2).filter(|w| w[0] != w[1]).count();
    let rate = |n: usize, d: usize| if d == 0 { 0.0 } else { n as f64 / d as f64 };
    FollowMetrics {
        frames: records.len(),
        target_frames,
        success_rate: rate(success, target_frames),
        success_iou50: rate(iou50, target_frames),
        wrong_target_rate: rate(wrong, records.len()),
        wrong_target_frames: wrong,
        reacquisitions,
        id_switches,
        failures: failures(records),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn b(x: f32, y: f32) -> BBox {
        BBox { x, y, w: 40.0, h: 100.0 }
    }

    fn rec(frame: u64, gt: Option<BBox>, output: Option<BBox>, track: Option<u64>) -> FrameRecord {
        FrameRecord {
            frame,
            gt,
            output,
            output_track: track,
            state: crate::frame_state::FrameState::Tracking,
            confidence: 0.0,
            target_detected: None,
            decision: None,
            ignored: false,
        }
    }

    #[test]
    fn failed_frames_are_put_down_to_one_cause_each() {
        let g = b(100.0, 100.0);
        let other = b(400.0, 100.0);
        let undetected = FrameRecord { target_detected: Some(false), ..rec(3, Some(g), None, None) };
        let records = vec![
            rec(0, Some(g), Some(g), Some(1)),     // success on track 1
            rec(1, Some(g), Some(other), Some(1)), // track 1 moved to someone else
            rec(2, Some(g), Some(other), Some(2)), // track 2 never was the target
            undetected,                            // nobody output, the detector missed the target
            rec(4, Some(g), None, None),           // detected (unknown), nobody output
            rec(5, None, Some(other), Some(2)),    // absent, output
            rec(6, None, None, None),              // absent, nothing: fine
        ];
        let f = score(&records).failures;
        assert_eq!(f, FailureBreakdown { id_switch: 1, wrong_reidentification: 1, not_detected: 1, not_reidentified: 1, output_while_absent: 1 });
    }

    #[test]
    fn exactly_fifty_pixels_away_is_a_success_and_just_over_is_not() {
        assert!(is_success(Some(&b(50.0, 0.0)), Some(&b(0.0, 0.0))));
        assert!(is_success(Some(&b(30.0, 40.0)), Some(&b(0.0, 0.0))), "3-4-5: 50 px diagonally");
        assert!(!is_success(Some(&b(50.01, 0.0)), Some(&b(0.0, 0.0))));
        assert!(!is_success(None, Some(&b(0.0, 0.0))));
        assert!(!is_success(Some(&b(0.0, 0.0)), None));
    }

    #[test]
    fn absence_wrong_target_and_reacquisition_by_hand() {
        let g = b(100.0, 100.0);
        let other = b(400.0, 100.0);
        let records = vec![
            rec(0, Some(g), Some(g), Some(1)),               // success
            rec(1, Some(g), Some(b(110.0, 100.0)), Some(1)), // success, IoU 0.6
            rec(2, None, None, None),                        // absent, no output: fine
            rec(3, None, Some(other), Some(2)),              // absent, output: wrong target
            rec(4, Some(g), Some(other), Some(2)),           // back, wrong person: wrong target
            rec(5, Some(g), None, None),                     // no output: miss, not wrong
            rec(6, Some(g), Some(g), Some(3)),               // re-acquired 2 frames after the return
        ];
        let m = score(&records);
        assert_eq!((m.frames, m.target_frames), (7, 5));
        assert!((m.success_rate - 3.0 / 5.0).abs() < 1e-12);
        assert!((m.success_iou50 - 3.0 / 5.0).abs() < 1e-12);
        assert_eq!(m.wrong_target_frames, 2);
        assert!((m.wrong_target_rate - 2.0 / 7.0).abs() < 1e-12);
        assert_eq!(m.reacquisitions, vec![Reacquisition { returned_at: 4, frames: Some(2) }]);
        assert_eq!(m.id_switches, 2, "1 → 2 → 3");
        let never = score(&records[..6]);
        assert_eq!(never.reacquisitions[0].frames, None);
    }

    #[test]
    fn ignored_frames_count_neither_way() {
        let g = b(100.0, 100.0);
        let other = b(400.0, 100.0);
        let mut records = vec![
            rec(0, Some(g), Some(g), Some(1)),
            rec(1, None, Some(g), Some(1)), // flag 0: the target is there but "do not count"
            rec(2, Some(g), Some(other), Some(1)),
        ];
        let all = score(&records);
        assert_eq!((all.frames, all.wrong_target_frames, all.failures.output_while_absent), (3, 2, 1));
        records[1].ignored = true;
        let m = score(&records);
        assert_eq!((m.frames, m.target_frames, m.wrong_target_frames), (2, 2, 1));
        assert_eq!(m.failures.output_while_absent, 0);
        assert!(m.reacquisitions.is_empty(), "an ignored frame is not an absence");
    }
}
