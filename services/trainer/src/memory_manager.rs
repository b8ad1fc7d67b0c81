//! The memory manager (docs/architecture.md §3): every incoming sample enters the
//! short-term memory S (FIFO, |S|/4 per class-and-orientation buffer);
//! negatives are always offered to the long-term memory L; a target sample is
//! offered only once keyframe selection has accepted it, so targets wait in
//! `pending` until the next training step has measured their loss.
//! Batches are drawn from S ∪ L, half target, half others.

use std::collections::{HashSet, VecDeque};
use std::sync::Arc;

use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rpf_proto::BufferFill;

use crate::consolidation::{LongTermMemory, Strategy};
use crate::sample::{BufferKey, Sample};

pub struct MemoryManager {
    short: Vec<VecDeque<Arc<Sample>>>,
    short_per_buffer: usize,
    pub long: LongTermMemory,
    /// Target samples waiting for their keyframe decision (newest last).
    pending: VecDeque<Arc<Sample>>,
    /// At most this many targets wait; older ones are decided against (counted).
    pending_limit: usize,
    pub skipped_keyframe_checks: u64,
    rng: StdRng,
}

/// A training batch: which samples, and which of them are pending targets.
#[derive(Debug, Clone)]
pub struct Batch {
    pub samples: Vec<Arc<Sample>>,
    /// Indices into `samples` of targets whose keyframe decision is due.
    pub pending: Vec<usize>,
}

impl Batch {
    pub fn targets(&self) -> usize {
        self.samples.iter().filter(|s| s.is_target()).count()
    }
}

impl MemoryManager {
    pub fn new(short_term_size: usize, long_term_size: usize, strategy: Strategy, batch_size: usize, seed: u64) -> MemoryManager {
        let per = (short_term_size / BufferKey::ALL.len()).max(1);
        MemoryManager {
            short: BufferKey::ALL.iter().map(|_| VecDeque::new()).collect(),
            short_per_buffer: per,
            long: LongTermMemory::new(strategy, long_term_size, seed),
            pending: VecDeque::new(),
            pending_limit: (batch_size / 2).max(1),
            skipped_keyframe_checks: 0,
            rng: StdRng::seed_from_u64(seed ^ 0x5eed),
        }
    }

    /// A new sample from reid.
    pub fn add(&mut self, sample: Arc<Sample>) {
        let q = &mut self.short[sample.buffer().index()];
        q.push_back(sample.clone());
        while q.len() > self.short_per_buffer {
            q.pop_front();
        }
        if sample.is_target() {
            self.pending.push_back(sample);
            while self.pending.len() > self.pending_limit {
                self.pending.pop_front();
                self.skipped_keyframe_checks += 1;
            }
        } else {
            self.long.offer(sample, None);
        }
    }

    /// Puts a sample back into S only (a restart: L and the keyframe queue are
    /// rebuilt from their own records), oldest first.
    pub fn restore_short(&mut self, sample: Arc<Sample>) {
        let q = &mut self.short[sample.buffer().index()];
        q.push_back(sample);
        while q.len() > self.short_per_buffer {
            q.pop_front();
        }
    }

    /// Empties S (before a checkpoint's S is put back).
    pub fn clear_short(&mut self) {
        self.short.iter_mut().for_each(VecDeque::clear);
    }

    pub fn short_len(&self) -> usize {
        self.short.iter().map(VecDeque::len).sum()
    }

    pub fn short_iter(&self) -> impl Iterator<Item = &Arc<Sample>> {
        self.short.iter().flatten()
    }

    /// Samples of one class in S ∪ L (each once).
    fn pool(&self, target: bool) -> Vec<Arc<Sample>> {
        let mut seen = HashSet::new();
        let mut out = Vec::new();
        let keys = BufferKey::ALL.into_iter().filter(|k| k.is_target() == target);
        for k in keys {
            for s in self.short[k.index()].iter().chain(self.long.buffer(k).entries().iter().map(|e| &e.sample)) {
                if seen.insert(s.id) {
                    out.push(s.clone());
                }
            }
        }
        out
    }

    /// Enough to train: two targets (a triplet needs a positive) and one other.
    pub fn can_train(&self) -> bool {
        self.pool(true).len() >= 2 && !self.pool(false).is_empty()
    }

    /// A batch of up to `size` from S ∪ L: pending targets first, then random
    /// targets up to half, then random others up to the other half.
    pub fn draw_batch(&mut self, size: usize) -> Option<Batch> {
        if !self.can_train() {
            return None;
        }
        let half = size / 2;
        let pending: Vec<Arc<Sample>> = self.pending.drain(..).collect();
        let pending_ids: HashSet<u64> = pending.iter().map(|s| s.id).collect();
        let mut targets: Vec<Arc<Sample>> = self.pool(true).into_iter().filter(|s| !pending_ids.contains(&s.id)).collect();
        targets.shuffle(&mut self.rng);
        let mut others = self.pool(false);
        others.shuffle(&mut self.rng);
        let mut samples = pending;
        let n_pending = samples.len();
        samples.extend(targets.into_iter().take(half.saturating_sub(n_pending)));
        samples.extend(others.into_iter().take(size - half));
        Some(Batch { pending: (0..n_pending).collect(), samples })
    }

    /// Draws the short-term part of a MIR batch: up to `size` from S alone, pending first.
    pub fn draw_short(&mut self, size: usize) -> Option<Batch> {
        let half = size / 2;
        let pending: Vec<Arc<Sample>> = self.pending.drain(..).collect();
        let pending_ids: HashSet<u64> = pending.iter().map(|s| s.id).collect();
        let mut targets: Vec<Arc<Sample>> = self.short_iter().filter(|s| s.is_target() && !pending_ids.contains(&s.id)).cloned().collect();
        targets.shuffle(&mut self.rng);
        let mut others: Vec<Arc<Sample>> = self.short_iter().filter(|s| !s.is_target()).cloned().collect();
        others.shuffle(&mut self.rng);
        let n_pending = pending.len().min(half.max(1));
        let mut samples: Vec<Arc<Sample>> = pending.into_iter().take(n_pending).collect();
        samples.extend(targets.into_iter().take(half.saturating_sub(n_pending)));
        samples.extend(others.into_iter().take(size - half));
        let t = samples.iter().filter(|s| s.is_target()).count();
        if t < 2 || t == samples.len() {
            // Not trainable from S alone yet; put the pending targets back.
            for s in samples.iter().take(n_pending).rev() {
                self.pending.push_front(s.clone());
            }
            return None;
        }
        Some(Batch { pending: (0..n_pending).collect(), samples })
    }

    /// The keyframe decision for a pending target: accepted ones are offered to L.
    pub fn decide(&mut self, sample: &Arc<Sample>, keyframe: bool, embedding: Option<Vec<f32>>) {
        if keyframe {
            self.long.offer(sample.clone(), embedding);
        }
    }

    /// Every sample id held in S, L or pending.
    pub fn live_ids(&self) -> HashSet<u64> {
        let mut ids: HashSet<u64> = self.short_iter().map(|s| s.id).collect();
        ids.extend(self.long.ids());
        ids.extend(self.pending.iter().map(|s| s.id));
        ids
    }

    pub fn fill(&self) -> Vec<BufferFill> {
        let mut out = Vec::new();
        for k in BufferKey::ALL {
            out.push(BufferFill { name: format!("short/{}", k.name()), len: self.short[k.index()].len() as u32, capacity: self.short_per_buffer as u32 });
        }
        for b in self.long.buffers() {
            out.push(BufferFill { name: format!("long/{}", b.key.name()), len: b.len() as u32, capacity: b.capacity as u32 });
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::consolidation::test_support::sample;
    use rpf_proto::{Orientation, SampleLabel};

    #[test]
    fn short_term_memory_is_a_class_balanced_fifo_and_negatives_enter_long_term() {
        let mut m = MemoryManager::new(8, 16, Strategy::Latest, 8, 0);
        for id in 0..10 {
            m.add(sample(id, SampleLabel::Other, Orientation::Front));
        }
        m.add(sample(10, SampleLabel::Target, Orientation::Front));
        let ids: Vec<u64> = m.short_iter().map(|s| s.id).collect();
        assert_eq!(ids, [10, 8, 9], "2 per buffer, newest kept");
        assert_eq!(m.long.ids(), [6, 7, 8, 9], "negatives always offered to L (4 per buffer)");
        assert!(!m.long.contains(10), "targets wait for their keyframe decision");
    }

    #[test]
    fn batches_are_half_targets_with_the_pending_ones_first() {
        let mut m = MemoryManager::new(64, 64, Strategy::Reservoir, 8, 0);
        assert!(m.draw_batch(8).is_none());
        for id in 0..40 {
            let label = if id % 4 == 0 { SampleLabel::Target } else { SampleLabel::Other };
            m.add(sample(id, label, if id % 8 < 4 { Orientation::Front } else { Orientation::Back }));
        }
        let b = m.draw_batch(8).unwrap();
        assert_eq!(b.samples.len(), 8);
        assert_eq!(b.targets(), 4);
        assert_eq!(b.pending, [0, 1, 2, 3], "the newest four targets (pending limit = half a batch)");
        assert_eq!(b.samples[3].id, 36);
        assert_eq!(m.skipped_keyframe_checks, 6);
        let again = m.draw_batch(8).unwrap();
        assert!(again.pending.is_empty());
        let ids: HashSet<u64> = again.samples.iter().map(|s| s.id).collect();
        assert_eq!(ids.len(), 8, "no sample twice in a batch");
    }
}
