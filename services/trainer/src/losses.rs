//! The extractor's training loss (Eq. 1–2, after BPBreID):
//!
//! L_F = CE(h_g) + CE(h_c) + L_triplet^parts
//!
//! - h_g: the global embedding (OSNet's `fc` output, ResNet's pooled map),
//!   h_c: the five part features of the sample's orientation concatenated;
//!   each goes through a 2-class target/other linear head of its orientation
//!   (front/unknown or back), cross-entropy with label smoothing;
//! - part-averaged batch-hard triplet loss: anchors are the batch's targets;
//!   d(i, j) = mean over the parts visible in both of ‖F_k^i − F_k^j‖₂, the
//!   parts taken by meaning (head, torso, legs, feet, whole body) whatever the
//!   orientation, so a front and a back view of the target are still compared;
//!   the hardest positive is the farthest target, the hardest negative the
//!   nearest other; hinge at the margin.
//!
//! Everything is also returned per sample: keyframe selection and MIR need
//! the loss of individual samples.

use tch::nn::{self, Module};
use tch::{Kind, Reduction, Tensor};

use rpf_model::part_features::PARTS;

/// The four 2-class heads.
#[derive(Debug)]
pub struct Heads {
    global: [nn::Linear; 2],
    concat: [nn::Linear; 2],
}

impl Heads {
    pub fn new(p: &nn::Path, global_dim: i64, channels: i64) -> Heads {
        let half = (PARTS / 2) as i64;
        Heads {
            global: [nn::linear(p / "global_front", global_dim, 2, Default::default()), nn::linear(p / "global_back", global_dim, 2, Default::default())],
            concat: [
                nn::linear(p / "parts_front", half * channels, 2, Default::default()),
                nn::linear(p / "parts_back", half * channels, 2, Default::default()),
            ],
        }
    }
}

/// What the loss needs of a batch.
pub struct LossInput<'a> {
    /// `[B, D]` global embeddings.
    pub global: &'a Tensor,
    /// `[B, PARTS, C]` part features (zeros where invisible).
    pub parts: &'a Tensor,
    /// `[B, PARTS]` visibility (1.0 / 0.0).
    pub visible: &'a Tensor,
    /// `[B]` int64: 1 target, 0 other.
    pub labels: &'a Tensor,
    /// `[B]` 1.0 for back views, 0.0 for front or unknown.
    pub back: &'a Tensor,
}

/// Per-sample terms `[B]`; `triplet` is 0 for samples that are not anchors.
pub struct LossTerms {
    pub ce_global: Tensor,
    pub ce_parts: Tensor,
    pub triplet: Tensor,
    /// `[B]` 1.0 where the sample is an anchor (a target).
    pub anchors: Tensor,
}

impl LossTerms {
    /// The batch loss: mean CE terms plus the mean triplet over anchors.
    pub fn total(&self) -> Tensor {
        let n_anchors = self.anchors.sum(Kind::Float).clamp_min(1.0);
        self.ce_global.mean(Kind::Float) + self.ce_parts.mean(Kind::Float) + self.triplet.sum(Kind::Float) / n_anchors
    }

    /// Each sample's own loss on the same scale as [`LossTerms::total`].
    pub fn per_sample(&self) -> Tensor {
        &self.ce_global + &self.ce_parts + &self.triplet
    }
}

/// Cross-entropy of `[B, 2]` logits from the sample's orientation head.
fn orientation_ce(front: &Tensor, back_logits: &Tensor, back: &Tensor, labels: &Tensor, smoothing: f64) -> Tensor {
    let b = back.unsqueeze(-1);
    let logits: Tensor = front * (b.ones_like() - &b) + back_logits * &b;
    logits.cross_entropy_loss::<Tensor>(labels, None, Reduction::None, -100, smoothing)
}

/// Semantic parts `[B, 5, C]` and their visibility `[B, 5]`: the front and back
/// halves folded (only one half of a sample is ever filled).
pub fn semantic_parts(parts: &Tensor, visible: &Tensor) -> (Tensor, Tensor) {
    let half = (PARTS / 2) as i64;
    let n: Tensor = visible.narrow(1, 0, half) + visible.narrow(1, half, half);
    // An unknown orientation fills both halves with the same feature: their mean is that feature.
    let p = (parts.narrow(1, 0, half) + parts.narrow(1, half, half)) / n.clamp_min(1.0).unsqueeze(-1);
    let v = n.clamp_max(1.0);
    (p, v)
}

/// Part-averaged distances `[B, B]`.
pub fn part_distances(parts5: &Tensor, visible5: &Tensor) -> Tensor {
    // Per part [5, B, B]; cdist's gradient is defined at zero distance.
    let x = parts5.transpose(0, 1);
    let d = Tensor::cdist(&x, &x, 2.0, None::<i64>);
    let v = visible5.transpose(0, 1); // [5, B]
    let both = v.unsqueeze(2) * v.unsqueeze(1); // [5, B, B]
    (d * &both).sum_dim_intlist([0i64].as_slice(), false, Kind::Float) / both.sum_dim_intlist([0i64].as_slice(), false, Kind::Float).clamp_min(1.0)
}

/// Batch-hard triplet per anchor `[B]` (0 where not a target) from distances `[B, B]`.
pub fn batch_hard_triplet(dist: &Tensor, labels: &Tensor, margin: f64) -> (Tensor, Tensor) {
    let is_t = labels.to_kind(Kind::Float);
    let same = is_t.unsqueeze(1) * is_t.unsqueeze(0); // anchor target, other target
    let neg = is_t.unsqueeze(1) * (is_t.ones_like() - &is_t).unsqueeze(0); // anchor target, other non-target
    let hardest_pos = (dist * &same).amax([1i64].as_slice(), false);
    let big = dist.max().detach() + 1.0;
    let not_neg: Tensor = neg.ones_like() - &neg;
    let hardest_neg = (dist * &neg + not_neg * big).amin([1i64].as_slice(), false);
    let has_neg = neg.sum_dim_intlist([1i64].as_slice(), false, Kind::Float).clamp_max(1.0);
    let anchors = &is_t * has_neg;
    let loss = (hardest_pos - hardest_neg + margin).relu() * &anchors;
    (loss, anchors)
}

pub fn loss_terms(heads: &Heads, input: &LossInput<'_>, label_smoothing: f64, margin: f64) -> LossTerms {
    let (b, _, c) = input.parts.size3().expect("[B, PARTS, C]");
    let half = (PARTS / 2) as i64;
    let ce_global = orientation_ce(&heads.global[0].forward(input.global), &heads.global[1].forward(input.global), input.back, input.labels, label_smoothing);
    // The sample's own half: front slots for front/unknown, back slots for back.
    let bk = input.back.view([b, 1, 1]);
    let own: Tensor = input.parts.narrow(1, 0, half) * (bk.ones_like() - &bk) + input.parts.narrow(1, half, half) * &bk;
    let concat = own.reshape([b, half * c]);
    let ce_parts = orientation_ce(&heads.concat[0].forward(&concat), &heads.concat[1].forward(&concat), input.back, input.labels, label_smoothing);
    let (p5, v5) = semantic_parts(input.parts, input.visible);
    let (triplet, anchors) = batch_hard_triplet(&part_distances(&p5, &v5), input.labels, margin);
    LossTerms { ce_global, ce_parts, triplet, anchors }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-5
    }

    #[test]
    fn cross_entropy_with_label_smoothing_by_hand() {
        // logits (2, 0), label 0, smoothing 0.1: targets (0.95, 0.05).
        // log-softmax = (2 − ln(e²+1), −ln(e²+1)); loss = 0.95·0.126928 + 0.05·2.126928.
        let front = Tensor::from_slice(&[2.0f32, 0.0]).view([1, 2]);
        let back_logits = Tensor::from_slice(&[0.0f32, 9.0]).view([1, 2]);
        let labels = Tensor::from_slice(&[0i64]);
        let lse = (2f64.exp() + 1.0).ln();
        let want = 0.95 * (lse - 2.0) + 0.05 * lse;
        let got = orientation_ce(&front, &back_logits, &Tensor::from_slice(&[0.0f32]), &labels, 0.1).double_value(&[0]);
        assert!(close(got, want), "{got} vs {want}");
        // A back view uses the back head: logits (0, 9), label 0.
        let lse = (1.0 + 9f64.exp()).ln();
        let want = 0.95 * lse + 0.05 * (lse - 9.0);
        let got = orientation_ce(&front, &back_logits, &Tensor::from_slice(&[1.0f32]), &labels, 0.1).double_value(&[0]);
        assert!(close(got, want), "{got} vs {want}");
    }

    #[test]
    fn part_distance_averages_only_parts_visible_in_both() {
        // Two samples, C = 1, parts by meaning: head visible in both (1 vs 4),
        // torso only in the first, whole in both (0 vs 2).
        let mut p = vec![0.0f32; 2 * PARTS];
        let mut v = vec![0.0f32; 2 * PARTS];
        // sample 0 front: head 1, torso 5, whole 0; sample 1 back (slots 5..): head 4, whole 2.
        p[0] = 1.0;
        p[1] = 5.0;
        p[4] = 0.0;
        v[0] = 1.0;
        v[1] = 1.0;
        v[4] = 1.0;
        p[PARTS + 5] = 4.0;
        p[PARTS + 9] = 2.0;
        v[PARTS + 5] = 1.0;
        v[PARTS + 9] = 1.0;
        let parts = Tensor::from_slice(&p).view([2, PARTS as i64, 1]);
        let vis = Tensor::from_slice(&v).view([2, PARTS as i64]);
        let (p5, v5) = semantic_parts(&parts, &vis);
        let d = part_distances(&p5, &v5);
        // (|1−4| + |0−2|) / 2 = 2.5
        assert!(close(d.double_value(&[0, 1]), 2.5), "{d}");
        assert!(close(d.double_value(&[0, 0]), 0.0));
    }

    #[test]
    fn batch_hard_triplet_by_hand() {
        // Samples: 0, 1 targets; 2, 3 others. Distances chosen by hand.
        let d = Tensor::from_slice(&[
            0.0f32, 0.8, 0.5, 2.0, //
            0.8, 0.0, 1.9, 0.3, //
            0.5, 1.9, 0.0, 1.0, //
            2.0, 0.3, 1.0, 0.0,
        ])
        .view([4, 4]);
        let labels = Tensor::from_slice(&[1i64, 1, 0, 0]);
        let (loss, anchors) = batch_hard_triplet(&d, &labels, 1.0);
        let loss: Vec<f32> = Vec::try_from(loss).unwrap();
        // anchor 0: pos 0.8, neg 0.5 → 1.3; anchor 1: pos 0.8, neg 0.3 → 1.5.
        assert!(close(loss[0] as f64, 1.3) && close(loss[1] as f64, 1.5) && loss[2] == 0.0 && loss[3] == 0.0, "{loss:?}");
        assert_eq!(Vec::<f32>::try_from(anchors).unwrap(), [1.0, 1.0, 0.0, 0.0]);
        // A wide margin of separation gives no loss.
        let (loss, _) = batch_hard_triplet(&(d * 0.0 + 0.0), &labels, 0.0);
        assert_eq!(loss.sum(Kind::Float).double_value(&[]), 0.0);
        let _ = Device::Cpu;
    }
}
