//! BioSLAM-style consolidation (after Yin et al. 2022): when a buffer is full,
//! the most redundant sample goes — the older of the closest pair in embedding
//! space within the buffer (same class and orientation), or the newcomer when
//! it is one of that pair — so the memory keeps
//! diverse appearances instead of many copies of one. Entries whose embedding
//! is not known yet (never in a training batch) are never picked; with fewer
//! than two known, the oldest entry goes.

use std::sync::Arc;

use super::{Buffer, MemoryOp};
use crate::sample::Sample;

fn distance2(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// Slot of the entry to remove from `b` plus a candidate (the candidate is slot `b.len()`).
fn most_redundant(b: &Buffer, candidate: Option<&[f32]>) -> usize {
    let mut items: Vec<(usize, &[f32])> = b.entries().iter().enumerate().filter_map(|(i, e)| e.embedding.as_deref().map(|v| (i, v))).collect();
    if let Some(c) = candidate {
        items.push((b.len(), c));
    }
    let mut best: Option<(f32, usize)> = None;
    for x in 0..items.len() {
        for y in x + 1..items.len() {
            let d = distance2(items[x].1, items[y].1);
            // A pair with the newcomer: the newcomer goes (L already has that
            // appearance). Otherwise the pair's older member: slots are in insertion order.
            let older = if items[y].0 == b.len() { b.len() } else { items[x].0.min(items[y].0) };
            if best.is_none_or(|(bd, _)| d < bd) {
                best = Some((d, older));
            }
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
    use super::super::{LongTermMemory, Strategy};
    use rpf_proto::{Orientation, SampleLabel};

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
