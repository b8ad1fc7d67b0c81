//! Part features (docs/architecture.md §3): the masked average of the feature map
//! over each part's rows, the global average for the whole body, L2-normalised,
//! placed in the front or the back half of the 10 parts by orientation.
//!
//! Across the box's width the cells are averaged alike (`uniform`, the paper's)
//! or weighted towards the box's centre (`centred`, [`PartPooling`]): a detector
//! centres its box on the person, so the side columns hold most of the
//! background, which changes whenever the person or the robot moves.
//!
//! Index of a part feature: `orientation_half * 5 + part`, part in
//! head, torso, legs, feet, whole. An unknown orientation fills both halves:
//! the sample could be either view, so it trains and is scored by both rather
//! than being filed under front without saying so.

use rpf_proto::{BodyParts, Orientation};
use tch::{Kind, Tensor};

pub const PARTS: usize = 10;
pub const WHOLE: usize = 4;

rpf_proto::named_enum! {
    /// `[reid] part_pooling`: how a part's feature-map cells are weighted across the box's width.
    #[derive(Default)]
    pub enum PartPooling ("part pooling") {
        /// Every column alike: the masked average of the paper.
        #[default]
        Uniform = "uniform",
        /// A Gaussian across the width, σ = a third of it, centred on the box.
        Centred = "centred",
    }
}

impl PartPooling {
    /// The weight of each of `w` columns (summing to 1); `None` for `uniform`,
    /// which is the plain mean (computed as one, so the paper's path is unchanged to the bit).
    pub fn column_weights(self, w: i64) -> Option<Vec<f32>> {
        match self {
            PartPooling::Uniform => None,
            PartPooling::Centred => {
                let (mid, sigma) = ((w - 1) as f32 / 2.0, w as f32 / 3.0);
                let raw: Vec<f32> = (0..w).map(|c| (-0.5 * ((c as f32 - mid) / sigma).powi(2)).exp()).collect();
                let sum: f32 = raw.iter().sum();
                Some(raw.into_iter().map(|x| x / sum).collect())
            }
        }
    }
}

/// One person's part features and which are present.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PartFeatures {
    /// `PARTS` vectors of the feature-map channel count (zeros where not visible).
    pub features: Vec<Vec<f32>>,
    pub visible: [bool; PARTS],
}

impl PartFeatures {
    /// The whole-body feature of whichever view the person was seen in (the front
    /// half's, or the back's where only that view is filled; both are the same global average).
    pub fn whole_body(&self) -> Option<&[f32]> {
        [WHOLE, PARTS / 2 + WHOLE].into_iter().find(|&i| self.visible[i] && i < self.features.len()).map(|i| self.features[i].as_slice())
    }

    /// These features, computed for an unknown orientation (both halves filled),
    /// as they are for orientation `o`: the other half emptied. What a cache of
    /// features that must not depend on orientation gives back.
    pub fn for_orientation(&self, o: Orientation) -> PartFeatures {
        let keep: fn(usize) -> bool = match o {
            Orientation::Front => |k| k < PARTS / 2,
            Orientation::Back => |k| k >= PARTS / 2,
            Orientation::Unknown => |_| true,
        };
        let features = self.features.iter().enumerate().map(|(k, f)| if keep(k) { f.clone() } else { vec![0.0; f.len()] }).collect();
        PartFeatures { features, visible: std::array::from_fn(|k| self.visible[k] && keep(k)) }
    }
}

/// Cosine similarity of two L2-normalised features (their dot product).
pub fn similarity(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Rows `[top, bottom)` of an `h`-row grid covering the extent (at least one row).
pub fn rows_of(top: f32, bottom: f32, h: i64) -> (i64, i64) {
    let t = ((top.clamp(0.0, 1.0) * h as f32).floor() as i64).min(h - 1);
    let b = ((bottom.clamp(0.0, 1.0) * h as f32).ceil() as i64).clamp(t + 1, h);
    (t, b)
}

/// Row weights `[B, PARTS, H]` (each part's rows averaged, whole body over all
/// rows) and visibility `[B, PARTS]` (1.0 / 0.0) of a batch, on `device`.
pub fn part_masks(parts: &[BodyParts], orientations: &[Orientation], h: i64, device: tch::Device) -> (Tensor, Tensor) {
    let b = parts.len();
    let mut weights = vec![0.0f32; b * PARTS * h as usize];
    let mut visible = vec![0.0f32; b * PARTS];
    for (i, (p, o)) in parts.iter().zip(orientations).enumerate() {
        let halves: &[usize] = match o {
            Orientation::Front => &[0],
            Orientation::Back => &[5],
            Orientation::Unknown => &[0, 5],
        };
        let mut put = |slot: usize, (t, bt): (i64, i64)| {
            let base = (i * PARTS + slot) * h as usize;
            for r in t..bt {
                weights[base + r as usize] = 1.0 / (bt - t) as f32;
            }
            visible[i * PARTS + slot] = 1.0;
        };
        for &half in halves {
            for k in 0..4 {
                if p.visible[k] {
                    put(half + k, rows_of(p.extents[k].top, p.extents[k].bottom, h));
                }
            }
            put(half + WHOLE, (0, h));
        }
    }
    let w = Tensor::from_slice(&weights).view([b as i64, PARTS as i64, h]).to_device(device);
    let v = Tensor::from_slice(&visible).view([b as i64, PARTS as i64]).to_device(device);
    (w, v)
}

/// Part features `[B, PARTS, C]` of a feature map `[B, C, H, W]`: masked average
/// over the part's rows (the columns weighted by `pooling`), L2-normalised, zero
/// where not visible. Differentiable, so the trainer's losses use exactly what
/// the classifier sees.
pub fn pooled_parts(fmap: &Tensor, row_weights: &Tensor, visible: &Tensor, pooling: PartPooling) -> Tensor {
    let w = fmap.size()[3];
    let rows = match pooling.column_weights(w) {
        None => fmap.mean_dim([3i64].as_slice(), false, fmap.kind()),
        Some(columns) => {
            let columns = Tensor::from_slice(&columns).to_device(fmap.device()).to_kind(fmap.kind()).view([1, 1, 1, w]);
            (fmap * columns).sum_dim_intlist([3i64].as_slice(), false, fmap.kind())
        }
    }
    .transpose(1, 2); // [B, H, C]
    let pooled = row_weights.to_kind(fmap.kind()).bmm(&rows); // [B, PARTS, C]
    let norm = pooled.norm_scalaropt_dim(2, [2i64].as_slice(), true).clamp_min(1e-12);
    pooled / norm * visible.to_kind(fmap.kind()).unsqueeze(-1)
}

/// Part features of every person of a batch from its feature map `[B, C, H, W]`.
pub fn part_features(fmap: &Tensor, parts: &[BodyParts], orientations: &[Orientation], pooling: PartPooling) -> Vec<PartFeatures> {
    let (b, _c, h, _w) = fmap.size4().expect("a 4-d feature map");
    assert_eq!(b as usize, parts.len());
    let fmap = fmap.to_kind(Kind::Float).to_device(tch::Device::Cpu);
    let (weights, visible) = part_masks(parts, orientations, h, tch::Device::Cpu);
    let pooled = pooled_parts(&fmap, &weights, &visible, pooling);
    let pooled: Vec<Vec<Vec<f32>>> = Vec::<Vec<Vec<f32>>>::try_from(pooled).expect("f32 part features");
    let visible: Vec<Vec<f32>> = Vec::<Vec<f32>>::try_from(visible).expect("visibility");
    pooled.into_iter().zip(visible).map(|(features, v)| PartFeatures { features, visible: std::array::from_fn(|k| v[k] > 0.5) }).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rpf_proto::PartExtent;

    #[test]
    fn rows_cover_the_extent() {
        assert_eq!(rows_of(0.0, 0.18, 16), (0, 3));
        assert_eq!(rows_of(0.5, 0.5, 16), (8, 9));
        assert_eq!(rows_of(0.95, 1.0, 8), (7, 8));
    }

    #[test]
    fn centred_columns_weigh_the_middle_most_and_sum_to_one() {
        let w = PartPooling::Centred.column_weights(8).expect("centred pooling weighs its columns");
        assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert!((0..4).all(|c| (w[c] - w[7 - c]).abs() < 1e-7), "symmetric: {w:?}");
        assert!(w.windows(2).take(3).all(|p| p[0] < p[1]), "rising to the middle: {w:?}");
        assert_eq!(PartPooling::Uniform.column_weights(4), None, "uniform is the plain mean");
    }

    #[test]
    fn centred_pooling_weighs_the_columns_uniform_pooling_averages() {
        // H = 1, W = 4, C = 2: channel 0 rises to 10 at the edge column; channel 1 is 1
        // everywhere, so their ratio survives the L2 normalisation as the pooled channel 0.
        let values = Tensor::from_slice(&[0.0f32, 1.0, 2.0, 10.0]).view([1, 1, 1, 4]);
        let fmap = Tensor::cat(&[values, Tensor::ones([1, 1, 1, 4], (Kind::Float, tch::Device::Cpu))], 1);
        let rows = Tensor::from_slice(&[1.0f32; PARTS]).view([1, PARTS as i64, 1]);
        let visible = Tensor::from_slice(&[1.0f32; PARTS]).view([1, PARTS as i64]);
        let ratio = |p: PartPooling| {
            let f = pooled_parts(&fmap, &rows, &visible, p);
            f.double_value(&[0, 0, 0]) / f.double_value(&[0, 0, 1])
        };
        assert!((ratio(PartPooling::Uniform) - 13.0 / 4.0).abs() < 1e-5);
        let w = PartPooling::Centred.column_weights(4).expect("centred pooling weighs its columns");
        let expected = (w[1] + 2.0 * w[2] + 10.0 * w[3]) as f64;
        assert!((ratio(PartPooling::Centred) - expected).abs() < 1e-5);
        assert!(ratio(PartPooling::Centred) < ratio(PartPooling::Uniform), "the edge column counts less");
    }

    #[test]
    fn masked_pooling_averages_the_part_rows_and_normalises() {
        // C = 2, H = 4, W = 1; channel 0 = row index, channel 1 = 1.
        let data: Vec<f32> = vec![0.0, 1.0, 2.0, 3.0, 1.0, 1.0, 1.0, 1.0];
        let fmap = Tensor::from_slice(&data).view([1, 2, 4, 1]);
        let mut parts = BodyParts { visible: [true, false, false, true], ..Default::default() };
        parts.extents[0] = PartExtent { top: 0.0, bottom: 0.5 }; // rows 0,1 → (0.5, 1)
        parts.extents[3] = PartExtent { top: 0.75, bottom: 1.0 }; // row 3 → (3, 1)
        let pf = &part_features(&fmap, &[parts], &[Orientation::Back], PartPooling::Uniform)[0];
        assert_eq!(pf.visible, [false, false, false, false, false, true, false, false, true, true]);
        let n = (0.5f32 * 0.5 + 1.0).sqrt();
        assert!((pf.features[5][0] - 0.5 / n).abs() < 1e-6 && (pf.features[5][1] - 1.0 / n).abs() < 1e-6);
        let n = (9.0f32 + 1.0).sqrt();
        assert!((pf.features[8][0] - 3.0 / n).abs() < 1e-6);
        let whole = &pf.features[9];
        assert!(((whole[0] * whole[0] + whole[1] * whole[1]) - 1.0).abs() < 1e-6);
    }
}
