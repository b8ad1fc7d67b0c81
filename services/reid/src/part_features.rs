//! Part features (DESIGN.md §1, step 4): the masked average of the feature map
//! over each part's rows, the global average for the whole body, L2-normalised,
//! placed in the front or the back half of the 10 parts by orientation.
//!
//! Index of a part feature: `orientation_half * 5 + part`, part in
//! head, torso, legs, feet, whole; an unknown orientation fills the front half.

use rpf_proto::{BodyParts, Orientation};
use tch::{Kind, Tensor};

pub const PARTS: usize = 10;
pub const WHOLE: usize = 4;

/// One person's part features and which are present.
#[derive(Debug, Clone, PartialEq)]
pub struct PartFeatures {
    /// `PARTS` vectors of the feature-map channel count (zeros where not visible).
    pub features: Vec<Vec<f32>>,
    pub visible: [bool; PARTS],
}

/// Rows `[top, bottom)` of an `h`-row grid covering the extent (at least one row).
pub fn rows_of(top: f32, bottom: f32, h: i64) -> (i64, i64) {
    let t = ((top.clamp(0.0, 1.0) * h as f32).floor() as i64).min(h - 1);
    let b = ((bottom.clamp(0.0, 1.0) * h as f32).ceil() as i64).clamp(t + 1, h);
    (t, b)
}

/// Part features of every person of a batch from its feature map `[B, C, H, W]`.
pub fn part_features(fmap: &Tensor, parts: &[BodyParts], orientations: &[Orientation]) -> Vec<PartFeatures> {
    let (b, c, h, _w) = fmap.size4().expect("a 4-d feature map");
    assert_eq!(b as usize, parts.len());
    let fmap = fmap.to_kind(Kind::Float).to_device(tch::Device::Cpu);
    (0..b)
        .map(|i| {
            let f = fmap.get(i); // [C, H, W]
            let half = if orientations[i as usize] == Orientation::Back { 5 } else { 0 };
            let mut out = PartFeatures { features: vec![vec![0.0; c as usize]; PARTS], visible: [false; PARTS] };
            let p = &parts[i as usize];
            let mut put = |slot: usize, t: Tensor| {
                let v = &t / t.norm().clamp_min(1e-12);
                out.features[slot] = Vec::<f32>::try_from(v).expect("f32 vector");
                out.visible[slot] = true;
            };
            for k in 0..4 {
                if p.visible[k] {
                    let (t, bt) = rows_of(p.extents[k].top, p.extents[k].bottom, h);
                    put(half + k, f.narrow(1, t, bt - t).mean_dim([1i64, 2].as_slice(), false, Kind::Float));
                }
            }
            put(half + WHOLE, f.mean_dim([1i64, 2].as_slice(), false, Kind::Float));
            out
        })
        .collect()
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
    fn masked_pooling_averages_the_part_rows_and_normalises() {
        // C = 2, H = 4, W = 1; channel 0 = row index, channel 1 = 1.
        let data: Vec<f32> = vec![0.0, 1.0, 2.0, 3.0, 1.0, 1.0, 1.0, 1.0];
        let fmap = Tensor::from_slice(&data).view([1, 2, 4, 1]);
        let mut parts = BodyParts::default();
        parts.visible = [true, false, false, true];
        parts.extents[0] = PartExtent { top: 0.0, bottom: 0.5 }; // rows 0,1 → (0.5, 1)
        parts.extents[3] = PartExtent { top: 0.75, bottom: 1.0 }; // row 3 → (3, 1)
        let pf = &part_features(&fmap, &[parts], &[Orientation::Back])[0];
        assert_eq!(pf.visible, [false, false, false, false, false, true, false, false, true, true]);
        let n = (0.5f32 * 0.5 + 1.0).sqrt();
        assert!((pf.features[5][0] - 0.5 / n).abs() < 1e-6 && (pf.features[5][1] - 1.0 / n).abs() < 1e-6);
        let n = (9.0f32 + 1.0).sqrt();
        assert!((pf.features[8][0] - 3.0 / n).abs() < 1e-6);
        let whole = &pf.features[9];
        assert!(((whole[0] * whole[0] + whole[1] * whole[1]) - 1.0).abs() < 1e-6);
    }
}
