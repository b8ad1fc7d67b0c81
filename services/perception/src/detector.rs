//! YOLOX person detector on ONNX Runtime. Any YOLOX-format export works by
//! configuration alone: the input size is read from the model and the output
//! is decoded on the stride-8/16/32 grids that size implies.
//!
//! Pre-processing (as `../shared/models/README.md`): letterbox into the input
//! size, top-left aligned, scale `r = min(H/h, W/w)`, bilinear resize (PIL's,
//! which averages when downscaling: the reference figures were measured so), pad 114,
//! BGR 0–255, no normalisation. Decoding: `cx = (x + gx)·s`, `w = exp(w)·s`;
//! person score = objectness × person-class score (no argmax over classes).

use std::path::Path;

use rpf_engines::EngineError;
use serde::{Deserialize, Serialize};

use crate::image::{resize_bilinear, RgbImage};

/// YOLOX's largest stride: a run size must be a multiple of it.
const STRIDE: usize = 32;

/// A person box in image pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PersonBox {
    pub x1: f32,
    pub y1: f32,
    pub x2: f32,
    pub y2: f32,
    pub score: f32,
}

impl PersonBox {
    pub fn iou(&self, o: &PersonBox) -> f32 {
        let iw = (self.x2.min(o.x2) - self.x1.max(o.x1)).max(0.0);
        let ih = (self.y2.min(o.y2) - self.y1.max(o.y1)).max(0.0);
        let inter = iw * ih;
        let a = (self.x2 - self.x1) * (self.y2 - self.y1) + (o.x2 - o.x1) * (o.y2 - o.y1) - inter;
        if a > 0.0 {
            inter / a
        } else {
            0.0
        }
    }
}

/// The size the detector runs a frame at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum DetectorInput {
    /// The model's own input size (416×416 for YOLOX-nano): a frame that is not square
    /// is letterboxed into it and the rest is padding the model computes on.
    #[default]
    Model,
    /// The smallest multiple of the largest stride (32) that holds the letterboxed
    /// frame, at the same scale: 416×320 for PETS09's 768×576, 416×256 for the demo's
    /// 640×360. The model runs with its H and W freed (`rpf_engines::onnx_shape`).
    /// YOLOX is fully convolutional, so the padding it no longer computes on changes
    /// only what the lowest anchor points see: their scores can differ a little
    /// (recall and precision on PETS09 within 0.002; README, "Detection at the frame's own shape").
    Fitted,
}

pub struct YoloxDetector {
    session: ort::session::Session,
    input_name: String,
    /// The model's input size: the letterbox scale is `min(input_h / h, input_w / w)` in both modes.
    input_w: usize,
    input_h: usize,
    mode: DetectorInput,
    /// The size the last frame ran at, and its anchor points: (grid x, grid y, stride).
    run_size: (usize, usize),
    grid: Vec<(f32, f32, f32)>,
    pub score_floor: f32,
    pub nms_iou: f32,
    /// COCO index of the person class.
    person_class: usize,
}

/// Detector set-up errors name the model file.
fn model_err(path: &Path, reason: impl Into<String>) -> EngineError {
    EngineError::Model { path: path.display().to_string(), reason: reason.into() }
}

impl YoloxDetector {
    pub fn load(path: &Path, intra_threads: usize, score_floor: f32, nms_iou: f32) -> Result<Self, EngineError> {
        Self::load_with(path, intra_threads, score_floor, nms_iou, DetectorInput::Model)
    }

    pub fn load_with(path: &Path, intra_threads: usize, score_floor: f32, nms_iou: f32, mode: DetectorInput) -> Result<Self, EngineError> {
        let (session, declared) = match mode {
            DetectorInput::Model => (rpf_engines::onnx::load_session(path, intra_threads)?, None),
            DetectorInput::Fitted => {
                let (session, declared) = rpf_engines::onnx::load_session_free_spatial_dims(path, intra_threads)?;
                (session, Some(declared))
            }
        };
        let input = session.inputs().first().ok_or_else(|| model_err(path, "the model has no input"))?;
        // A freed model's session says H and W are free: the file's own sizes come from the rewrite.
        let shape: Vec<i64> = match declared {
            Some(d) => d.to_vec(),
            None => input.dtype().tensor_shape().map(|s| s.to_vec()).unwrap_or_default(),
        };
        if shape.len() != 4 || shape[1] != 3 || shape[2] <= 0 || shape[3] <= 0 {
            return Err(model_err(path, format!("input {:?} has shape {shape:?}; a YOLOX model takes [1, 3, H, W] with fixed H and W", input.name())));
        }
        let (input_h, input_w) = (shape[2] as usize, shape[3] as usize);
        if mode == DetectorInput::Fitted && (input_h % STRIDE != 0 || input_w % STRIDE != 0) {
            return Err(model_err(path, format!("input {shape:?}: H and W must be multiples of the largest stride, {STRIDE}")));
        }
        let mut detector = YoloxDetector {
            input_name: input.name().to_string(),
            session,
            input_w,
            input_h,
            mode,
            run_size: (0, 0),
            grid: Vec::new(),
            score_floor,
            nms_iou,
            person_class: 0,
        };
        detector.set_run_size((input_w, input_h));
        Ok(detector)
    }

    /// The model's input size (W, H).
    pub fn input_size(&self) -> (usize, usize) {
        (self.input_w, self.input_h)
    }

    pub fn mode(&self) -> DetectorInput {
        self.mode
    }

    /// The size (W, H) a frame of `width` × `height` runs at, and its letterbox scale.
    pub fn run_size_for(&self, width: usize, height: usize) -> ((usize, usize), f64) {
        let ((rw, rh), r) = self.letterbox(width, height);
        let (w, h) = (self.input_w, self.input_h);
        let size = match self.mode {
            DetectorInput::Model => (w, h),
            DetectorInput::Fitted => (rw.div_ceil(STRIDE).max(1) * STRIDE, rh.div_ceil(STRIDE).max(1) * STRIDE),
        };
        ((size.0.min(w), size.1.min(h)), r)
    }

    /// The size (W, H) a frame is resized to inside the model's input, and the scale.
    fn letterbox(&self, width: usize, height: usize) -> ((usize, usize), f64) {
        let r = (self.input_h as f64 / height as f64).min(self.input_w as f64 / width as f64);
        (((width as f64 * r) as usize, (height as f64 * r) as usize), r)
    }

    fn set_run_size(&mut self, size: (usize, usize)) {
        if self.run_size == size {
            return;
        }
        self.grid.clear();
        for stride in [8usize, 16, 32] {
            for gy in 0..size.1 / stride {
                for gx in 0..size.0 / stride {
                    self.grid.push((gx as f32, gy as f32, stride as f32));
                }
            }
        }
        self.run_size = size;
    }

    /// Letterboxed BGR planes of `img` at its run size, the run size, and the scale `r` it was resized by.
    pub fn preprocess(&self, img: &RgbImage) -> (Vec<f32>, (usize, usize), f32) {
        let ((w, h), r) = self.run_size_for(img.width as usize, img.height as usize);
        let ((rw, rh), _) = self.letterbox(img.width as usize, img.height as usize);
        let mut planes = vec![114.0f32; 3 * w * h];
        let plane = w * h;
        let resized = resize_bilinear(img, rw, rh);
        for y in 0..rh {
            for x in 0..rw {
                let (i, s) = (y * w + x, (y * rw + x) * 3);
                planes[i] = resized.data[s + 2] as f32;
                planes[plane + i] = resized.data[s + 1] as f32;
                planes[2 * plane + i] = resized.data[s] as f32;
            }
        }
        (planes, (w, h), r as f32)
    }

    /// Person boxes at or above the score floor, after NMS, best first.
    pub fn detect(&mut self, img: &RgbImage) -> Result<Vec<PersonBox>, EngineError> {
        let (planes, (w, h), r) = self.preprocess(img);
        self.set_run_size((w, h));
        let err = |source: ort::Error| EngineError::Session { path: "yolox".into(), what: "inference failed", source };
        let input = ort::value::Tensor::from_array(([1usize, 3, h, w], planes)).map_err(err)?;
        let outputs = self.session.run(ort::inputs![self.input_name.as_str() => input]).map_err(err)?;
        let (shape, data) = outputs[0].try_extract_tensor::<f32>().map_err(err)?;
        let per = *shape.last().unwrap_or(&0) as usize;
        if per < 6 || data.len() != self.grid.len() * per {
            return Err(EngineError::Model {
                path: "yolox".into(),
                reason: format!("output shape {:?} does not fit {} anchor points", shape.to_vec(), self.grid.len()),
            });
        }
        let mut boxes = Vec::new();
        for (k, &(gx, gy, s)) in self.grid.iter().enumerate() {
            let row = &data[k * per..(k + 1) * per];
            let score = row[4] * row[5 + self.person_class];
            if score < self.score_floor {
                continue;
            }
            let (cx, cy) = ((row[0] + gx) * s, (row[1] + gy) * s);
            let (bw, bh) = (row[2].exp() * s, row[3].exp() * s);
            boxes.push(PersonBox { x1: (cx - bw / 2.0) / r, y1: (cy - bh / 2.0) / r, x2: (cx + bw / 2.0) / r, y2: (cy + bh / 2.0) / r, score });
        }
        Ok(nms(boxes, self.nms_iou))
    }
}

/// Greedy non-maximum suppression: best first, dropping boxes overlapping a kept one by more than `iou`.
pub fn nms(mut boxes: Vec<PersonBox>, iou: f32) -> Vec<PersonBox> {
    boxes.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut keep: Vec<PersonBox> = Vec::new();
    for b in boxes {
        if keep.iter().all(|k| k.iou(&b) <= iou) {
            keep.push(b);
        }
    }
    keep
}

#[cfg(test)]
mod tests {
    use super::*;

    fn b(x: f32, s: f32) -> PersonBox {
        PersonBox { x1: x, y1: 0.0, x2: x + 10.0, y2: 20.0, score: s }
    }

    #[test]
    fn nms_keeps_the_best_of_overlapping_boxes() {
        let kept = nms(vec![b(0.0, 0.5), b(1.0, 0.9), b(30.0, 0.3)], 0.45);
        assert_eq!(kept, vec![b(1.0, 0.9), b(30.0, 0.3)]);
    }
}
