//! The re-identification witness (`[reid] witness`): a second, fixed person
//! embedder asked once more before a candidate is re-identified.
//!
//! Why: the online learning fits the extractor and the ridge to what separates
//! the target from the people seen so far. On PETS09 task 11 that is the red of
//! the target's jacket: when the target has left, a woman in a red jacket enters
//! and scores 0.92 at once, while everyone seen before scores 0.00. A model that
//! never learned cannot have taken that shortcut. OpenVINO's
//! `person-reidentification-retail-0248` was trained on other data than the
//! OSNet the anchor and the trainer start from, so its errors are its own: on
//! PETS09's ground-truth crops it puts the target's later crops at 0.76 mean
//! nearest-neighbour cosine to its earlier ones, and that woman at 0.18 (README,
//! "The re-identification witness").
//!
//! The question it answers has no threshold of its own: is the candidate more
//! like the target's memory samples than the memory's own "other" samples
//! typically are? The candidate's highest cosine to a target sample must exceed
//! the median, over the "other" samples, of each one's highest cosine to a
//! target sample. The memory's negatives so calibrate the witness for each
//! recording and each target.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use rpf_engines::EngineError;
use rpf_proto::SampleLabel;

use crate::short_term_memory::ShortTermMemory;

/// The witness model's fixed input: NHWC, BGR 0–255.
const HEIGHT: usize = 256;
const WIDTH: usize = 128;

/// What the witness said of one candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Testimony {
    /// The candidate's highest cosine similarity to a target sample.
    pub similarity: f32,
    /// The median over the memory's "other" samples of the same.
    pub others_median: f32,
}

impl Testimony {
    /// The candidate is more like the target than the typical other.
    pub fn vouches(&self) -> bool {
        self.similarity > self.others_median
    }
}

pub struct Witness {
    session: ort::session::Session,
    path: String,
    input_name: String,
    /// Embeddings of memory samples by sample id (a sample's patch never changes).
    embedded: HashMap<u64, Vec<f32>>,
}

impl Witness {
    /// Opens the embedder; patches must be `patch` = (width, height) = 128 × 256, its input.
    pub fn open(path: &Path, threads: usize, patch: (usize, usize)) -> Result<Witness, EngineError> {
        let name = path.display().to_string();
        if patch != (WIDTH, HEIGHT) {
            return Err(EngineError::Model {
                path: name,
                reason: format!("the witness takes 128 × 256 patches; [reid] patch_width × patch_height is {} × {}", patch.0, patch.1),
            });
        }
        let session = rpf_engines::onnx::load_session(path, threads)?;
        let input = session.inputs().first().ok_or_else(|| EngineError::Model { path: name.clone(), reason: "the model has no input".into() })?;
        let shape: Vec<i64> = input.dtype().tensor_shape().map(|s| s.to_vec()).unwrap_or_default();
        if shape.len() != 4 || shape[1] != HEIGHT as i64 || shape[2] != WIDTH as i64 || shape[3] != 3 {
            return Err(EngineError::Model {
                path: name,
                reason: format!("input {:?} has shape {shape:?}; the witness takes [1, 256, 128, 3] (NHWC, BGR 0-255)", input.name()),
            });
        }
        let input_name = input.name().to_string();
        Ok(Witness { session, path: name, input_name, embedded: HashMap::new() })
    }

    /// Embeds the memory's samples not embedded yet and forgets those it no longer holds.
    fn update(&mut self, memory: &ShortTermMemory) -> Result<(), EngineError> {
        let held: HashSet<u64> = memory.iter().map(|s| s.id).collect();
        self.embedded.retain(|id, _| held.contains(id));
        for s in memory.iter().filter(|s| !s.patch.is_empty()) {
            if !self.embedded.contains_key(&s.id) {
                let e = embed(&mut self.session, &self.input_name, &self.path, &s.patch)?;
                self.embedded.insert(s.id, e);
            }
        }
        Ok(())
    }

    /// What the witness says of each candidate patch; `None` where it cannot
    /// judge (no target or no "other" sample with a patch in memory).
    pub fn testify(&mut self, candidates: &[&[u8]], memory: &ShortTermMemory) -> Result<Vec<Option<Testimony>>, EngineError> {
        self.update(memory)?;
        let embedded = &self.embedded;
        let of = |label| -> Vec<&Vec<f32>> { memory.iter().filter(|s| s.label == label).filter_map(|s| embedded.get(&s.id)).collect() };
        let (targets, others) = (of(SampleLabel::Target), of(SampleLabel::Other));
        if targets.is_empty() || others.is_empty() {
            return Ok(vec![None; candidates.len()]);
        }
        let nearest = |e: &[f32]| targets.iter().map(|t| crate::part_features::similarity(t, e)).fold(f32::NEG_INFINITY, f32::max);
        let mut reference: Vec<f32> = others.iter().map(|o| nearest(o)).collect();
        reference.sort_by(f32::total_cmp);
        let others_median = median(&reference);
        let similarities: Vec<f32> =
            candidates.iter().map(|c| embed(&mut self.session, &self.input_name, &self.path, c).map(|e| nearest(&e))).collect::<Result<_, _>>()?;
        Ok(similarities.into_iter().map(|similarity| Some(Testimony { similarity, others_median })).collect())
    }
}

/// The L2-normalised embedding of one RGB patch (`WIDTH` × `HEIGHT` × 3); `path` names the model in errors.
fn embed(session: &mut ort::session::Session, input: &str, path: &str, rgb: &[u8]) -> Result<Vec<f32>, EngineError> {
    let err = |source: ort::Error| EngineError::Session { path: path.to_string(), what: "inference failed", source };
    if rgb.len() != WIDTH * HEIGHT * 3 {
        return Err(EngineError::Model { path: path.to_string(), reason: format!("a patch of {} bytes, expected {}", rgb.len(), WIDTH * HEIGHT * 3) });
    }
    let bgr: Vec<f32> = rgb.chunks_exact(3).flat_map(|p| [p[2] as f32, p[1] as f32, p[0] as f32]).collect();
    let tensor = ort::value::Tensor::from_array(([1usize, HEIGHT, WIDTH, 3], bgr)).map_err(err)?;
    let outputs = session.run(ort::inputs![input => tensor]).map_err(err)?;
    let (_, e) = outputs[0].try_extract_tensor::<f32>().map_err(err)?;
    let norm = e.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-12);
    Ok(e.iter().map(|x| x / norm).collect())
}

/// The median of sorted values (the mean of the middle two for an even count).
fn median(sorted: &[f32]) -> f32 {
    let n = sorted.len();
    if n % 2 == 1 {
        sorted[n / 2]
    } else {
        (sorted[n / 2 - 1] + sorted[n / 2]) / 2.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_median_of_an_even_count_is_the_mean_of_the_middle_two() {
        assert_eq!(median(&[0.1, 0.2, 0.6]), 0.2);
        assert!((median(&[0.1, 0.2, 0.4, 0.9]) - 0.3).abs() < 1e-6);
    }

    #[test]
    fn a_testimony_vouches_only_above_the_others_median() {
        assert!(Testimony { similarity: 0.5, others_median: 0.3 }.vouches());
        assert!(!Testimony { similarity: 0.3, others_median: 0.3 }.vouches());
    }
}
