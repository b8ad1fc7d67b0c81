//! The target lifecycle, Algorithm 1 of the paper, as an explicit state machine.
//!
//! ```text
//! Initial ──target chosen──▶ InitialTraining ──N frames──▶ Tracking
//!                                 │ target id absent            │ id absent, or confidence ≤ δ_sw
//!                                 ▼                             ▼
//!                            Reidentifying ◀────────────────────┘
//!                                 │ the absent id is back with confidence > δ_sw, or
//!                                 │ one track > δ_reid for ζ_reid consecutive frames
//!                                 └──────────────▶ Tracking (that track is the target)
//! ```
//! As in Algorithm 1, a target id that is merely absent (the tracker lost the
//! person for a few frames and keeps the track) is not dropped: when the
//! tracker brings the same id back, it is the target again if its confidence
//! is above δ_sw (otherwise an id switch is suspected and it is dropped). Only
//! ≤ δ_sw drops the id (Algorithm 1's `id = -1`).
//! Learning (memory update, classifier refit, extractor training) happens only
//! in InitialTraining and in Tracking above δ_sw; never while re-identifying.

use std::collections::HashMap;

pub use rpf_proto::LifecycleState;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LifecycleParams {
    /// δ_sw: while tracking, at or below this the id switch is suspected.
    pub delta_sw: f32,
    /// δ_reid: a candidate must score above this…
    pub delta_reid: f32,
    /// ζ_reid: …for this many consecutive frames.
    pub zeta_reid: u32,
    /// Frames of InitialTraining before the classifier is trusted.
    pub initial_training_frames: u32,
}

impl Default for LifecycleParams {
    fn default() -> Self {
        LifecycleParams { delta_sw: 0.35, delta_reid: 0.7, zeta_reid: 5, initial_training_frames: 10 }
    }
}

impl From<&crate::ReidConfig> for LifecycleParams {
    fn from(c: &crate::ReidConfig) -> Self {
        LifecycleParams { delta_sw: c.delta_sw, delta_reid: c.delta_reid, zeta_reid: c.zeta_reid, initial_training_frames: c.initial_training_frames }
    }
}

/// What the lifecycle decided for one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    pub state: LifecycleState,
    pub target_id: Option<u64>,
    /// This frame's samples go to memory and the extractor trains on them.
    pub learn: bool,
}

#[derive(Debug, Clone)]
pub struct Lifecycle {
    params: LifecycleParams,
    state: LifecycleState,
    target: Option<u64>,
    training_frames: u32,
    /// The target's track id while it is absent from the frame: it is the target again if it comes back.
    absent: Option<u64>,
    /// Consecutive frames above δ_reid, per candidate track, while re-identifying.
    streaks: HashMap<u64, u32>,
}

/// The lifecycle's state without its parameters: what a reid snapshot keeps
/// across a restart (the parameters come from the config in use).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LifecycleSnapshot {
    pub state: LifecycleState,
    pub target: Option<u64>,
    pub training_frames: u32,
    pub absent: Option<u64>,
    pub streaks: Vec<(u64, u32)>,
}

impl Lifecycle {
    pub fn snapshot(&self) -> LifecycleSnapshot {
        let mut streaks: Vec<(u64, u32)> = self.streaks.iter().map(|(k, v)| (*k, *v)).collect();
        streaks.sort_unstable();
        LifecycleSnapshot { state: self.state, target: self.target, training_frames: self.training_frames, absent: self.absent, streaks }
    }

    pub fn restore(params: LifecycleParams, s: &LifecycleSnapshot) -> Lifecycle {
        Lifecycle {
            params,
            state: s.state,
            target: s.target,
            training_frames: s.training_frames,
            absent: s.absent,
            streaks: s.streaks.iter().copied().collect(),
        }
    }

    pub fn new(params: LifecycleParams) -> Self {
        Lifecycle { params, state: LifecycleState::Initial, target: None, training_frames: 0, absent: None, streaks: HashMap::new() }
    }

    pub fn state(&self) -> LifecycleState {
        self.state
    }

    pub fn target(&self) -> Option<u64> {
        self.target
    }

    /// The target is chosen (by box, id or the nearest-centre rule, outside this machine).
    pub fn choose_target(&mut self, id: u64) {
        self.target = Some(id);
        self.state = LifecycleState::InitialTraining;
        self.training_frames = 0;
        self.absent = None;
        self.streaks.clear();
    }

    /// The target's id is not in this frame: re-identify, but take the id back if it returns.
    fn target_absent(&mut self) {
        self.absent = self.target.take();
        self.state = LifecycleState::Reidentifying;
        self.streaks.clear();
    }

    /// Confidence ≤ δ_sw: an id switch is suspected, the id is dropped.
    fn drop_target(&mut self) {
        self.target = None;
        self.absent = None;
        self.state = LifecycleState::Reidentifying;
        self.streaks.clear();
    }

    /// A frame in which the target's id is present with confidence `s`.
    fn target_present(&mut self, s: f32) -> bool {
        let p = self.params;
        if self.training_frames < p.initial_training_frames {
            // Still training the classifier: its confidence is not trusted yet.
            self.state = LifecycleState::InitialTraining;
            self.training_frames += 1;
            if self.training_frames >= p.initial_training_frames {
                self.state = LifecycleState::Tracking;
            }
            return true;
        }
        if s > p.delta_sw {
            self.state = LifecycleState::Tracking;
            true
        } else {
            self.drop_target();
            false
        }
    }

    /// One frame: `scores` holds every present track's target confidence.
    pub fn step(&mut self, scores: &[(u64, f32)]) -> Decision {
        let score_of = |id: u64| scores.iter().find(|(t, _)| *t == id).map(|(_, s)| *s);
        let learn = match self.state {
            LifecycleState::Initial => false,
            LifecycleState::InitialTraining | LifecycleState::Tracking => match self.target.and_then(score_of) {
                Some(s) => self.target_present(s),
                None => {
                    self.target_absent();
                    false
                }
            },
            LifecycleState::Reidentifying if self.absent.and_then(score_of).is_some() => {
                // The tracker brought the target's id back.
                let id = self.absent.take().expect("checked");
                self.target = Some(id);
                let learn = self.target_present(score_of(id).expect("checked"));
                if self.state == LifecycleState::Reidentifying {
                    // Back but ≤ δ_sw: dropped; the other tracks are candidates from this frame on.
                    self.step_reidentifying(scores);
                }
                learn
            }
            LifecycleState::Reidentifying => {
                self.step_reidentifying(scores);
                false
            }
        };
        Decision { state: self.state, target_id: self.target, learn }
    }

    /// Re-identification among all tracks: > δ_reid for ζ_reid consecutive frames.
    fn step_reidentifying(&mut self, scores: &[(u64, f32)]) {
        let score_of = |id: u64| scores.iter().find(|(t, _)| *t == id).map(|(_, s)| *s);
        let p = self.params;
        // Streaks survive only for tracks above δ_reid in this very frame.
        let mut next = HashMap::new();
        for &(id, s) in scores {
            if s > p.delta_reid {
                next.insert(id, self.streaks.get(&id).copied().unwrap_or(0) + 1);
            }
        }
        self.streaks = next;
        let found = self
            .streaks
            .iter()
            .filter(|(_, n)| **n >= p.zeta_reid)
            .max_by(|a, b| {
                let (sa, sb) = (score_of(*a.0).unwrap_or(0.0), score_of(*b.0).unwrap_or(0.0));
                sa.total_cmp(&sb).then(b.0.cmp(a.0))
            })
            .map(|(id, _)| *id);
        if let Some(id) = found {
            self.target = Some(id);
            self.absent = None;
            self.state = LifecycleState::Tracking;
            self.streaks.clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use LifecycleState::*;

    fn tracking(target: u64) -> Lifecycle {
        let mut l = Lifecycle::new(LifecycleParams { initial_training_frames: 2, ..Default::default() });
        l.choose_target(target);
        l.step(&[(target, 0.5)]);
        l.step(&[(target, 0.5)]);
        assert_eq!(l.state(), Tracking);
        l
    }

    /// (scores of this frame, expected state, expected target, learn?)
    type Row = (&'static [(u64, f32)], LifecycleState, Option<u64>, bool);

    fn run(mut l: Lifecycle, rows: &[Row]) {
        for (i, (scores, state, target, learn)) in rows.iter().enumerate() {
            let d = l.step(scores);
            assert_eq!((d.state, d.target_id, d.learn), (*state, *target, *learn), "frame {i}: scores {scores:?}");
        }
    }

    #[test]
    fn initial_waits_for_a_target_then_trains_then_tracks() {
        let mut l = Lifecycle::new(LifecycleParams { initial_training_frames: 2, ..Default::default() });
        assert_eq!(l.step(&[(1, 0.9)]), Decision { state: Initial, target_id: None, learn: false });
        l.choose_target(1);
        run(l, &[(&[(1, 0.1)], InitialTraining, Some(1), true), (&[(1, 0.1)], Tracking, Some(1), true)]);
    }

    #[test]
    fn losing_the_id_during_initial_training_reidentifies() {
        let mut l = Lifecycle::new(LifecycleParams::default());
        l.choose_target(3);
        // Absent: re-identifying; back: training goes on where it stopped.
        run(l, &[(&[(4, 0.9)], Reidentifying, None, false), (&[(3, 0.1), (4, 0.9)], InitialTraining, Some(3), true)]);
    }

    #[test]
    fn an_absent_target_id_that_comes_back_is_the_target_again_if_above_delta_sw() {
        run(
            tracking(1),
            &[
                (&[(2, 0.9)], Reidentifying, None, false), // absent: the tracker lost the person
                (&[], Reidentifying, None, false),
                (&[(1, 0.5), (2, 0.9)], Tracking, Some(1), true), // the same id is back
            ],
        );
        run(
            tracking(1),
            &[
                (&[(2, 0.9)], Reidentifying, None, false),
                (&[(1, 0.3)], Reidentifying, None, false), // back but ≤ δ_sw: dropped
                (&[(1, 0.5)], Reidentifying, None, false), // and not taken back later
            ],
        );
    }

    #[test]
    fn tracking_learns_above_delta_sw_and_suspects_a_switch_at_or_below() {
        run(
            tracking(1),
            &[
                (&[(1, 0.36), (2, 0.9)], Tracking, Some(1), true),
                (&[(1, 0.35)], Reidentifying, None, false), // ≤ δ_sw: the id is dropped
            ],
        );
        run(tracking(1), &[(&[(2, 0.9)], Reidentifying, None, false)]); // id absent
    }

    #[test]
    fn reidentification_needs_zeta_consecutive_frames_above_delta_reid() {
        let mut l = tracking(1);
        l.step(&[]);
        let above: &[(u64, f32)] = &[(7, 0.71)];
        run(
            l,
            &[
                (above, Reidentifying, None, false),
                (above, Reidentifying, None, false),
                (above, Reidentifying, None, false),
                (above, Reidentifying, None, false),
                (above, Tracking, Some(7), false), // 5th consecutive frame
                (above, Tracking, Some(7), true),
            ],
        );
    }

    #[test]
    fn a_miss_resets_the_counter() {
        let mut l = tracking(1);
        l.step(&[]);
        let above: &[(u64, f32)] = &[(7, 0.8)];
        let at: &[(u64, f32)] = &[(7, 0.7)]; // not above δ_reid
        let mut rows: Vec<Row> = vec![(above, Reidentifying, None, false); 4];
        rows.push((at, Reidentifying, None, false));
        rows.extend(vec![(above, Reidentifying, None, false); 4]);
        rows.push((&[], Reidentifying, None, false)); // absent also resets
        rows.extend(vec![(above, Reidentifying, None, false); 4]);
        rows.push((above, Tracking, Some(7), false));
        run(l, &rows);
    }

    #[test]
    fn no_learning_while_reidentifying() {
        let mut l = tracking(1);
        l.step(&[]);
        for _ in 0..20 {
            let d = l.step(&[(2, 0.5), (3, 0.1)]);
            assert!(!d.learn);
            assert_eq!(d.state, Reidentifying);
        }
    }
}
