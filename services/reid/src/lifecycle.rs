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
//!
//! Two rules are selectable ([`Rule`]): `paper` is Algorithm 1 exactly;
//! `rpf` keeps its states and thresholds and adds the evidence Algorithm 1
//! throws away (see [`crate::track_evidence`] for the why of each):
//! - a frame whose target box is overlapped by another track is not learned
//!   (the crop mixes two people, and that is where trackers swap ids), nor
//!   one where another track outscores the target (it may be the wrong person);
//!   A track standing in front of an overlapped target is still learned as
//!   "other" (`occluder_negatives`): its crop is its own, and it is the person
//!   who will be confused with the target when they part;
//! - a candidate is judged on its recent history, not on one frame: the mean
//!   of its last ζ_reid scores must exceed δ_reid and beat every other track's;
//! - optionally (`contested_return`), the target's id coming back after an
//!   absence competes with the other tracks' evidence instead of being taken
//!   back on the tracker's word;
//! - optionally (`calibrated_reid`), δ_reid is replaced by how high this
//!   recording's non-targets score ([`crate::track_evidence::ScoreCalibration`]);
//! - optionally (`anchor_reid`), the candidate's mean pretrained-anchor score
//!   must exceed δ_reid too (both off by default: README);
//! - optionally (`witness`), a second fixed embedder must find the candidate
//!   more like the target than the typical other ([`crate::witness`]);
//! - a candidate that is clearly the target is taken after fewer frames
//!   than ζ_reid (`clear_candidate_frames`, [`crate::clear_candidate`]).
//!
//! The rpf rule's memory keeps both views and its classifier scores a view
//! without fits across views (`short_term_memory`, `classifier`; chosen in `target_reid`).

use std::collections::HashMap;

use rpf_proto::BBox;

use crate::clear_candidate;
use crate::lock_on_split::{LockOnSplit, SplitOutcome};
use crate::track_evidence::{clean_occluders, nearer_cover, overlap_by_others, ScoreCalibration, TrackEvidence};
use crate::witness::Testimony;

pub use rpf_proto::LifecycleState;

/// A pending [`crate::lock_on_split`] is decided after this many times ζ_reid
/// frames at the latest (the id is then kept): people walking together for
/// longer give the chosen box no way to tell them apart.
const LOCK_ON_PATIENCE: u32 = 10;

rpf_proto::named_enum! {
    /// Which re-identification rule runs (`[reid] rule`).
    #[derive(Default)]
    pub enum Rule ("rule") {
        /// Algorithm 1 of the paper, as published.
        Paper = "paper",
        /// Algorithm 1 plus the occlusion guard, view-keeping memory and track evidence.
        #[default]
        Rpf = "rpf",
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LifecycleParams {
    pub rule: Rule,
    /// δ_sw: while tracking, at or below this the id switch is suspected.
    pub delta_sw: f32,
    /// δ_reid: a candidate must score above this…
    pub delta_reid: f32,
    /// ζ_reid: …for this many consecutive frames.
    pub zeta_reid: u32,
    /// Frames of InitialTraining before the classifier is trusted.
    pub initial_training_frames: u32,
    /// `rpf`: a target box covered by another track's box beyond this share is not learned from.
    pub overlap_guard: f32,
    /// `rpf`: a target another track outscores is not learned from (it may be the wrong person).
    pub outscored_guard: bool,
    /// `rpf`: a track whose box overlaps the target's is not learned as "other" (the crops mix).
    pub skip_overlapping_negatives: bool,
    /// `rpf`: a frame not learned because the target is overlapped still
    /// learns the tracks in front of it as "other" (see [`Decision::occluder_negatives`]).
    pub occluder_negatives: bool,
    /// `rpf`: the target's id coming back is taken back only if no other track
    /// has better evidence of being the target (see [`Lifecycle::contested_return`]).
    pub contested_return: bool,
    /// `rpf`: the score of a track a nearer track covers beyond `overlap_guard`
    /// is not its evidence (see [`Lifecycle::occluded`]).
    pub skip_occluded_scores: bool,
    /// `rpf`: evidence is kept in every state, and a doubtful target is handed
    /// over to a track that passes re-identification (see [`Lifecycle::handover`]).
    pub handover: bool,
    /// `rpf`: a target id lost during initial training is continued by a new
    /// track on its last box (see [`Lifecycle::relock`]).
    pub initial_relock: bool,
    /// `rpf`: a track appearing on the target's box during initial training is
    /// judged against the chosen box once the two are apart (see [`crate::lock_on_split`]).
    pub lock_on_split: bool,
    /// `rpf`: learn only from a target certain for ζ_reid frames (see [`Lifecycle::certain_frames`]).
    pub learn_when_certain: bool,
    /// `rpf`: re-identify above the others' calibrated scores instead of δ_reid (see [`ScoreCalibration`]).
    pub calibrated_reid: bool,
    /// `rpf`: re-identification asks for this quantile of the others' scores…
    pub calibration_quantile: f32,
    /// …but never less than this.
    pub calibration_floor: f32,
    /// `rpf`: a candidate is re-identified only if the pretrained anchor's
    /// evidence for it is above δ_reid too (where observations carry anchor scores).
    pub anchor_reid: bool,
    /// `rpf`: a candidate is re-identified only if the witness, where it was
    /// asked, finds it more like the target than the typical other (see [`crate::witness`]).
    pub witness: bool,
    /// `rpf`: a tracked target is not dropped for a low score in a view the
    /// memory holds fewer than `min_view_samples` target samples of, while no
    /// track overlaps or outscores it and it has been certain since its id last
    /// could have moved (see [`Lifecycle::unfamiliar_view`]).
    pub unfamiliar_view: bool,
    /// `rpf`: a candidate's evidence is the lowest of its last ζ_reid scores,
    /// not their mean: re-identification and handover then ask, as the paper
    /// does, for ζ_reid frames each above δ_reid (see [`Lifecycle::candidate_evidence`]).
    pub evidence_streak: bool,
    /// The samples of a view below which the classifiers cannot judge it (`min_positive_samples`).
    pub min_view_samples: usize,
    /// `rpf`: a candidate that is clearly the target is re-identified after this
    /// many frames instead of ζ_reid (see [`crate::clear_candidate`]); 0: off.
    pub clear_candidate_frames: u32,
}

impl Default for LifecycleParams {
    fn default() -> Self {
        LifecycleParams {
            rule: Rule::Paper,
            delta_sw: 0.35,
            delta_reid: 0.7,
            zeta_reid: 5,
            initial_training_frames: 10,
            overlap_guard: 0.2,
            // Parts of rpf's rule from its start (inert under `paper`): on unless switched off.
            outscored_guard: true,
            skip_overlapping_negatives: true,
            occluder_negatives: false,
            contested_return: false,
            skip_occluded_scores: false,
            handover: false,
            initial_relock: false,
            lock_on_split: false,
            learn_when_certain: false,
            calibrated_reid: false,
            calibration_quantile: 0.95,
            calibration_floor: 0.5,
            anchor_reid: false,
            witness: false,
            unfamiliar_view: false,
            evidence_streak: false,
            min_view_samples: 5,
            clear_candidate_frames: 0,
        }
    }
}

impl From<&crate::ReidConfig> for LifecycleParams {
    fn from(c: &crate::ReidConfig) -> Self {
        LifecycleParams {
            rule: c.rule,
            delta_sw: c.delta_sw,
            delta_reid: c.delta_reid,
            zeta_reid: c.zeta_reid,
            initial_training_frames: c.initial_training_frames,
            overlap_guard: c.overlap_guard,
            outscored_guard: c.outscored_guard,
            skip_overlapping_negatives: c.skip_overlapping_negatives,
            occluder_negatives: c.occluder_negatives,
            contested_return: c.contested_return,
            skip_occluded_scores: c.skip_occluded_scores,
            handover: c.handover,
            initial_relock: c.initial_relock,
            lock_on_split: c.lock_on_split,
            learn_when_certain: c.learn_when_certain,
            calibrated_reid: c.calibrated_reid,
            calibration_quantile: c.calibration_quantile,
            calibration_floor: c.calibration_floor,
            anchor_reid: c.anchor_reid && c.pretrained_anchor,
            witness: c.witness,
            unfamiliar_view: c.unfamiliar_view,
            evidence_streak: c.evidence_streak,
            min_view_samples: c.min_positive_samples,
            clear_candidate_frames: c.clear_candidate_frames,
        }
    }
}

/// One track in one frame, as the lifecycle sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    pub id: u64,
    /// Target confidence (Eq. 3).
    pub score: f32,
    pub bbox: BBox,
    /// The pretrained anchor's confidence, where it was computed (see `anchor`).
    pub anchor: Option<f32>,
    /// The witness's testimony, where it was asked (see [`crate::witness`]).
    pub witness: Option<Testimony>,
    /// How many target samples the memory holds of the view (front or back) this
    /// track is seen in; `None` when its orientation is unknown or not given.
    pub view_samples: Option<usize>,
    /// How like the chosen box's crop this track's is (pretrained whole-body
    /// features, cosine), while [`crate::lock_on_split`] may need it.
    pub lock_on: Option<f32>,
}

/// What the lifecycle decided for one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    pub state: LifecycleState,
    pub target_id: Option<u64>,
    /// This frame's samples go to memory and the extractor trains on them.
    pub learn: bool,
    /// Tracks whose samples may be labelled "other" this frame (all but the
    /// target under `paper`; `rpf` leaves out those overlapping the target).
    pub negatives: Vec<u64>,
    /// `rpf`, on a frame not learned only because another track covers the
    /// target: the covering tracks in front of it (their crops are their own),
    /// learned as "other" alone. Empty on every other frame.
    pub occluder_negatives: Vec<u64>,
    /// The rule that decided, in words.
    pub reason: String,
    /// Per track, the confidence the decision used (its score under `paper`,
    /// its evidence under `rpf` while re-identifying, and in every state with `handover`).
    pub evidence: Vec<(u64, f32)>,
}

#[derive(Debug, Clone)]
pub struct Lifecycle {
    params: LifecycleParams,
    state: LifecycleState,
    target: Option<u64>,
    training_frames: u32,
    /// The target's track id while it is absent from the frame: it is the target again if it comes back.
    absent: Option<u64>,
    /// Consecutive frames above δ_reid, per candidate track, while re-identifying (`paper`).
    streaks: HashMap<u64, u32>,
    /// `rpf`: recent scores per track while re-identifying.
    evidence: TrackEvidence,
    /// `rpf`: the same, of the pretrained anchor's scores.
    anchor_evidence: TrackEvidence,
    /// `rpf`: how high non-targets score with this recording's classifier.
    calibration: ScoreCalibration,
    /// `rpf`: consecutive frames the target has been certain (see [`Lifecycle::certain_frames`]).
    certain: u32,
    /// `rpf`: the target's id has been certain at least once since it last could have
    /// moved to someone else (an overlap, a re-identification, a return, a relock, a
    /// handover); [`Lifecycle::unfamiliar_view`] trusts the tracker's id only then.
    confirmed: bool,
    /// The target's box in the last frame it was present, and the ids of that frame's tracks
    /// (for [`Lifecycle::relock`]).
    last_seen: Option<(BBox, Vec<u64>)>,
    /// `rpf`: a track appeared on the target's box during initial training (see [`crate::lock_on_split`]).
    split: Option<LockOnSplit>,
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
            evidence: TrackEvidence::new(params.zeta_reid as usize),
            anchor_evidence: TrackEvidence::new(params.zeta_reid as usize),
            calibration: ScoreCalibration::default(),
            // Not persisted: after a restart the target must be certain again before it is learned.
            certain: 0,
            confirmed: false,
            last_seen: None,
            split: None,
        }
    }

    pub fn new(params: LifecycleParams) -> Self {
        Lifecycle {
            params,
            state: LifecycleState::Initial,
            target: None,
            training_frames: 0,
            absent: None,
            streaks: HashMap::new(),
            evidence: TrackEvidence::new(params.zeta_reid as usize),
            anchor_evidence: TrackEvidence::new(params.zeta_reid as usize),
            calibration: ScoreCalibration::default(),
            certain: 0,
            confirmed: false,
            last_seen: None,
            split: None,
        }
    }

    /// `rpf`: consecutive frames, up to now, in which the target was certain:
    /// scored above δ_reid, not overlapped, not outscored. Learning waits for
    /// ζ_reid of them, so a frame right after an overlap, a return or a
    /// re-identification (where trackers swap ids) is never learned from.
    pub fn certain_frames(&self) -> u32 {
        self.certain
    }

    /// Turns [`LifecycleParams::occluder_negatives`] on or off from the next frame
    /// (reid: on only once the trainer's weights are in use).
    pub fn set_occluder_negatives(&mut self, on: bool) {
        self.params.occluder_negatives = on;
    }

    /// Turns [`LifecycleParams::handover`] on or off from the next frame
    /// (reid: on only once the trainer's weights are in use).
    pub fn set_handover(&mut self, on: bool) {
        self.params.handover = on;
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
        self.last_seen = None;
        self.state = LifecycleState::InitialTraining;
        self.training_frames = 0;
        self.absent = None;
        self.streaks.clear();
        self.evidence.clear();
        self.anchor_evidence.clear();
        self.calibration.clear();
        self.certain = 0;
        self.confirmed = false;
        self.split = None;
    }

    /// Whether a track that appeared on the target's box is being judged (see
    /// [`crate::lock_on_split`]): observations then need their `lock_on`.
    pub fn judging_lock_on(&self) -> bool {
        let p = self.params;
        p.rule == Rule::Rpf && p.lock_on_split && self.state == LifecycleState::InitialTraining
    }

    /// `rpf` with `lock_on_split`, in initial training: a track not beside the
    /// target in its last frame that covers its box beyond `overlap_guard` starts
    /// a split; while one is pending the id is kept and nothing is learned, and
    /// once decided the chosen track goes on with initial training. `None`: no
    /// split this frame (or its decision is a target gone from the frame), and the
    /// frame is judged as usual.
    fn lock_on_split(&mut self, obs: &[Observation]) -> Option<(bool, String)> {
        if !self.judging_lock_on() {
            return None;
        }
        let p = self.params;
        let target = self.target?;
        if self.split.is_none() {
            let (_, beside) = self.last_seen.as_ref()?;
            self.split = Some(LockOnSplit::detect(obs, target, beside, p.overlap_guard)?);
        }
        let split = self.split.as_mut().expect("set above");
        match split.step(obs, p.overlap_guard, p.zeta_reid as usize, LOCK_ON_PATIENCE * p.zeta_reid) {
            SplitOutcome::Pending(why) => Some((false, format!("target id {target}: {why}"))),
            SplitOutcome::Decided(id, why) => {
                self.split = None;
                let score = obs.iter().find(|o| o.id == id)?.score;
                self.target = Some(id);
                let (learn, r) = self.target_present(id, score);
                Some((learn, format!("{why}; {r}")))
            }
        }
    }

    /// The target's id is not in this frame: re-identify, but take the id back if it returns.
    fn target_absent(&mut self) {
        self.absent = self.target.take();
        self.state = LifecycleState::Reidentifying;
        self.streaks.clear();
        self.evidence.clear();
        self.anchor_evidence.clear();
    }

    /// Confidence ≤ δ_sw: an id switch is suspected, the id is dropped.
    fn drop_target(&mut self) {
        self.target = None;
        self.absent = None;
        self.state = LifecycleState::Reidentifying;
        self.streaks.clear();
        self.evidence.clear();
        self.anchor_evidence.clear();
    }

    /// At a re-identification the evidence starts again, except with
    /// `handover`, where the tracking that follows needs every track's recent
    /// scores. A loss always starts it again (`target_absent`, `drop_target`):
    /// ids swap exactly there, so a track's scores before it may be someone else's.
    fn clear_evidence_unless_continuous(&mut self) {
        if !self.params.handover {
            self.evidence.clear();
            self.anchor_evidence.clear();
        }
    }

    /// `rpf` with `skip_occluded_scores`: the nearer track covering track `id`
    /// beyond `overlap_guard`, with its share. The crop of a person behind
    /// another shows the one in front (the demo, frame 127: the look-alike
    /// behind the target scores 0.84, the target's score), so it says little
    /// of who the track behind is.
    fn occluded(&self, obs: &[Observation], id: u64) -> Option<(u64, f32)> {
        let p = self.params;
        if !(p.rule == Rule::Rpf && p.skip_occluded_scores) {
            return None;
        }
        nearer_cover(obs.iter().find(|o| o.id == id)?, obs, p.overlap_guard)
    }

    /// This frame's scores into every present track's evidence (with
    /// `skip_occluded_scores`, not those of tracks behind another).
    fn push_evidence(&mut self, obs: &[Observation]) {
        let occluded: Vec<u64> = obs.iter().map(|o| o.id).filter(|&id| self.occluded(obs, id).is_some()).collect();
        for o in obs.iter().filter(|o| !occluded.contains(&o.id)) {
            self.evidence.push(o.id, o.score);
            if let Some(a) = o.anchor {
                self.anchor_evidence.push(o.id, a);
            }
        }
        self.evidence.retain(|id| obs.iter().any(|o| o.id == id));
        self.anchor_evidence.retain(|id| obs.iter().any(|o| o.id == id));
    }

    /// `rpf` with `initial_relock`, in initial training, the target's id gone
    /// from this frame: the classifier is not trained yet, so re-identification would wait
    /// for a score above δ_reid that nobody gets (everyone scores alike; PETS09
    /// task 17 in realtime followed nobody for 143 frames after a dropped frame
    /// made ByteTrack restart the target's track). The chosen box vouches for the
    /// target during initial training, so the person on the target's last box
    /// continues it: the track best overlapping that box (IoU ≥ the lock-on IoU),
    /// if it is new, i.e. was not beside the target in its last frame (such a
    /// track is another person walking through). Returns (new id, its IoU).
    fn relock(&self, obs: &[Observation]) -> Option<(u64, f32)> {
        let (last, beside) = self.last_seen.as_ref()?;
        obs.iter()
            .filter(|o| !beside.contains(&o.id))
            .map(|o| (o.id, o.bbox.iou(last)))
            .filter(|&(_, v)| v >= crate::target_selection::LOCK_ON_IOU)
            .max_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// `rpf` with `handover`, while tracking `target`: ByteTrack moves an id
    /// to the person in front where two overlap, and the id then scores
    /// between δ_sw and δ_reid for many frames while the real target, under
    /// another id, scores above δ_reid beside it (the demo, frames 127–135 and
    /// 217–224). A target whose own mean over its last ζ_reid scores is at or
    /// below δ_reid is in doubt; a track that would pass re-identification now
    /// (ζ_reid scores, mean above the threshold and above the target's, the
    /// best such) takes its place. With `evidence_streak` the candidate's lowest
    /// score stands for its mean; the target's doubt stays its mean. A target
    /// above δ_reid is never handed over, so a confident target does not give way
    /// to a newcomer.
    /// Returns (new target, its mean, its frames, the old target's mean).
    fn handover(&self, obs: &[Observation], target: u64) -> Option<(u64, f32, usize, f32)> {
        let p = self.params;
        let own = self.evidence.mean(target)?;
        if own > p.delta_reid {
            return None;
        }
        let (threshold, _) = self.reid_threshold();
        self.evidence
            .ids()
            .filter(|&id| id != target)
            .filter_map(|id| Some((id, self.candidate_evidence(id)?, self.evidence.len(id))))
            .filter(|&(_, m, n)| n >= p.zeta_reid as usize && m > threshold && m > own)
            .filter(|&(id, _, _)| self.occluded(obs, id).is_none())
            .filter(|&(id, _, _)| !p.anchor_reid || self.anchor_evidence.mean(id).is_none_or(|a| a > p.delta_reid))
            .max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0)))
            .map(|(id, m, n)| (id, m, n, own))
    }

    /// `rpf`: the tracked target's score fell to δ_sw or below, but it is seen in
    /// a view (front or back) the memory holds fewer than `min_view_samples`
    /// target samples of, so that view's classifiers cannot judge it yet: a target
    /// turning towards the camera after being followed from behind scores low
    /// because it is new to them, not because it is someone else. While no track
    /// overlaps its box (where trackers swap ids) and none outscores it, and the
    /// target has been certain since its id last could have moved to someone else
    /// (an id switch happens inside an overlap, and the wrong person, seen from the
    /// front, would otherwise be kept here once the boxes part), the tracker's id
    /// is trusted as in tracking: the target is kept, and learning goes on under
    /// the usual guards, which is how that view gets its samples.
    /// `None`: the rule does not apply, and the frame is judged as usual.
    fn unfamiliar_view(&mut self, obs: &[Observation], id: u64) -> Option<(bool, String)> {
        let p = self.params;
        if !(p.rule == Rule::Rpf && p.unfamiliar_view && self.state == LifecycleState::Tracking && self.confirmed) {
            return None;
        }
        let target = obs.iter().find(|o| o.id == id)?;
        let samples = target.view_samples.filter(|&n| n < p.min_view_samples)?;
        if target.score > p.delta_sw {
            return None;
        }
        let overlapped = overlap_by_others(target, obs).iter().any(|(_, share)| *share > p.overlap_guard);
        let outscored = obs.iter().any(|o| o.id != id && o.score > target.score);
        if overlapped || outscored {
            return None;
        }
        Some((
            true,
            format!(
                "target id {id} at {:.2} ≤ δ_sw, in a view the memory holds {samples} target sample{} of, certain since its id last could have moved, no track overlapping or outscoring it: kept",
                target.score,
                if samples == 1 { "" } else { "s" }
            ),
        ))
    }

    /// A frame in which the target's id is present with confidence `s`: (learn, reason).
    fn target_present(&mut self, id: u64, s: f32) -> (bool, String) {
        let p = self.params;
        if self.training_frames < p.initial_training_frames {
            // Still training the classifier: its confidence is not trusted yet.
            self.state = LifecycleState::InitialTraining;
            self.training_frames += 1;
            if self.training_frames >= p.initial_training_frames {
                self.state = LifecycleState::Tracking;
            }
            return (true, format!("initial training {}/{}: target id {id}", self.training_frames, p.initial_training_frames));
        }
        if s > p.delta_sw {
            self.state = LifecycleState::Tracking;
            (true, format!("target id {id} at {s:.2} > δ_sw"))
        } else {
            self.drop_target();
            (false, format!("target id {id} at {s:.2} ≤ δ_sw: dropped"))
        }
    }

    /// One frame with scores only (no boxes): the `paper` rule needs nothing else.
    pub fn step(&mut self, scores: &[(u64, f32)]) -> Decision {
        let obs: Vec<Observation> = scores
            .iter()
            .map(|&(id, score)| Observation { id, score, bbox: BBox::default(), anchor: None, witness: None, view_samples: None, lock_on: None })
            .collect();
        self.step_observed(&obs)
    }

    /// One frame: every present track's target confidence and box.
    pub fn step_observed(&mut self, obs: &[Observation]) -> Decision {
        let score_of = |id: u64| obs.iter().find(|o| o.id == id).map(|o| o.score);
        let rpf = self.params.rule == Rule::Rpf;
        let continuous = rpf && self.params.handover;
        if continuous {
            self.push_evidence(obs);
        }
        let was_training = self.state == LifecycleState::InitialTraining;
        let previous_target = self.target;
        let target_gone = self.target.is_some_and(|id| score_of(id).is_none());
        let relock = (rpf && self.params.initial_relock && was_training && target_gone).then(|| self.relock(obs)).flatten();
        let split = self.lock_on_split(obs);
        let (learn, reason) = if let Some(judged) = split {
            judged
        } else {
            match self.state {
                LifecycleState::Initial => (false, "no target chosen".to_string()),
                LifecycleState::InitialTraining | LifecycleState::Tracking => match self.target {
                    Some(id) if score_of(id).is_some() => match self.unfamiliar_view(obs, id) {
                        Some(kept) => kept,
                        None => self.target_present(id, score_of(id).expect("checked")),
                    },
                    Some(id) if let Some((to, iou)) = relock => {
                        self.target = Some(to);
                        let (learn, r) = self.target_present(to, score_of(to).expect("an observed track"));
                        (learn, format!("target id {id} absent, new track {to} on its last box (IoU {iou:.2}) continues it; {r}"))
                    }
                    Some(id) => {
                        self.target_absent();
                        (false, format!("target id {id} absent: kept, re-identifying"))
                    }
                    None => (false, "no target".into()),
                },
                LifecycleState::Reidentifying
                    if let Some((id, (by, share))) = self.absent.filter(|id| score_of(*id).is_some()).and_then(|id| Some((id, self.occluded(obs, id)?))) =>
                {
                    // Back behind someone: its score is that person's; judged once it is in view.
                    let r = self.step_reidentifying(obs);
                    (false, format!("target id {id} back behind track {by} (covered {share:.2}): its crop shows that track, not taken back yet; {r}"))
                }
                LifecycleState::Reidentifying if rpf && self.params.contested_return && self.absent.and_then(score_of).is_some() => {
                    self.contested_return(obs, self.absent.expect("checked"))
                }
                LifecycleState::Reidentifying if self.absent.and_then(score_of).is_some() => {
                    // The tracker brought the target's id back.
                    self.take_back(obs, self.absent.expect("checked"))
                }
                LifecycleState::Reidentifying => (false, self.step_reidentifying(obs)),
            }
        };
        let mut learn = learn;
        let mut reason = reason;
        if let (true, LifecycleState::Tracking, false, Some(target)) = (continuous, self.state, was_training, self.target.filter(|id| score_of(*id).is_some()))
        {
            if let Some((to, m, n, own)) = self.handover(obs, target) {
                self.target = Some(to);
                learn = false;
                reason =
                    format!("{reason}; its mean {own:.2} ≤ δ_reid, track {to}'s over its last {n} frames {m:.2} > it and δ_reid: handed over, not learned");
            }
        }
        let mut negatives: Vec<u64> = obs.iter().map(|o| o.id).filter(|id| Some(*id) != self.target).collect();
        let mut occluder_negatives = Vec::new();
        if let (true, Some(target)) = (rpf, self.target.and_then(|id| obs.iter().find(|o| o.id == id))) {
            let overlaps = overlap_by_others(target, obs);
            // A track overlapping the target shares its crop: not a clean negative.
            if self.params.skip_overlapping_negatives {
                negatives.retain(|id| overlaps.iter().all(|(o, share)| o != id || *share <= 0.0));
            }
            let mut overlapped = false;
            if learn && self.state == LifecycleState::Tracking {
                if let Some((other, share)) = overlaps.iter().copied().max_by(|a, b| a.1.total_cmp(&b.1)).filter(|(_, s)| *s > self.params.overlap_guard) {
                    learn = false;
                    overlapped = true;
                    reason = format!("{reason}; overlapped {share:.2} by track {other}: not learned");
                }
            }
            // The best other track, where it outscores the target.
            let rival = obs.iter().filter(|o| o.id != target.id).max_by(|a, b| a.score.total_cmp(&b.score)).filter(|o| o.score > target.score);
            // Not while someone outscores the target: then it may be the target behind, mislabelled.
            if overlapped && self.params.occluder_negatives && rival.is_none() {
                occluder_negatives = clean_occluders(target, obs, self.params.overlap_guard);
                if !occluder_negatives.is_empty() {
                    let ids: Vec<String> = occluder_negatives.iter().map(u64::to_string).collect();
                    reason = format!("{reason}, but track {} in front of it learned as other", ids.join(", "));
                }
            }
            if learn && self.state == LifecycleState::Tracking {
                self.calibration.push_target(target.score);
                for o in obs.iter().filter(|o| negatives.contains(&o.id)) {
                    self.calibration.push_other(o.score);
                }
            }
            if learn && self.state == LifecycleState::Tracking && self.params.outscored_guard {
                // A target the classifier ranks below someone else may be the wrong person: its crops would teach that.
                if let Some(rival) = rival {
                    learn = false;
                    reason = format!("{reason}; track {} outscores it ({:.2}): not learned", rival.id, rival.score);
                }
            }
            match self.state {
                // The chosen box vouches for the target while the classifier is trained.
                _ if was_training && learn => self.certain = self.certain.saturating_add(1),
                LifecycleState::Tracking => {
                    let p = self.params;
                    // A guard that fired above turned `learn` off: that frame is not certain either.
                    self.certain = if learn && target.score > p.delta_reid { self.certain.saturating_add(1) } else { 0 };
                    if p.learn_when_certain && learn && self.certain < p.zeta_reid {
                        learn = false;
                        reason = format!("{reason}; certain {} of {} frames: not learned yet", self.certain, p.zeta_reid);
                    }
                }
                _ => self.certain = 0,
            }
            // Where boxes overlap, or the id is new to being the target, it may be someone else's.
            // A loss clears the target, so a re-identification, a return, a relock or a
            // handover each makes it differ from the frame's start.
            let continued = self.target == previous_target;
            let overlapped_now = overlaps.iter().any(|(_, share)| *share > self.params.overlap_guard);
            self.confirmed = continued && !overlapped_now && (self.confirmed || self.certain > 0);
        } else if rpf {
            self.certain = 0;
            self.confirmed = false;
        }
        let evidence = if rpf && (self.state == LifecycleState::Reidentifying || continuous) {
            obs.iter().map(|o| (o.id, self.evidence.mean(o.id).unwrap_or(o.score))).collect()
        } else {
            obs.iter().map(|o| (o.id, o.score)).collect()
        };
        if let Some(t) = self.target.and_then(|id| obs.iter().find(|o| o.id == id)) {
            self.last_seen = Some((t.bbox, obs.iter().map(|o| o.id).filter(|id| *id != t.id).collect()));
        }
        Decision { state: self.state, target_id: self.target, learn, negatives, occluder_negatives, reason, evidence }
    }

    /// `rpf`: the target's absent id is back, but trackers swap ids exactly
    /// where the target was hidden, so it is not taken back on its word while
    /// another track has better evidence of being the target. Every track is
    /// judged as while re-identifying (this frame included); a track that
    /// qualifies is the target. Otherwise the returning id is the target again
    /// (above δ_sw, as in Algorithm 1) only if no track's evidence is above
    /// its own; if one is, it stays a candidate and is judged again next frame.
    fn contested_return(&mut self, obs: &[Observation], id: u64) -> (bool, String) {
        let r = self.reidentify_by_evidence(obs);
        if self.state == LifecycleState::Tracking {
            return (false, format!("target id {id} back, but {r}"));
        }
        let own = self.evidence.mean(id).unwrap_or(0.0);
        let rival = obs
            .iter()
            .filter(|o| o.id != id)
            .filter_map(|o| self.evidence.mean(o.id).map(|m| (o.id, m)))
            .filter(|(_, m)| *m > own)
            .max_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((rival, m)) = rival {
            return (false, format!("target id {id} back at {own:.2}, but track {rival}'s evidence is {m:.2}: contested; {r}"));
        }
        self.take_back(obs, id)
    }

    /// The target's absent id `id` (present in `obs`) is the target again if
    /// above δ_sw, as in Algorithm 1; at or below, it is dropped and the other
    /// tracks are candidates from this frame on.
    fn take_back(&mut self, obs: &[Observation], id: u64) -> (bool, String) {
        self.absent = None;
        self.target = Some(id);
        let score = obs.iter().find(|o| o.id == id).map_or(0.0, |o| o.score);
        let (learn, r) = self.target_present(id, score);
        if self.state == LifecycleState::Reidentifying {
            let r2 = self.step_reidentifying(obs);
            (learn, format!("back: {r}; {r2}"))
        } else {
            (learn, format!("back: {r}"))
        }
    }

    /// Re-identification among all tracks; returns the reason.
    fn step_reidentifying(&mut self, obs: &[Observation]) -> String {
        match self.params.rule {
            Rule::Paper => self.reidentify_by_streak(obs),
            Rule::Rpf => self.reidentify_by_evidence(obs),
        }
    }

    /// `paper`: > δ_reid for ζ_reid consecutive frames.
    fn reidentify_by_streak(&mut self, obs: &[Observation]) -> String {
        let score_of = |id: u64| obs.iter().find(|o| o.id == id).map(|o| o.score);
        let p = self.params;
        // Streaks survive only for tracks above δ_reid in this very frame.
        let mut next = HashMap::new();
        for o in obs {
            if o.score > p.delta_reid {
                next.insert(o.id, self.streaks.get(&o.id).copied().unwrap_or(0) + 1);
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
            return format!("track {id} above δ_reid {0} of {0} frames: re-identified", p.zeta_reid);
        }
        match self.streaks.iter().max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(a.0))) {
            Some((id, n)) => format!("re-identifying: track {id} above δ_reid {n} of {} frames", p.zeta_reid),
            None => "re-identifying: no track above δ_reid".into(),
        }
    }

    /// `rpf`: the mean of a track's last ζ_reid scores above δ_reid, the best
    /// of all tracks present; with `anchor_reid`, the anchor's mean over the
    /// same frames above δ_reid too.
    fn reidentify_by_evidence(&mut self, obs: &[Observation]) -> String {
        let p = self.params;
        if !p.handover {
            self.push_evidence(obs);
        }
        let mut ranked: Vec<(u64, f32, usize)> = obs
            .iter()
            .filter(|o| self.occluded(obs, o.id).is_none())
            .filter_map(|o| self.candidate_evidence(o.id).map(|m| (o.id, m, self.evidence.len(o.id))))
            .collect();
        ranked.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        let Some(&(id, evidence, n)) = ranked.first() else {
            return "re-identifying: no candidate".into();
        };
        let (threshold, which) = self.reid_threshold();
        // A candidate far above δ_reid while nobody else could be the target
        // needs fewer frames (clear_candidate.rs says why).
        let clear = n < p.zeta_reid as usize && clear_candidate::is_clear(&self.evidence, obs, id, p.clear_candidate_frames as usize, p.delta_reid, p.delta_sw);
        if (n >= p.zeta_reid as usize && evidence > threshold) || clear {
            // The learned extractor can be sure of a newcomer it has never been
            // shown as "other" (the open set); the anchor's features never
            // learned, so it has to be convinced on its own.
            if let (true, Some(a)) = (p.anchor_reid, self.anchor_evidence.mean(id)) {
                if a <= p.delta_reid {
                    return format!(
                        "re-identifying: best track {id} at {evidence:.2} over {n} frames > {which} {threshold:.2}, but the pretrained anchor's mean {a:.2} ≤ δ_reid"
                    );
                }
            }
            // The online learning can be sure of a newcomer who shares the one
            // trait that separated the target from everyone seen so far; a model
            // that never learned is asked too (the open set).
            let testimony = obs.iter().find(|o| o.id == id).and_then(|o| o.witness).filter(|_| p.witness);
            if let Some(t) = testimony {
                if !t.vouches() {
                    return format!(
                        "re-identifying: best track {id} at {evidence:.2} over {n} frames > {which} {threshold:.2}, but the witness finds it no more like the target than the median other ({:.2} ≤ {:.2})",
                        t.similarity, t.others_median
                    );
                }
            }
            self.target = Some(id);
            self.absent = None;
            self.state = LifecycleState::Tracking;
            self.clear_evidence_unless_continuous();
            let vouched = match testimony {
                Some(t) => format!(", the witness vouches ({:.2} > {:.2})", t.similarity, t.others_median),
                None => String::new(),
            };
            if clear {
                return format!(
                    "track {id}: its last {} scores above {:.2} and no other track above δ_sw {:.2}: clearly the target, re-identified{vouched}",
                    p.clear_candidate_frames,
                    clear_candidate::clear_score(p.delta_reid),
                    p.delta_sw
                );
            }
            let of = if p.evidence_streak { "lowest" } else { "mean" };
            return format!("track {id}: {of} of its last {n} scores {evidence:.2} > {which} {threshold:.2}, best of {}{vouched}: re-identified", ranked.len());
        }
        format!("re-identifying: best track {id} at {evidence:.2} over {n} frames ({which} {threshold:.2})")
    }

    /// `rpf`: a candidate's evidence of being the target, from its last ζ_reid
    /// scores: their mean (one dip does not reset it), or with `evidence_streak`
    /// their lowest (every frame above δ_reid, as the paper's consecutive frames).
    fn candidate_evidence(&self, id: u64) -> Option<f32> {
        if self.params.evidence_streak {
            self.evidence.min(id)
        } else {
            self.evidence.mean(id)
        }
    }

    /// `rpf`: what a candidate's evidence must exceed: the others' high
    /// quantile while it separates them from the target, within
    /// [calibration_floor, δ_reid]; δ_reid otherwise.
    fn reid_threshold(&self) -> (f32, &'static str) {
        let p = self.params;
        match self.calibration.separating_threshold(p.calibration_quantile).filter(|_| p.calibrated_reid) {
            Some(q) => (q.clamp(p.calibration_floor, p.delta_reid), "calibrated δ_reid"),
            None => (p.delta_reid, "δ_reid"),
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
        let d = l.step(&[(1, 0.9)]);
        assert_eq!((d.state, d.target_id, d.learn), (Initial, None, false));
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

    fn rpf_tracking(target: u64, others: &[Observation]) -> Lifecycle {
        let mut l = Lifecycle::new(LifecycleParams { rule: Rule::Rpf, initial_training_frames: 2, ..Default::default() });
        l.choose_target(target);
        let mut frame = vec![at(target, 0.9, 0.0)];
        frame.extend_from_slice(others);
        l.step_observed(&frame);
        l.step_observed(&frame);
        assert_eq!(l.state(), Tracking);
        l
    }

    /// A lifecycle under `params`, tracking target 1 after its initial training (two frames at 0.9).
    fn tracking_with(params: LifecycleParams) -> Lifecycle {
        let mut l = Lifecycle::new(params);
        l.choose_target(1);
        for _ in 0..params.initial_training_frames {
            l.step_observed(&[at(1, 0.9, 0.0)]);
        }
        l
    }

    /// Target 1 chosen, its 2 training frames seen (`initial_training_frames: 2`), then lost: re-identifying.
    fn lost_after_training(params: LifecycleParams) -> Lifecycle {
        let mut l = Lifecycle::new(params);
        l.choose_target(1);
        l.step_observed(&[at(1, 0.9, 0.0)]);
        l.step_observed(&[at(1, 0.9, 0.0)]);
        l.step_observed(&[]);
        l
    }

    /// A track at x with its feet at image row `bottom` (boxes 10 × 20), scoring `s`.
    fn feet_at(id: u64, s: f32, x: f32, bottom: f32) -> Observation {
        Observation { bbox: BBox { x, y: bottom - 20.0, w: 10.0, h: 20.0 }, ..at(id, s, x) }
    }

    /// A track at x (boxes 10 wide), scoring `s`.
    fn at(id: u64, s: f32, x: f32) -> Observation {
        Observation { id, score: s, bbox: BBox { x, y: 0.0, w: 10.0, h: 20.0 }, anchor: None, witness: None, view_samples: None, lock_on: None }
    }

    #[test]
    fn a_target_id_lost_in_initial_training_is_continued_by_a_new_track_on_its_last_box() {
        let params = LifecycleParams { rule: Rule::Rpf, initial_training_frames: 4, initial_relock: true, ..Default::default() };
        // Target 1 at x 0, track 2 beside it at x 30; everyone scores alike (untrained).
        let mut l = Lifecycle::new(params);
        l.choose_target(1);
        l.step_observed(&[at(1, 0.5, 0.0), at(2, 0.5, 30.0)]);
        l.step_observed(&[at(1, 0.5, 1.0), at(2, 0.5, 30.0)]);
        // The tracker restarts the target as track 3, a step further on.
        let d = l.step_observed(&[at(3, 0.5, 2.0), at(2, 0.5, 30.0)]);
        assert_eq!((d.state, d.target_id, d.learn), (InitialTraining, Some(3), true), "{}", d.reason);
        assert!(d.reason.contains("new track 3 on its last box"), "{}", d.reason);
        let d = l.step_observed(&[at(3, 0.5, 3.0), at(2, 0.5, 30.0)]);
        assert_eq!((d.state, d.target_id), (Tracking, Some(3)), "the training goes on to its end: {}", d.reason);

        // A track that was beside the target does not continue it, even on its box.
        let mut l = Lifecycle::new(params);
        l.choose_target(1);
        l.step_observed(&[at(1, 0.5, 0.0), at(2, 0.5, 5.0)]);
        let d = l.step_observed(&[at(2, 0.5, 0.0)]);
        assert_eq!((d.state, d.target_id), (Reidentifying, None), "{}", d.reason);

        // Nor does a new track away from its last box; and the paper's rule re-identifies as Algorithm 1 does.
        for (params, frame) in [(params, at(3, 0.5, 40.0)), (LifecycleParams { rule: Rule::Paper, ..params }, at(3, 0.5, 1.0))] {
            let mut l = Lifecycle::new(params);
            l.choose_target(1);
            l.step_observed(&[at(1, 0.5, 0.0)]);
            let d = l.step_observed(&[frame]);
            assert_eq!((d.state, d.target_id), (Reidentifying, None), "{}", d.reason);
        }
    }

    #[test]
    fn a_track_born_on_the_chosen_box_in_initial_training_takes_the_target_if_more_like_the_chosen_box() {
        let params = LifecycleParams { rule: Rule::Rpf, initial_training_frames: 4, zeta_reid: 2, lock_on_split: true, ..Default::default() };
        let like = |o: Observation, s: f32| Observation { lock_on: Some(s), ..o };
        let mut l = Lifecycle::new(params);
        l.choose_target(1);
        assert!(l.judging_lock_on());
        l.step_observed(&[like(at(1, 0.5, 0.0), 1.0), like(at(2, 0.5, 100.0), 0.6)]);
        l.step_observed(&[like(at(1, 0.5, 0.0), 0.9), like(at(2, 0.5, 100.0), 0.6)]);
        // Track 3 appears on target 1's box (covering half of it): the box held two people.
        let d = l.step_observed(&[like(at(1, 0.5, 0.0), 0.85), like(at(3, 0.5, 5.0), 0.85), like(at(2, 0.5, 100.0), 0.6)]);
        assert_eq!((d.state, d.target_id, d.learn), (InitialTraining, Some(1), false), "{}", d.reason);
        assert!(d.reason.contains("track 3 appeared on the target's box"), "{}", d.reason);
        // Apart, track 3 is more like the chosen box: after ζ_reid such frames it is the target.
        let d = l.step_observed(&[like(at(1, 0.5, 0.0), 0.75), like(at(3, 0.5, 30.0), 0.9), like(at(2, 0.5, 100.0), 0.6)]);
        assert_eq!((d.target_id, d.learn), (Some(1), false), "{}", d.reason);
        let d = l.step_observed(&[like(at(1, 0.5, 0.0), 0.75), like(at(3, 0.5, 40.0), 0.9), like(at(2, 0.5, 100.0), 0.6)]);
        assert_eq!((d.state, d.target_id, d.learn), (InitialTraining, Some(3), true), "{}", d.reason);
        assert!(d.reason.contains("track 3 is the target") && d.reason.contains("initial training 3/4"), "{}", d.reason);
        // The initial training goes on with track 3; a later birth on its box is not judged after it.
        let d = l.step_observed(&[like(at(3, 0.5, 40.0), 0.9), like(at(1, 0.5, 0.0), 0.75)]);
        assert_eq!((d.state, d.target_id), (Tracking, Some(3)), "{}", d.reason);
        assert!(!l.judging_lock_on());
        let d = l.step_observed(&[at(3, 0.9, 40.0), at(4, 0.1, 45.0)]);
        assert!(!d.reason.contains("appeared"), "{}", d.reason);

        // Off, or under the paper's rule, the id stays with the tracker.
        for params in [LifecycleParams { lock_on_split: false, ..params }, LifecycleParams { rule: Rule::Paper, ..params }] {
            let mut l = Lifecycle::new(params);
            l.choose_target(1);
            l.step_observed(&[like(at(1, 0.5, 0.0), 1.0)]);
            let d = l.step_observed(&[like(at(1, 0.5, 0.0), 0.85), like(at(3, 0.5, 5.0), 0.85)]);
            assert!(d.learn && d.target_id == Some(1), "{}", d.reason);
        }
    }

    #[test]
    fn the_outscored_guard_and_the_overlapping_negatives_switch_off_alone() {
        let rpf = LifecycleParams { rule: Rule::Rpf, initial_training_frames: 2, ..Default::default() };
        // Track 2 far away outscores the target: not learned with the guard, learned without.
        for (guard, learned) in [(true, false), (false, true)] {
            let mut l = tracking_with(LifecycleParams { outscored_guard: guard, ..rpf });
            let d = l.step_observed(&[at(1, 0.8, 0.0), at(2, 0.9, 100.0)]);
            assert_eq!(d.learn, learned, "outscored_guard {guard}: {}", d.reason);
        }
        // Track 2 overlapping the target a little (below the guard): a negative only without the switch.
        for (skip, negatives) in [(true, vec![3]), (false, vec![2, 3])] {
            let mut l = tracking_with(LifecycleParams { skip_overlapping_negatives: skip, ..rpf });
            let d = l.step_observed(&[at(1, 0.9, 0.0), at(2, 0.1, 9.0), at(3, 0.1, 200.0)]);
            assert!(d.learn, "{}", d.reason);
            assert_eq!(d.negatives, negatives, "skip_overlapping_negatives {skip}");
        }
    }

    #[test]
    fn rpf_does_not_learn_from_an_overlapped_target_nor_label_the_overlapping_track_other() {
        let mut l = rpf_tracking(1, &[at(2, 0.1, 100.0)]);
        let d = l.step_observed(&[at(1, 0.9, 0.0), at(2, 0.1, 5.0), at(3, 0.1, 200.0)]);
        assert_eq!((d.state, d.target_id, d.learn), (Tracking, Some(1), false), "{}", d.reason);
        assert!(d.reason.contains("overlapped 0.50 by track 2"), "{}", d.reason);
        assert_eq!(d.negatives, vec![3]);
        let d = l.step_observed(&[at(1, 0.9, 0.0), at(2, 0.1, 100.0)]);
        assert!(d.learn && d.negatives == vec![2]);
    }

    #[test]
    fn an_overlapped_target_is_not_learned_but_a_clean_occluder_in_front_of_it_is_learned_as_other() {
        let params = LifecycleParams { rule: Rule::Rpf, initial_training_frames: 2, occluder_negatives: true, ..Default::default() };
        let mut l = Lifecycle::new(params);
        l.choose_target(1);
        l.step_observed(&[at(1, 0.9, 0.0)]);
        l.step_observed(&[at(1, 0.9, 0.0)]);
        // Track 2 covers half the target, its feet lower in the image (nearer): its crop is its own.
        let d = l.step_observed(&[feet_at(1, 0.9, 0.0, 20.0), feet_at(2, 0.2, 5.0, 30.0)]);
        assert_eq!((d.state, d.target_id, d.learn), (Tracking, Some(1), false), "{}", d.reason);
        assert_eq!(d.occluder_negatives, vec![2], "{}", d.reason);
        assert!(d.reason.contains("track 2 in front of it learned as other"), "{}", d.reason);
        // Behind the target (feet higher): its crop shows the target, nothing is learned.
        let d = l.step_observed(&[feet_at(1, 0.9, 0.0, 20.0), feet_at(2, 0.2, 5.0, 15.0)]);
        assert!(!d.learn && d.occluder_negatives.is_empty(), "{}", d.reason);
        // In front but outscoring the target: it may be the target itself, after a swap.
        let d = l.step_observed(&[feet_at(1, 0.6, 0.0, 20.0), feet_at(2, 0.8, 5.0, 30.0)]);
        assert!(!d.learn && d.occluder_negatives.is_empty(), "{}", d.reason);
        // A clean frame learns as before and names no occluder.
        let d = l.step_observed(&[feet_at(1, 0.9, 0.0, 20.0), feet_at(2, 0.2, 50.0, 30.0)]);
        assert!(d.learn && d.negatives == vec![2] && d.occluder_negatives.is_empty(), "{}", d.reason);
        // Off, or under the paper's rule: never.
        let mut off = Lifecycle::new(LifecycleParams { occluder_negatives: false, ..params });
        off.choose_target(1);
        off.step_observed(&[at(1, 0.9, 0.0)]);
        off.step_observed(&[at(1, 0.9, 0.0)]);
        assert!(off.step_observed(&[feet_at(1, 0.9, 0.0, 20.0), feet_at(2, 0.2, 5.0, 30.0)]).occluder_negatives.is_empty());
    }

    #[test]
    fn a_track_behind_another_is_not_taken_back_re_identified_or_given_evidence_for_that_frame() {
        let params = LifecycleParams { rule: Rule::Rpf, initial_training_frames: 2, handover: true, skip_occluded_scores: true, ..Default::default() };
        // The demo's frame 127: id 1 comes back behind track 3 (feet 5 px higher, 0.375 of it
        // covered) and scores 0.84 on a crop that shows track 3's person.
        let mut l = tracking_with(params);
        assert_eq!(l.step_observed(&[feet_at(3, 0.5, 0.0, 30.0)]).state, Reidentifying);
        let d = l.step_observed(&[feet_at(3, 0.5, 0.0, 30.0), feet_at(1, 0.84, 5.0, 25.0)]);
        assert_eq!((d.state, d.target_id, d.learn), (Reidentifying, None, false), "{}", d.reason);
        assert!(d.reason.starts_with("target id 1 back behind track 3 (covered 0.38)"), "{}", d.reason);
        // In view again, it is taken back on its own score, as in Algorithm 1.
        let d = l.step_observed(&[feet_at(3, 0.5, 0.0, 30.0), feet_at(1, 0.8, 40.0, 25.0)]);
        assert_eq!((d.state, d.target_id, d.learn), (Tracking, Some(1), true), "{}", d.reason);
        // A candidate's frames behind another are not its evidence, nor is it re-identified in them:
        // track 2 scores 0.9 behind track 3 for five frames, then 0.6 in view.
        let mut l = lost_after_training(params);
        for _ in 0..5 {
            let d = l.step_observed(&[feet_at(3, 0.1, 0.0, 30.0), feet_at(2, 0.9, 5.0, 25.0)]);
            assert_eq!(d.state, Reidentifying, "{}", d.reason);
        }
        let d = l.step_observed(&[feet_at(3, 0.1, 0.0, 30.0), feet_at(2, 0.6, 40.0, 25.0)]);
        assert_eq!(d.state, Reidentifying, "one frame of evidence, 0.60: {}", d.reason);
        assert_eq!(d.evidence.iter().find(|(id, _)| *id == 2).map(|e| e.1), Some(0.6));
        // Off: the same frames re-identify it on the occluded crops.
        let mut off = lost_after_training(LifecycleParams { skip_occluded_scores: false, ..params });
        let states: Vec<_> = (0..5).map(|_| off.step_observed(&[feet_at(3, 0.1, 0.0, 30.0), feet_at(2, 0.9, 5.0, 25.0)]).state).collect();
        assert_eq!(states.last(), Some(&Tracking));
    }

    #[test]
    fn a_returning_target_id_is_not_taken_back_while_another_track_has_better_evidence() {
        let params = LifecycleParams { rule: Rule::Rpf, initial_training_frames: 2, contested_return: true, ..Default::default() };
        let tracking = || tracking_with(params);
        // Id 1 vanishes behind track 3, which then scores as the target for four frames.
        let mut l = tracking();
        assert_eq!(l.step_observed(&[at(3, 0.2, 50.0)]).state, Reidentifying);
        for _ in 0..4 {
            assert_eq!(l.step_observed(&[at(3, 0.8, 50.0)]).state, Reidentifying);
        }
        // Id 1 is back at 0.5, but track 3's evidence (its 5th frame, mean 0.80 > δ_reid) wins.
        let d = l.step_observed(&[at(1, 0.5, 0.0), at(3, 0.8, 50.0)]);
        assert_eq!((d.state, d.target_id, d.learn), (Tracking, Some(3), false), "{}", d.reason);
        assert!(d.reason.starts_with("target id 1 back, but track 3"), "{}", d.reason);
        // Better evidence that does not yet re-identify: id 1 stays a candidate, judged again next frame.
        let mut l = tracking();
        l.step_observed(&[]);
        l.step_observed(&[at(3, 0.6, 50.0)]);
        let d = l.step_observed(&[at(1, 0.5, 0.0), at(3, 0.6, 50.0)]);
        assert_eq!((d.state, d.target_id), (Reidentifying, None), "{}", d.reason);
        assert!(d.reason.contains("contested"), "{}", d.reason);
        let d = l.step_observed(&[at(1, 0.9, 0.0), at(3, 0.6, 50.0)]);
        assert_eq!((d.state, d.target_id, d.learn), (Tracking, Some(1), true), "id 1's evidence (0.70) now beats 0.60: {}", d.reason);
        // Uncontested, it is taken back at once, as in Algorithm 1.
        let mut l = tracking();
        l.step_observed(&[at(3, 0.2, 50.0)]);
        let d = l.step_observed(&[at(1, 0.5, 0.0), at(3, 0.2, 50.0)]);
        assert_eq!((d.state, d.target_id, d.learn), (Tracking, Some(1), true), "{}", d.reason);
    }

    #[test]
    fn a_doubtful_target_is_handed_over_to_a_track_that_passes_reidentification_and_a_confident_one_is_not() {
        let params = LifecycleParams { rule: Rule::Rpf, initial_training_frames: 2, handover: true, ..Default::default() };
        let tracking = || tracking_with(params);
        // The id has moved to someone else: it scores 0.5 (above δ_sw), while track 3 scores as the target.
        let mut l = tracking();
        for i in 0..4 {
            let d = l.step_observed(&[at(1, 0.5, 0.0), at(3, 0.8, 50.0)]);
            assert_eq!((d.state, d.target_id), (Tracking, Some(1)), "frame {i}: track 3 has {} of 5 frames: {}", i + 1, d.reason);
        }
        let d = l.step_observed(&[at(1, 0.5, 0.0), at(3, 0.8, 50.0)]);
        assert_eq!((d.state, d.target_id, d.learn), (Tracking, Some(3), false), "{}", d.reason);
        assert!(d.reason.contains("handed over"), "{}", d.reason);
        // The new target is learned from on the next frame, and id 1 is now a negative.
        let d = l.step_observed(&[at(1, 0.5, 0.0), at(3, 0.8, 50.0)]);
        assert_eq!((d.target_id, d.learn, d.negatives.clone()), (Some(3), true, vec![1]), "{}", d.reason);

        // A target above δ_reid keeps its place, whoever scores higher beside it.
        let mut l = tracking();
        for _ in 0..10 {
            let d = l.step_observed(&[at(1, 0.75, 0.0), at(3, 0.95, 50.0)]);
            assert_eq!(d.target_id, Some(1), "{}", d.reason);
        }
        // A rival whose mean is not above δ_reid does not take it.
        let mut l = tracking();
        for _ in 0..10 {
            let d = l.step_observed(&[at(1, 0.4, 0.0), at(3, 0.65, 50.0)]);
            assert_eq!(d.target_id, Some(1), "{}", d.reason);
        }
        // Without `handover`, the doubtful id is kept until it falls to δ_sw, as before.
        let mut l = tracking_with(LifecycleParams { handover: false, ..params });
        for _ in 0..10 {
            assert_eq!(l.step_observed(&[at(1, 0.5, 0.0), at(3, 0.8, 50.0)]).target_id, Some(1));
        }
    }

    #[test]
    fn with_handover_evidence_is_kept_while_tracking_but_starts_again_when_the_target_is_lost() {
        let mut l = tracking_with(LifecycleParams { rule: Rule::Rpf, initial_training_frames: 2, handover: true, ..Default::default() });
        // Track 3 scores like the target for five frames beside it (a confident target is not handed over).
        for _ in 0..5 {
            let d = l.step_observed(&[at(1, 0.9, 0.0), at(3, 0.85, 50.0)]);
            assert_eq!(d.target_id, Some(1), "{}", d.reason);
        }
        let d = l.step_observed(&[at(3, 0.85, 50.0)]);
        assert_eq!((d.state, d.target_id), (Reidentifying, None), "{}", d.reason);
        // The loss may be an id swap, so its scores from before do not count: five frames from here.
        for i in 0..4 {
            let d = l.step_observed(&[at(3, 0.85, 50.0)]);
            assert_eq!(d.state, Reidentifying, "frame {i}: {}", d.reason);
        }
        let d = l.step_observed(&[at(3, 0.85, 50.0)]);
        assert_eq!((d.state, d.target_id), (Tracking, Some(3)), "{}", d.reason);
    }

    #[test]
    fn a_clear_candidate_is_reidentified_after_clear_candidate_frames_and_a_rivalled_one_waits_zeta() {
        let params = LifecycleParams { rule: Rule::Rpf, initial_training_frames: 2, clear_candidate_frames: 2, ..Default::default() };
        // Far above δ_reid, nobody else above δ_sw: the second frame re-identifies.
        let mut l = lost_after_training(params);
        let d = l.step_observed(&[at(3, 0.93, 50.0), at(4, 0.10, 90.0)]);
        assert_eq!(d.state, Reidentifying, "{}", d.reason);
        let d = l.step_observed(&[at(3, 0.94, 50.0), at(4, 0.12, 90.0)]);
        assert_eq!((d.state, d.target_id), (Tracking, Some(3)), "{}", d.reason);
        assert!(d.reason.contains("clearly the target"), "{}", d.reason);
        // A second person above δ_sw could be the target: ζ_reid frames, as without the rule.
        let mut l = lost_after_training(params);
        for i in 0..4 {
            let d = l.step_observed(&[at(3, 0.93, 50.0), at(4, 0.40, 90.0)]);
            assert_eq!(d.state, Reidentifying, "frame {i}: {}", d.reason);
        }
        let d = l.step_observed(&[at(3, 0.93, 50.0), at(4, 0.40, 90.0)]);
        assert_eq!((d.state, d.target_id), (Tracking, Some(3)), "{}", d.reason);
        // Above δ_reid but not above (1 + δ_reid) / 2: ζ_reid frames too.
        let mut l = lost_after_training(params);
        for i in 0..4 {
            assert_eq!(l.step_observed(&[at(3, 0.8, 50.0)]).state, Reidentifying, "frame {i}");
        }
        assert_eq!(l.step_observed(&[at(3, 0.8, 50.0)]).target_id, Some(3));
        // Off (0), and under the paper's rule: ζ_reid frames.
        for params in [LifecycleParams { clear_candidate_frames: 0, ..params }, LifecycleParams { rule: Rule::Paper, ..params }] {
            let mut l = lost_after_training(params);
            for i in 0..4 {
                let d = l.step_observed(&[at(3, 0.94, 50.0)]);
                assert_eq!(d.state, Reidentifying, "{:?}, frame {i}: {}", params.rule, d.reason);
            }
            assert_eq!(l.step_observed(&[at(3, 0.94, 50.0)]).target_id, Some(3));
        }
    }

    #[test]
    fn rpf_judges_the_mean_of_the_last_zeta_scores_so_one_dip_does_not_reset() {
        let mut l = rpf_tracking(1, &[]);
        l.step_observed(&[]);
        for (i, s) in [0.9, 0.9, 0.6, 0.9].into_iter().enumerate() {
            let d = l.step_observed(&[at(7, s, 50.0)]);
            assert_eq!(d.state, Reidentifying, "frame {i}: {}", d.reason);
        }
        // 5th frame: mean (0.9+0.9+0.6+0.9+0.9)/5 = 0.84 > δ_reid although one frame was below.
        let d = l.step_observed(&[at(7, 0.9, 50.0)]);
        assert_eq!((d.state, d.target_id), (Tracking, Some(7)), "{}", d.reason);
        // The paper's rule would still wait: the dip reset its streak.
        let mut p = tracking(1);
        p.step(&[]);
        for s in [0.9, 0.9, 0.6, 0.9, 0.9] {
            assert_eq!(p.step(&[(7, s)]).state, Reidentifying);
        }
    }

    #[test]
    fn with_evidence_streak_a_dip_below_delta_reid_holds_a_candidate_back_for_zeta_frames() {
        let params = LifecycleParams { rule: Rule::Rpf, initial_training_frames: 2, evidence_streak: true, ..Default::default() };
        let mut l = lost_after_training(params);
        // The same scores the mean accepts at the 5th frame (previous test): the dip keeps it out.
        for (i, s) in [0.9, 0.9, 0.6, 0.9, 0.9, 0.9, 0.9].into_iter().enumerate() {
            let d = l.step_observed(&[at(7, s, 50.0)]);
            assert_eq!(d.state, Reidentifying, "frame {i}: {}", d.reason);
        }
        // Five frames above δ_reid since the dip: re-identified.
        let d = l.step_observed(&[at(7, 0.9, 50.0)]);
        assert_eq!((d.state, d.target_id), (Tracking, Some(7)), "{}", d.reason);
        assert!(d.reason.contains("scores 0.90 > δ_reid"), "the lowest of them is the evidence: {}", d.reason);
    }

    #[test]
    fn learn_when_certain_waits_zeta_certain_frames_after_an_overlap() {
        let mut l = Lifecycle::new(LifecycleParams { rule: Rule::Rpf, initial_training_frames: 5, learn_when_certain: true, ..Default::default() });
        l.choose_target(1);
        for _ in 0..5 {
            assert!(l.step_observed(&[at(1, 0.9, 0.0)]).learn, "initial training learns");
        }
        // Certain since the initial training: learning goes on.
        assert!(l.step_observed(&[at(1, 0.9, 0.0)]).learn);
        // An overlap: not learned, and the count starts again.
        assert!(!l.step_observed(&[at(1, 0.9, 0.0), at(2, 0.1, 5.0)]).learn);
        assert_eq!(l.certain_frames(), 0);
        for i in 1..5 {
            let d = l.step_observed(&[at(1, 0.9, 0.0)]);
            assert!(!d.learn && d.reason.contains(&format!("certain {i} of 5")), "{}", d.reason);
        }
        assert!(l.step_observed(&[at(1, 0.9, 0.0)]).learn, "the 5th certain frame is learned");
        // Above δ_sw but not above δ_reid: tracked, not certain, not learned.
        let d = l.step_observed(&[at(1, 0.5, 0.0)]);
        assert_eq!((d.state, d.learn, l.certain_frames()), (Tracking, false, 0));
    }

    #[test]
    fn a_target_new_to_the_memory_in_its_view_is_kept_while_nobody_overlaps_or_outscores_it() {
        let params = LifecycleParams { rule: Rule::Rpf, initial_training_frames: 2, unfamiliar_view: true, min_view_samples: 5, ..Default::default() };
        let in_view = |id, s, x, n| Observation { view_samples: Some(n), ..at(id, s, x) };
        let tracked = |params| {
            let mut l = Lifecycle::new(params);
            l.choose_target(1);
            for _ in 0..3 {
                l.step_observed(&[at(1, 0.9, 0.0), at(2, 0.2, 50.0)]);
            }
            l
        };
        // It turns into a view the memory holds 1 sample of and scores 0.30 ≤ δ_sw: kept, and learned from.
        let mut l = tracked(params);
        let d = l.step_observed(&[in_view(1, 0.3, 0.0, 1), in_view(2, 0.2, 50.0, 1)]);
        assert_eq!((d.state, d.target_id, d.learn), (Tracking, Some(1), true), "{}", d.reason);
        assert!(d.reason.contains("a view the memory holds 1 target sample of"), "{}", d.reason);
        // In a view the memory knows (5 samples), the same score drops it, as in Algorithm 1.
        let mut l = tracked(params);
        let d = l.step_observed(&[in_view(1, 0.3, 0.0, 5), in_view(2, 0.2, 50.0, 5)]);
        assert_eq!((d.state, d.target_id), (Reidentifying, None), "{}", d.reason);
        // So does another track outscoring it, or overlapping its box (where ids swap), or an unknown orientation.
        for frame in
            [[in_view(1, 0.3, 0.0, 1), in_view(2, 0.4, 50.0, 1)], [in_view(1, 0.3, 0.0, 1), in_view(2, 0.1, 4.0, 1)], [at(1, 0.3, 0.0), at(2, 0.2, 50.0)]]
        {
            let mut l = tracked(params);
            let d = l.step_observed(&frame);
            assert_eq!((d.state, d.target_id), (Reidentifying, None), "{}", d.reason);
        }
        // After an overlap, until the target is certain again: ids swap inside an overlap,
        // and the person now on the target's id may be the one who crossed.
        let mut l = tracked(params);
        l.step_observed(&[at(1, 0.9, 0.0), at(2, 0.2, 4.0)]);
        let d = l.step_observed(&[in_view(1, 0.3, 0.0, 1), in_view(2, 0.2, 50.0, 1)]);
        assert_eq!((d.state, d.target_id), (Reidentifying, None), "{}", d.reason);
        let mut l = tracked(params);
        l.step_observed(&[at(1, 0.9, 0.0), at(2, 0.2, 4.0)]);
        for s in [0.5, 0.9] {
            // Parted at 0.50: tracked, not certain; then certain at 0.90.
            l.step_observed(&[at(1, s, 0.0), at(2, 0.2, 50.0)]);
        }
        let d = l.step_observed(&[in_view(1, 0.3, 0.0, 1), in_view(2, 0.2, 50.0, 1)]);
        assert_eq!((d.state, d.target_id), (Tracking, Some(1)), "{}", d.reason);
        // Not after a parting without a certain frame.
        let mut l = tracked(params);
        l.step_observed(&[at(1, 0.9, 0.0), at(2, 0.2, 4.0)]);
        l.step_observed(&[at(1, 0.5, 0.0), at(2, 0.2, 50.0)]);
        let d = l.step_observed(&[in_view(1, 0.3, 0.0, 1), in_view(2, 0.2, 50.0, 1)]);
        assert_eq!((d.state, d.target_id), (Reidentifying, None), "{}", d.reason);
        // Nor right after a re-identification: until the new target has been certain once.
        let mut l = lost_after_training(params);
        for _ in 0..5 {
            l.step_observed(&[at(7, 0.9, 50.0)]);
        }
        assert_eq!((l.state(), l.target()), (Tracking, Some(7)));
        let d = l.step_observed(&[in_view(7, 0.3, 50.0, 1)]);
        assert_eq!((d.state, d.target_id), (Reidentifying, None), "{}", d.reason);
        let mut l = lost_after_training(params);
        for _ in 0..6 {
            l.step_observed(&[at(7, 0.9, 50.0)]);
        }
        let d = l.step_observed(&[in_view(7, 0.3, 50.0, 1)]);
        assert_eq!((d.state, d.target_id), (Tracking, Some(7)), "{}", d.reason);
        // Off, and under the paper's rule, it is dropped.
        for params in [LifecycleParams { unfamiliar_view: false, ..params }, LifecycleParams { rule: Rule::Paper, ..params }] {
            let mut l = tracked(params);
            let d = l.step_observed(&[in_view(1, 0.3, 0.0, 1), in_view(2, 0.2, 50.0, 1)]);
            assert_eq!((d.state, d.target_id), (Reidentifying, None), "{}", d.reason);
        }
    }

    #[test]
    fn anchor_reid_needs_the_anchor_convinced_too_and_judges_its_mean() {
        let params = LifecycleParams { rule: Rule::Rpf, initial_training_frames: 2, anchor_reid: true, ..Default::default() };
        let with = |id, s, a| Observation { anchor: Some(a), ..at(id, s, 50.0) };
        let mut l = lost_after_training(params);
        // A newcomer the learned classifier is sure of, the anchor is not: never re-identified.
        for _ in 0..20 {
            let d = l.step_observed(&[with(7, 0.95, 0.4)]);
            assert_eq!((d.state, d.target_id), (Reidentifying, None), "{}", d.reason);
        }
        assert!(l.step_observed(&[with(7, 0.95, 0.4)]).reason.contains("anchor's mean 0.40 ≤ δ_reid"));
        // The returning target: both agree over ζ_reid frames (one anchor dip does not reset).
        for a in [0.9, 0.9, 0.6, 0.9] {
            assert_eq!(l.step_observed(&[with(8, 0.9, a)]).state, Reidentifying);
        }
        let d = l.step_observed(&[with(8, 0.9, 0.9)]);
        assert_eq!((d.state, d.target_id), (Tracking, Some(8)), "{}", d.reason);
        // Without anchor scores (no anchor fitted, or no features) the learned evidence decides alone.
        let mut l = lost_after_training(params);
        let d = (0..5).map(|_| l.step_observed(&[at(7, 0.95, 50.0)])).last().expect("five frames");
        assert_eq!((d.state, d.target_id), (Tracking, Some(7)), "{}", d.reason);
    }

    #[test]
    fn a_candidate_the_witness_does_not_vouch_for_is_not_reidentified() {
        let params = LifecycleParams { rule: Rule::Rpf, initial_training_frames: 2, witness: true, ..Default::default() };
        let with = |id, s, similarity| Observation { witness: Some(Testimony { similarity, others_median: 0.3 }), ..at(id, s, 50.0) };
        let mut l = lost_after_training(params);
        // A newcomer the learned classifier is sure of and the witness is not: never re-identified.
        for _ in 0..20 {
            let d = l.step_observed(&[with(7, 0.95, 0.2)]);
            assert_eq!((d.state, d.target_id), (Reidentifying, None), "{}", d.reason);
        }
        assert!(l.step_observed(&[with(7, 0.95, 0.3)]).reason.contains("no more like the target than the median other (0.30 ≤ 0.30)"));
        // The returning target: the witness vouches on the frame that decides.
        for _ in 0..4 {
            assert_eq!(l.step_observed(&[with(8, 0.9, 0.7)]).state, Reidentifying);
        }
        let d = l.step_observed(&[with(8, 0.9, 0.7)]);
        assert_eq!((d.state, d.target_id), (Tracking, Some(8)), "{}", d.reason);
        assert!(d.reason.contains("the witness vouches (0.70 > 0.30)"), "{}", d.reason);
        // Switched off, its testimony is ignored.
        let mut l = lost_after_training(LifecycleParams { witness: false, ..params });
        let d = (0..5).map(|_| l.step_observed(&[with(7, 0.95, 0.2)])).last().expect("five frames");
        assert_eq!((d.state, d.target_id), (Tracking, Some(7)), "{}", d.reason);
    }
}
