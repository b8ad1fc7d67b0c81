//! Long-term memory L and how it is consolidated when full (docs/architecture.md
//! §3). L is four buffers (class × orientation) of |L|/4 each; every
//! change goes through [`Buffer`]'s three mutators, which record it as a
//! [`MemoryOp`] so the journal can replay it exactly.
//!
//! Strategies, one module each: [`reservoir`], [`mir`] (reservoir storage,
//! interference-based retrieval), [`bioslam`] (drop the most redundant sample),
//! [`latest`] (FIFO); `none` keeps L empty (the "w/o memory manager" ablation).

pub mod bioslam;
pub mod latest;
pub mod mir;
pub mod reservoir;

use std::sync::Arc;

use rand::rngs::StdRng;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

use crate::sample::{BufferKey, Sample};

rpf_proto::named_enum! {
    /// How L is consolidated when full: `[trainer] memory` and `--memory`.
    #[derive(Default)]
    pub enum Strategy ("memory strategy") {
        #[default]
        Reservoir = "reservoir",
        Mir = "mir",
        BioSlam = "bioslam",
        Latest = "latest",
        /// L stays empty (the "w/o memory manager" ablation).
        None = "none",
    }
}

/// A sample in L and its latest embedding (set whenever it is in a training batch).
#[derive(Debug, Clone)]
pub struct Entry {
    pub sample: Arc<Sample>,
    pub embedding: Option<Vec<f32>>,
}

/// One change of L, in the order it happened.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum MemoryOp {
    Push {
        buffer: BufferKey,
        sample: Arc<Sample>,
    },
    Set {
        buffer: BufferKey,
        slot: u32,
        sample: Arc<Sample>,
    },
    RemoveAt {
        buffer: BufferKey,
        slot: u32,
    },
    /// Samples offered to the buffer so far (reservoir's n).
    Seen {
        buffer: BufferKey,
        seen: u64,
    },
}

/// One class-and-orientation buffer.
#[derive(Debug, Clone)]
pub struct Buffer {
    pub key: BufferKey,
    pub capacity: usize,
    entries: Vec<Entry>,
    /// Samples offered so far (n of the reservoir rule).
    seen: u64,
    /// The distances between the entries' embeddings, kept up to date by every
    /// mutator below (BioSLAM's redundancy measure; `None` for the other strategies).
    pairs: Option<bioslam::PairDistances>,
}

impl Buffer {
    pub fn new(key: BufferKey, capacity: usize) -> Buffer {
        Buffer { key, capacity, entries: Vec::new(), seen: 0, pairs: None }
    }

    /// A buffer that also keeps its entries' pairwise embedding distances (BioSLAM).
    pub fn with_pair_distances(key: BufferKey, capacity: usize) -> Buffer {
        Buffer { pairs: Some(bioslam::PairDistances::default()), ..Buffer::new(key, capacity) }
    }

    pub fn pair_distances(&self) -> Option<&bioslam::PairDistances> {
        self.pairs.as_ref()
    }

    pub fn entries(&self) -> &[Entry] {
        &self.entries
    }

    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    pub fn is_full(&self) -> bool {
        self.entries.len() >= self.capacity
    }

    pub fn seen(&self) -> u64 {
        self.seen
    }

    fn count_seen(&mut self, log: &mut Vec<MemoryOp>) -> u64 {
        self.seen += 1;
        log.push(MemoryOp::Seen { buffer: self.key, seen: self.seen });
        self.seen
    }

    fn push(&mut self, sample: Arc<Sample>, embedding: Option<Vec<f32>>, log: &mut Vec<MemoryOp>) {
        log.push(MemoryOp::Push { buffer: self.key, sample: sample.clone() });
        self.push_entry(Entry { sample, embedding });
    }

    fn set(&mut self, slot: usize, sample: Arc<Sample>, embedding: Option<Vec<f32>>, log: &mut Vec<MemoryOp>) {
        log.push(MemoryOp::Set { buffer: self.key, slot: slot as u32, sample: sample.clone() });
        self.entries[slot] = Entry { sample, embedding };
        self.embedding_changed(slot);
    }

    fn remove_at(&mut self, slot: usize, log: &mut Vec<MemoryOp>) {
        log.push(MemoryOp::RemoveAt { buffer: self.key, slot: slot as u32 });
        self.remove_entry(slot);
    }

    // The three changes of `entries`, each with its pair-distance bookkeeping.
    fn push_entry(&mut self, entry: Entry) {
        self.entries.push(entry);
        if let Some(p) = self.pairs.as_mut() {
            p.push(&self.entries);
        }
    }

    fn remove_entry(&mut self, slot: usize) {
        self.entries.remove(slot);
        if let Some(p) = self.pairs.as_mut() {
            p.remove(slot);
        }
    }

    fn embedding_changed(&mut self, slot: usize) {
        if let Some(p) = self.pairs.as_mut() {
            p.update(&self.entries, slot);
        }
    }

    fn set_embedding_at(&mut self, slot: usize, embedding: &[f32]) {
        self.entries[slot].embedding = Some(embedding.to_vec());
        self.embedding_changed(slot);
    }

    /// Replays a journaled op; an op that does not fit (a slot out of range) is an error.
    fn replay(&mut self, op: &MemoryOp) -> Result<(), ReplayError> {
        match op {
            MemoryOp::Push { sample, .. } => self.push_entry(Entry { sample: sample.clone(), embedding: None }),
            MemoryOp::Set { slot, sample, .. } => {
                let len = self.entries.len();
                let e = self.entries.get_mut(*slot as usize).ok_or(ReplayError::Set { slot: *slot, len })?;
                *e = Entry { sample: sample.clone(), embedding: None };
                self.embedding_changed(*slot as usize);
            }
            MemoryOp::RemoveAt { slot, .. } => {
                if *slot as usize >= self.entries.len() {
                    return Err(ReplayError::RemoveAt { slot: *slot, len: self.entries.len() });
                }
                self.remove_entry(*slot as usize);
            }
            MemoryOp::Seen { seen, .. } => self.seen = *seen,
        }
        Ok(())
    }
}

/// L: four buffers and the strategy that fills them.
pub struct LongTermMemory {
    pub strategy: Strategy,
    buffers: Vec<Buffer>,
    rng: StdRng,
    /// Changes not yet handed to the journal.
    log: Vec<MemoryOp>,
}

impl LongTermMemory {
    pub fn new(strategy: Strategy, capacity: usize, seed: u64) -> LongTermMemory {
        let per_buffer = if strategy == Strategy::None { 0 } else { capacity / BufferKey::ALL.len() };
        LongTermMemory {
            strategy,
            buffers: BufferKey::ALL
                .iter()
                .map(|k| if strategy == Strategy::BioSlam { Buffer::with_pair_distances(*k, per_buffer) } else { Buffer::new(*k, per_buffer) })
                .collect(),
            rng: StdRng::seed_from_u64(seed),
            log: Vec::new(),
        }
    }

    pub fn buffer(&self, key: BufferKey) -> &Buffer {
        &self.buffers[key.index()]
    }

    pub fn buffers(&self) -> &[Buffer] {
        &self.buffers
    }

    pub fn len(&self) -> usize {
        self.buffers.iter().map(Buffer::len).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Offers a sample to its buffer; true when it was stored.
    pub fn offer(&mut self, sample: Arc<Sample>, embedding: Option<Vec<f32>>) -> bool {
        let b = &mut self.buffers[sample.buffer().index()];
        if b.capacity == 0 {
            return false;
        }
        match self.strategy {
            Strategy::Reservoir | Strategy::Mir => reservoir::offer(b, sample, embedding, &mut self.rng, &mut self.log),
            Strategy::BioSlam => bioslam::offer(b, sample, embedding, &mut self.log),
            Strategy::Latest => latest::offer(b, sample, embedding, &mut self.log),
            Strategy::None => false,
        }
    }

    /// Records the newest embedding of a stored sample (BioSLAM's redundancy measure).
    pub fn set_embedding(&mut self, id: u64, embedding: &[f32]) {
        for b in &mut self.buffers {
            if let Some(slot) = b.entries.iter().position(|e| e.sample.id == id) {
                b.set_embedding_at(slot, embedding);
            }
        }
    }

    pub fn contains(&self, id: u64) -> bool {
        self.buffers.iter().any(|b| b.entries.iter().any(|e| e.sample.id == id))
    }

    /// Every stored sample id, sorted.
    pub fn ids(&self) -> Vec<u64> {
        let mut ids: Vec<u64> = self.buffers.iter().flat_map(|b| b.entries.iter().map(|e| e.sample.id)).collect();
        ids.sort_unstable();
        ids
    }

    /// xxh3-64 of [`LongTermMemory::ids`].
    pub fn digest(&self) -> u64 {
        let bytes: Vec<u8> = self.ids().iter().flat_map(|i| i.to_le_bytes()).collect();
        xxhash_rust::xxh3::xxh3_64(&bytes)
    }

    /// Changes since the last call, for the journal.
    pub fn take_log(&mut self) -> Vec<MemoryOp> {
        std::mem::take(&mut self.log)
    }

    pub fn replay(&mut self, op: &MemoryOp) -> Result<(), ReplayError> {
        let key = match op {
            MemoryOp::Push { buffer, .. } | MemoryOp::Set { buffer, .. } | MemoryOp::RemoveAt { buffer, .. } | MemoryOp::Seen { buffer, .. } => *buffer,
        };
        self.buffers[key.index()].replay(op)
    }

    /// The whole memory as ops that rebuild it from empty (a checkpoint's copy of L).
    pub fn snapshot(&self) -> Vec<MemoryOp> {
        let mut ops = Vec::new();
        for b in &self.buffers {
            ops.push(MemoryOp::Seen { buffer: b.key, seen: b.seen });
            ops.extend(b.entries.iter().map(|e| MemoryOp::Push { buffer: b.key, sample: e.sample.clone() }));
        }
        ops
    }

    /// Uniformly random entries of one buffer, without replacement.
    pub fn random_entries(&mut self, key: BufferKey, n: usize) -> Vec<Arc<Sample>> {
        let b = &self.buffers[key.index()];
        rand::seq::index::sample(&mut self.rng, b.len(), n.min(b.len())).into_iter().map(|i| b.entries[i].sample.clone()).collect()
    }
}

/// A journaled change of L that does not fit the memory it is replayed on
/// (the journal and the checkpoint before it do not belong together).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ReplayError {
    #[error("set of slot {slot} of {len} entries")]
    Set { slot: u32, len: usize },
    #[error("removal of slot {slot} of {len} entries")]
    RemoveAt { slot: u32, len: usize },
}

#[cfg(test)]
pub(crate) mod test_support {
    use super::*;
    use rpf_proto::{BodyParts, Orientation, SampleLabel};

    pub fn sample(id: u64, label: SampleLabel, orientation: Orientation) -> Arc<Sample> {
        Arc::new(Sample { id, label, orientation, parts: BodyParts::default(), frame_seq: id, track_id: 1, width: 1, height: 1, rgb: vec![id as u8; 3] })
    }
}

#[cfg(test)]
mod tests {
    use super::test_support::sample;
    use super::*;
    use rpf_proto::{Orientation, SampleLabel};

    #[test]
    fn every_strategy_keeps_each_buffer_within_capacity_and_the_classes_apart() {
        for strategy in [Strategy::Reservoir, Strategy::Mir, Strategy::BioSlam, Strategy::Latest, Strategy::None] {
            let mut l = LongTermMemory::new(strategy, 16, 7);
            for id in 0..400u64 {
                let label = if id % 3 == 0 { SampleLabel::Target } else { SampleLabel::Other };
                let orientation = if id % 2 == 0 { Orientation::Front } else { Orientation::Back };
                let emb = Some(vec![(id % 17) as f32, (id % 5) as f32]);
                l.offer(sample(id, label, orientation), emb);
                for b in l.buffers() {
                    assert!(b.len() <= b.capacity, "{strategy:?} {:?} holds {}", b.key, b.len());
                    assert!(b.entries().iter().all(|e| e.sample.buffer() == b.key), "{strategy:?} mixed buffers");
                }
            }
            let expect = if strategy == Strategy::None { 0 } else { 4 };
            for b in l.buffers() {
                assert_eq!(b.len(), expect, "{strategy:?} {:?}", b.key);
            }
        }
    }

    #[test]
    fn replaying_the_log_rebuilds_the_memory() {
        for strategy in [Strategy::Reservoir, Strategy::BioSlam, Strategy::Latest] {
            let mut l = LongTermMemory::new(strategy, 12, 3);
            for id in 0..200u64 {
                let label = if id % 2 == 0 { SampleLabel::Target } else { SampleLabel::Other };
                l.offer(sample(id, label, Orientation::Front), Some(vec![(id * 7 % 13) as f32]));
            }
            let mut replayed = LongTermMemory::new(strategy, 12, 99);
            for op in l.take_log() {
                replayed.replay(&op).unwrap();
            }
            assert_eq!(replayed.ids(), l.ids(), "{strategy:?}");
            assert_eq!(replayed.buffer(BufferKey::TargetFront).seen(), 100);
            let mut from_snapshot = LongTermMemory::new(strategy, 12, 5);
            for op in l.snapshot() {
                from_snapshot.replay(&op).unwrap();
            }
            assert_eq!(from_snapshot.digest(), l.digest());
        }
    }
}
