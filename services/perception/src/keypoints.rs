//! BlazePose landmarks (MediaPipe BlazePose GHUM landmark models, lite or full) on ONNX Runtime.
//!
//! The person box is padded to a square with a margin, sampled to 256×256 RGB
//! in [0, 1], and the 33 body landmarks come back in crop pixels, mapped here to
//! image pixels; visibility and presence are logits (sigmoid applied here).
//! The `_world` conversions also give the 3-D world landmarks (metres, origin
//! at the hips' centre, x to the image's right, y down, z away from the camera),
//! which `orientation` uses to tell a face towards the camera from a back.

use std::path::Path;

use rpf_engines::EngineError;

use crate::detector::PersonBox;
use crate::image::{sample_square, RgbImage};

pub const LANDMARKS: usize = 33;
const SIZE: usize = 256;

/// One landmark in image pixels.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Landmark {
    pub x: f32,
    pub y: f32,
    /// Probability that the point is visible (not occluded, in frame).
    pub visibility: f32,
    /// Probability that the point is present in the crop.
    pub presence: f32,
}

/// One person's pose.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Pose {
    /// The 33 body landmarks in image pixels.
    pub landmarks: Vec<Landmark>,
    /// The 33 world landmarks (x, y, z) in metres, when the model has that output.
    pub world: Option<Vec<[f32; 3]>>,
    /// Pose-present probability.
    pub present: f32,
}

pub struct BlazePose {
    session: ort::session::Session,
    input_name: String,
    /// Output indices: image landmarks, pose presence, world landmarks (by name; a cut model may lack the last two).
    outputs: (usize, Option<usize>, Option<usize>),
    /// Square side = margin × the box's longer side.
    pub margin: f32,
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

impl BlazePose {
    pub fn load(path: &Path, intra_threads: usize) -> Result<Self, EngineError> {
        let session = rpf_engines::onnx::load_session(path, intra_threads)?;
        let input = session.inputs().first().ok_or_else(|| EngineError::Model { path: path.display().to_string(), reason: "the model has no input".into() })?;
        let shape: Vec<i64> = input.dtype().tensor_shape().map(|s| s.to_vec()).unwrap_or_default();
        if shape.len() != 4 || shape[1] != SIZE as i64 || shape[2] != SIZE as i64 || shape[3] != 3 {
            return Err(EngineError::Model {
                path: path.display().to_string(),
                reason: format!("input {:?} has shape {shape:?}; the BlazePose landmark model takes [1, 256, 256, 3] (NHWC)", input.name()),
            });
        }
        let names: Vec<String> = session.outputs().iter().map(|o| o.name().to_string()).collect();
        let index = |n: &str| names.iter().position(|x| x == n);
        let landmarks = index("Identity").ok_or_else(|| EngineError::Model {
            path: path.display().to_string(),
            reason: format!("no output \"Identity\" (the image landmarks) among {names:?}"),
        })?;
        let outputs = (landmarks, index("Identity_1"), index("Identity_4"));
        Ok(BlazePose { input_name: input.name().to_string(), session, outputs, margin: 1.25 })
    }

    /// Whether this model gives world landmarks (the `_world` conversions).
    pub fn has_world_landmarks(&self) -> bool {
        self.outputs.2.is_some()
    }

    /// The square crop `(x0, y0, side)` around a box.
    pub fn crop_square(&self, b: &PersonBox) -> (f32, f32, f32) {
        let (cx, cy) = ((b.x1 + b.x2) / 2.0, (b.y1 + b.y2) / 2.0);
        let side = (b.x2 - b.x1).max(b.y2 - b.y1) * self.margin;
        (cx - side / 2.0, cy - side / 2.0, side)
    }

    /// The pose of the person in `b`.
    pub fn landmarks(&mut self, img: &RgbImage, b: &PersonBox) -> Result<Pose, EngineError> {
        let (x0, y0, side) = self.crop_square(b);
        let mut input = vec![0.0f32; SIZE * SIZE * 3];
        sample_square(img, x0 as f64, y0 as f64, side as f64, SIZE, |x, y, rgb| {
            let i = (y * SIZE + x) * 3;
            input[i] = rgb[0] / 255.0;
            input[i + 1] = rgb[1] / 255.0;
            input[i + 2] = rgb[2] / 255.0;
        });
        let err = |source: ort::Error| EngineError::Session { path: "blazepose".into(), what: "inference failed", source };
        let tensor = ort::value::Tensor::from_array(([1usize, SIZE, SIZE, 3], input)).map_err(err)?;
        let outputs = self.session.run(ort::inputs![self.input_name.as_str() => tensor]).map_err(err)?;
        let (lm_at, present_at, world_at) = self.outputs;
        let (_, lm) = outputs[lm_at].try_extract_tensor::<f32>().map_err(err)?;
        let present = present_at.map(|i| outputs[i].try_extract_tensor::<f32>().map(|(_, p)| p[0])).transpose().map_err(err)?;
        if lm.len() < LANDMARKS * 5 {
            return Err(EngineError::Model { path: "blazepose".into(), reason: format!("{} landmark values, expected ≥ {}", lm.len(), LANDMARKS * 5) });
        }
        let world = match world_at {
            Some(i) => {
                let (_, w) = outputs[i].try_extract_tensor::<f32>().map_err(err)?;
                if w.len() < LANDMARKS * 3 {
                    return Err(EngineError::Model {
                        path: "blazepose".into(),
                        reason: format!("{} world landmark values, expected ≥ {}", w.len(), LANDMARKS * 3),
                    });
                }
                Some((0..LANDMARKS).map(|k| [w[k * 3], w[k * 3 + 1], w[k * 3 + 2]]).collect())
            }
            None => None,
        };
        let scale = side / SIZE as f32;
        let landmarks = (0..LANDMARKS)
            .map(|k| {
                let v = &lm[k * 5..k * 5 + 5];
                Landmark { x: x0 + v[0] * scale, y: y0 + v[1] * scale, visibility: sigmoid(v[3]), presence: sigmoid(v[4]) }
            })
            .collect();
        Ok(Pose { landmarks, world, present: present.unwrap_or(1.0) })
    }
}
