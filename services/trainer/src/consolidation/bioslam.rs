//! BioSLAM-style consolidation (after Yin et al. 2022): when a buffer is full,
//! the most redundant sample goes — the older of the closest pair in embedding
//! space within the buffer (same class and orientation), or the newcomer when
//! it is one of that pair — so the memory keeps
//! diverse appearances instead of many copies of one. Entries whose embedding
//! is not known yet (never in a training batch) are never picked; with fewer
//! than two known, the oldest entry goes.

use std::sync::Arc;

use super::{Buffer, Entry, MemoryOp};
use crate::sample::Sample;

/// Squared Euclidean distance, summed in eight lanes so the compiler can use SIMD
/// (a single running sum has to stay sequential).
fn distance2(a: &[f32], b: &[f32]) -> f32 {
    let mut lanes = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| (x - y) * (x - y)).sum();
    for (x, y) in ca.zip(cb) {
        for i in 0..8 {
            let d = x[i] - y[i];
            lanes[i] += d * d;
        }
    }
    lanes.iter().sum::<f32>() + tail
}

/// The squared distances between every two entries of a buffer whose embedding
/// is known, kept up to date as entries come, go and get new embeddings. Picking
/// the most redundant pair is then a scan of n²/2 numbers, and an insert costs
/// n distances instead of all n²/2 of them (BioSLAM's update was O(n²·d) per sample).
#[derive(Debug, Clone, Default)]
pub struct PairDistances {
    /// `d[i][j]`: slots i and j, both known; meaningless otherwise.
    d: Vec<Vec<f32>>,
    known: Vec<bool>,
}

impl PairDistances {
    /// The entry just pushed to the end of `entries`.
    pub(super) fn push(&mut self, entries: &[Entry]) {
        let n = entries.len() - 1;
        for row in &mut self.d {
            row.push(0.0);
        }
        self.d.push(vec![0.0; n + 1]);
        self.known.push(false);
        self.update(entries, n);
    }

    pub(super) fn remove(&mut self, slot: usize) {
        self.d.remove(slot);
        for row in &mut self.d {
            row.remove(slot);
        }
        self.known.remove(slot);
    }

    /// Slot `slot`'s embedding changed (or became known or unknown).
    pub(super) fn update(&mut self, entries: &[Entry], slot: usize) {
        let Some(v) = entries[slot].embedding.as_deref() else {
            self.known[slot] = false;
            return;
        };
        self.known[slot] = true;
        for (j, e) in entries.iter().enumerate() {
            if let (true, Some(w)) = (j != slot, e.embedding.as_deref()) {
                let d = distance2(v, w);
                self.d[slot][j] = d;
                self.d[j][slot] = d;
            }
        }
    }

    /// Slots whose embedding is known, in slot order.
    fn known_slots(&self) -> impl Iterator<Item = usize> + '_ {
        self.known.iter().enumerate().filter(|(_, k)| **k).map(|(i, _)| i)
    }
}

/// Slot of the entry to remove from `b` plus a candidate (the candidate is slot `b.len()`).
/// Pairs are visited in slot order with the candidate last, the first closest pair wins.
fn most_redundant(b: &Buffer, candidate: Option<&[f32]>) -> usize {
    let pairs = b.pair_distances().expect("a BioSLAM buffer keeps its pair distances");
    let to_candidate: Vec<Option<f32>> = b.entries().iter().map(|e| candidate.zip(e.embedding.as_deref()).map(|(c, v)| distance2(v, c))).collect();
    let known: Vec<usize> = pairs.known_slots().collect();
    let mut best: Option<(f32, usize)> = None;
    let mut consider = |d: f32, slot: usize| {
        if best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, slot));
        }
    };
    for (k, &x) in known.iter().enumerate() {
        for &y in &known[k + 1..] {
            // Otherwise the pair's older member: slots are in insertion order.
            consider(pairs.d[x][y], x);
        }
        // A pair with the newcomer: the newcomer goes (L already has that appearance).
        if let Some(d) = to_candidate[x] {
            consider(d, b.len());
        }
    }
    best.map_or(0, |(_, slot)| slot)
}

pub fn offer(b: &mut Buffer, sample: Arc<Sample>, embedding: Option<Vec<f32>>, log: &mut Vec<MemoryOp>) -> bool {
    b.count_seen(log);
    if !b.is_full() {
        b.push(sample, embedding, log);
        return true;
    }
    let slot = most_redundant(b, embedding.as_deref());
    if slot == b.len() {
        return false; // the newcomer is the redundant one: it duplicates a stored sample
    }
    b.remove_at(slot, log);
    b.push(sample, embedding, log);
    true
}

#[cfg(test)]
mod tests {
    use super::super::test_support::sample;
    use super::super::{Buffer, LongTermMemory, Strategy};
    use super::{distance2, most_redundant};
    use crate::sample::BufferKey;
    use rand::{Rng, SeedableRng};
    use rpf_proto::{Orientation, SampleLabel};

    /// The all-pairs rule the incremental bookkeeping replaced, as it was.
    fn most_redundant_all_pairs(b: &Buffer, candidate: Option<&[f32]>) -> usize {
        let mut items: Vec<(usize, &[f32])> = b.entries().iter().enumerate().filter_map(|(i, e)| e.embedding.as_deref().map(|v| (i, v))).collect();
        if let Some(c) = candidate {
            items.push((b.len(), c));
        }
        let mut best: Option<(f32, usize)> = None;
        for x in 0..items.len() {
            for y in x + 1..items.len() {
                let d = distance2(items[x].1, items[y].1);
                let older = if items[y].0 == b.len() { b.len() } else { items[x].0.min(items[y].0) };
                if best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, older));
                }
            }
        }
        best.map_or(0, |(_, slot)| slot)
    }

    #[test]
    fn the_incremental_choice_is_the_all_pairs_choice_through_inserts_removals_updates_and_replay() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let mut l = LongTermMemory::new(Strategy::BioSlam, 4 * 24, 0);
        let key = BufferKey::TargetFront;
        // Coarse values so exact ties happen and the visiting order is checked too.
        let emb = |rng: &mut rand::rngs::StdRng| -> Option<Vec<f32>> {
            (rng.random_range(0..5) > 0).then(|| (0..8).map(|_| rng.random_range(0..4) as f32).collect())
        };
        let mut checked = 0;
        for id in 0..3000u64 {
            let candidate = emb(&mut rng);
            let b = l.buffer(key);
            if b.is_full() {
                assert_eq!(most_redundant(b, candidate.as_deref()), most_redundant_all_pairs(b, candidate.as_deref()), "sample {id}");
                checked += 1;
            }
            l.offer(sample(id, SampleLabel::Target, Orientation::Front), candidate);
            // A training batch re-embeds some stored samples (and replay forgets them all).
            let ids = l.ids();
            for _ in 0..rng.random_range(0..4) {
                let pick = ids[rng.random_range(0..ids.len())];
                if let Some(e) = emb(&mut rng) {
                    l.set_embedding(pick, &e);
                }
            }
            if id % 500 == 499 {
                let mut replayed = LongTermMemory::new(Strategy::BioSlam, 4 * 24, 0);
                for op in l.snapshot() {
                    replayed.replay(&op).unwrap();
                }
                l = replayed;
            }
        }
        assert!(checked > 2500, "{checked}");
    }

    #[test]
    fn removes_the_nearest_duplicate() {
        // Capacity 3 per buffer; 0 and 1 are near-duplicates, 2 is far away.
        let mut l = LongTermMemory::new(Strategy::BioSlam, 12, 0);
        let t = |id| sample(id, SampleLabel::Target, Orientation::Front);
        l.offer(t(0), Some(vec![0.0, 0.0]));
        l.offer(t(1), Some(vec![0.01, 0.0]));
        l.offer(t(2), Some(vec![5.0, 5.0]));
        assert!(l.offer(t(3), Some(vec![-5.0, 5.0])));
        assert_eq!(l.ids(), [1, 2, 3], "the older of the duplicates goes");
        // A newcomer that duplicates a stored sample is itself the redundant one.
        assert!(!l.offer(t(4), Some(vec![5.0, 5.001])));
        assert_eq!(l.ids(), [1, 2, 3]);
        // The other classes' buffers are not consulted.
        l.offer(sample(5, SampleLabel::Other, Orientation::Front), Some(vec![0.01, 0.0]));
        assert_eq!(l.ids(), [1, 2, 3, 5]);
    }
}
