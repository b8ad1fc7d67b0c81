//! The paper's online-continual-learning evaluation (Sec. IV-C, after Mai et
//! al. 2022): the target's identity is known in every frame; the frames where
//! it is present are split into 8 segments learned in order. After learning
//! segment i the model — extractor plus the ridge part classifiers fit on the
//! short-term memory as it is then — classifies every sample of segments
//! 0..=i; a[i][j] is the balanced accuracy (mean of the target and the
//! non-target recall) on segment j. r-mEAcc = mean_j a[7][j].
//!
//! Samples are the ground-truth boxes of every `every`-th frame (target 1,
//! everyone else 0), with keypoints, parts and orientation from perception,
//! cut and resized exactly as reid cuts them.

use std::path::Path;

use rpf_perception::detector::PersonBox;
use rpf_perception::image::RgbImage;
use rpf_perception::Perception;
use rpf_proto::{Patch, SampleLabel, TrainingSample, TrainingSamples};
use rpf_reid::classifier::PartClassifiers;
use rpf_reid::model::onnx_frame_path::OnnxFramePath;
use rpf_reid::model::{preprocess, weights, Extractor};
use rpf_reid::part_features::{part_features, PartFeatures};
use rpf_reid::patch::{crop_resize, RgbView};
use rpf_reid::short_term_memory::{MemorySample, ShortTermMemory};
use rpf_reid::ReidConfig;
use rpf_trainer::online_trainer::OnlineTrainer;
use rpf_trainer::TrainerConfig;
use serde::Serialize;

pub const SEGMENTS: usize = 8;

#[derive(Debug, thiserror::Error)]
pub enum OclEvalError {
    #[error("{0}")]
    Input(String),
    #[error(transparent)]
    Perception(#[from] rpf_engines::EngineError),
    #[error(transparent)]
    Model(#[from] rpf_reid::model::ModelError),
    #[error(transparent)]
    FramePath(#[from] rpf_reid::model::onnx_frame_path::FramePathError),
    #[error(transparent)]
    Trainer(#[from] rpf_trainer::online_trainer::TrainerError),
    #[error("ground truth")]
    GroundTruth(#[from] rpf_motchallenge::MotError),
    #[error("the trainer's weights do not fit the evaluation's extractor")]
    Weights(#[from] rpf_reid::model::weights::WeightsError),
}

/// One sampled frame's labelled samples.
#[derive(Debug, Clone)]
pub struct LabelledFrame {
    pub frame: u64,
    pub samples: TrainingSamples,
}

/// Samples from a MOTChallenge folder's gt for `target_id`, every `every`-th frame where the target is present.
pub fn collect(
    seq: &Path,
    target_id: u64,
    every: usize,
    perception: &mut Perception,
    reid: &ReidConfig,
    mut progress: impl FnMut(usize, usize),
) -> Result<Vec<LabelledFrame>, OclEvalError> {
    let gt = seq.join("gt/gt.txt");
    let rows = rpf_motchallenge::read_mot_file(&gt)?;
    let mut frames: std::collections::BTreeMap<u32, Vec<&rpf_motchallenge::MotRow>> = Default::default();
    for r in rows.iter().filter(|r| r.score != 0.0) {
        frames.entry(r.frame).or_default().push(r);
    }
    let present: Vec<u32> = frames.iter().filter(|(_, v)| v.iter().any(|r| r.id == target_id as i64)).map(|(f, _)| *f).collect();
    if present.len() < SEGMENTS {
        return Err(OclEvalError::Input(format!("{}: identity {target_id} is in {} frames, fewer than {SEGMENTS} segments", gt.display(), present.len())));
    }
    let chosen: Vec<u32> = present.iter().copied().step_by(every.max(1)).collect();
    let (w, h) = (reid.patch_width as usize, reid.patch_height as usize);
    let mut out = Vec::new();
    for (k, f) in chosen.iter().enumerate() {
        let path = seq.join(format!("img1/{f:06}.jpg"));
        let img = image::open(&path).map_err(|e| OclEvalError::Input(format!("{}: {e}", path.display())))?.into_rgb8();
        let img = RgbImage { width: img.width(), height: img.height(), data: img.into_raw() };
        let mut samples = Vec::new();
        for r in &frames[f] {
            let b = PersonBox { x1: r.x as f32, y1: r.y as f32, x2: (r.x + r.w) as f32, y2: (r.y + r.h) as f32, score: 1.0 };
            let d = perception.describe(&img, &b)?;
            let patch = crop_resize(RgbView { width: img.width, height: img.height, data: &img.data }, &d.bbox, w, h);
            samples.push(TrainingSample {
                sample_id: samples.len() as u64,
                frame_seq: *f as u64 - 1,
                track_id: r.id as u64,
                label: if r.id == target_id as i64 { SampleLabel::Target } else { SampleLabel::Other },
                orientation: d.orientation,
                parts: d.parts,
                patch: Patch { width: w as u32, height: h as u32, rgb: patch },
            });
        }
        out.push(LabelledFrame { frame: *f as u64 - 1, samples: TrainingSamples { frame_seq: *f as u64 - 1, samples, ..Default::default() } });
        progress(k + 1, chosen.len());
    }
    Ok(out)
}

#[derive(Debug, Clone, Serialize)]
pub struct OclResult {
    pub method: String,
    /// a[i][j] for j ≤ i.
    pub matrix: Vec<Vec<f64>>,
    /// Mean of each row: mean accuracy on the segments seen so far (the paper's Fig. 3).
    pub mean_accuracy: Vec<f64>,
    pub r_meacc: f64,
    pub steps: u64,
}

/// Part features of samples under `extractor`'s current weights (on ONNX Runtime when `onnx` is given).
fn features(extractor: &Extractor, onnx: Option<&Path>, samples: &[&TrainingSample], reid: &ReidConfig) -> Result<Vec<PartFeatures>, OclEvalError> {
    let mut session = onnx.map(|m| OnnxFramePath::build(m, extractor, reid.threads)).transpose()?;
    let mut out = Vec::with_capacity(samples.len());
    for chunk in samples.chunks(16) {
        let patches: Vec<&[u8]> = chunk.iter().map(|s| s.patch.rgb.as_slice()).collect();
        let x = preprocess::batch(&patches, reid.patch_width as usize, reid.patch_height as usize, tch::Device::Cpu);
        let fmap = match session.as_mut() {
            Some(s) => s.featuremap(&x)?,
            None => tch::no_grad(|| extractor.featuremap(&x, false)),
        };
        let parts: Vec<_> = chunk.iter().map(|s| s.parts).collect();
        let orientations: Vec<_> = chunk.iter().map(|s| s.orientation).collect();
        out.extend(part_features(&fmap, &parts, &orientations, reid.part_pooling));
    }
    Ok(out)
}

/// Learns the segments in order and fills the accuracy matrix. `trainer: None` is the fixed extractor.
pub fn evaluate(
    frames: &[LabelledFrame],
    reid: &ReidConfig,
    trainer: Option<&TrainerConfig>,
    steps_per_frame: f64,
    mut progress: impl FnMut(usize),
) -> Result<OclResult, OclEvalError> {
    let mut extractor = Extractor::new(reid.backbone, tch::Device::Cpu);
    extractor.load(Path::new(&reid.weights))?;
    let onnx = (reid.engine == rpf_reid::Engine::OnnxRuntime).then(|| Path::new(&reid.onnx_featuremap));
    let mut learner = trainer.map(|c| OnlineTrainer::new(c, &reid.model_spec(), tch::Device::Cpu)).transpose()?;
    let seg_len = frames.len().div_ceil(SEGMENTS);
    let segments: Vec<&[LabelledFrame]> = frames.chunks(seg_len).collect();
    let mut matrix = Vec::new();
    let mut credit = 0.0;
    for (i, seg) in segments.iter().enumerate() {
        for f in seg.iter() {
            if let Some(t) = learner.as_mut() {
                t.add_samples(&f.samples);
                credit += steps_per_frame;
                while credit >= 1.0 {
                    credit -= 1.0;
                    t.step();
                }
            }
        }
        if let Some(t) = learner.as_mut() {
            weights::apply(&mut extractor, &t.current_weights())?;
        }
        // Every sample seen so far, through the extractor as it is now (one pass).
        let seen: Vec<&TrainingSample> = segments[..=i].iter().flat_map(|seg| seg.iter().flat_map(|f| f.samples.samples.iter())).collect();
        let feats = features(&extractor, onnx, &seen, reid)?;
        // The classifiers as reid has them now: fit on its short-term memory
        // (the newest |S|/2 targets and |S|/2 others).
        let half = reid.short_term_size / 2;
        let (mut nt, mut no) = (0, 0);
        let mut recent = Vec::new();
        for k in (0..seen.len()).rev() {
            let is_t = seen[k].label == SampleLabel::Target;
            if (is_t && nt < half) || (!is_t && no < half) {
                recent.push(k);
                if is_t {
                    nt += 1
                } else {
                    no += 1
                }
            }
            if nt >= half && no >= half {
                break;
            }
        }
        let mut memory = ShortTermMemory::new(reid.short_term_size);
        for k in recent.into_iter().rev() {
            let s = seen[k];
            memory.push(MemorySample {
                id: k as u64,
                patch: vec![],
                parts: s.parts,
                orientation: s.orientation,
                label: s.label,
                features: feats[k].clone(),
                anchor: None,
                version: 0,
            });
        }
        let classifiers = PartClassifiers::fit(&memory, reid.ridge_lambda, reid.min_positive_samples);
        let mut row = Vec::new();
        let mut at = 0;
        for seg in &segments[..=i] {
            let n: usize = seg.iter().map(|f| f.samples.samples.len()).sum();
            let (mut tp, mut p, mut tn, mut neg) = (0.0, 0.0, 0.0, 0.0);
            for k in at..at + n {
                let says_target = classifiers.confidence(&feats[k]) > 0.5;
                if seen[k].label == SampleLabel::Target {
                    p += 1.0;
                    tp += says_target as u8 as f64
                } else {
                    neg += 1.0;
                    tn += !says_target as u8 as f64
                }
            }
            at += n;
            let recall = |a: f64, b: f64| if b == 0.0 { 1.0 } else { a / b };
            row.push((recall(tp, p) + recall(tn, neg)) / 2.0);
        }
        matrix.push(row);
        progress(i + 1);
    }
    let mean_accuracy: Vec<f64> = matrix.iter().map(|r| r.iter().sum::<f64>() / r.len() as f64).collect();
    let r_meacc = *mean_accuracy.last().unwrap_or(&0.0);
    let method = match trainer {
        None => "fixed extractor".to_string(),
        Some(c) => format!("OCL, memory {}", c.memory),
    };
    Ok(OclResult { method, matrix, mean_accuracy, r_meacc, steps: learner.map_or(0, |t| t.steps()) })
}
