//! Reservoir sampling (Chaudhry et al., "ER"): the n-th sample offered to a
//! full buffer of capacity c replaces a uniformly random slot with probability
//! c/n, so every sample seen is kept with the same probability. A rejected
//! sample changes nothing (the authors' code overwrote the last slot instead).

use std::sync::Arc;

use rand::rngs::StdRng;
use rand::Rng;

use super::{Buffer, MemoryOp};
use crate::sample::Sample;

pub fn offer(b: &mut Buffer, sample: Arc<Sample>, embedding: Option<Vec<f32>>, rng: &mut StdRng, log: &mut Vec<MemoryOp>) -> bool {
    let n = b.count_seen(log);
    if !b.is_full() {
        b.push(sample, embedding, log);
        return true;
    }
    let j = rng.random_range(0..n) as usize;
    if j < b.capacity {
        b.set(j, sample, embedding, log);
        true
    } else {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_support::sample;
    use super::super::{LongTermMemory, Strategy};
    use rpf_proto::{Orientation, SampleLabel};

    #[test]
    fn every_sample_is_kept_with_probability_capacity_over_n() {
        // 200 runs of 100 samples into a buffer of 10: each sample should end up
        // in memory in about 10 % of the runs, early and late ones alike.
        let (runs, n, cap) = (2000u64, 100u64, 10usize);
        let mut kept = vec![0u32; n as usize];
        for run in 0..runs {
            let mut l = LongTermMemory::new(Strategy::Reservoir, cap * 4, run);
            for id in 0..n {
                l.offer(sample(id, SampleLabel::Target, Orientation::Front), None);
            }
            for id in l.ids() {
                kept[id as usize] += 1;
            }
        }
        let p: Vec<f64> = kept.iter().map(|k| *k as f64 / runs as f64).collect();
        let expected = cap as f64 / n as f64;
        // Binomial(2000, 0.1): σ ≈ 0.0067; 4σ ≈ 0.027.
        for (id, pi) in p.iter().enumerate() {
            assert!((pi - expected).abs() < 0.027, "sample {id} kept in {pi:.3} of runs, expected {expected}");
        }
        let first: f64 = p[..10].iter().sum::<f64>() / 10.0;
        let last: f64 = p[90..].iter().sum::<f64>() / 10.0;
        assert!((first - last).abs() < 0.02, "early {first:.3} vs late {last:.3}");
    }

    #[test]
    fn a_rejected_sample_leaves_the_buffer_unchanged() {
        let mut l = LongTermMemory::new(Strategy::Reservoir, 8, 1);
        for id in 0..2 {
            l.offer(sample(id, SampleLabel::Other, Orientation::Front), None);
        }
        let mut rejected = 0;
        for id in 2..500 {
            let before = l.ids();
            if !l.offer(sample(id, SampleLabel::Other, Orientation::Front), None) {
                rejected += 1;
                assert_eq!(l.ids(), before, "rejected sample {id} changed the memory");
            }
        }
        assert!(rejected > 400, "{rejected}");
    }
}
