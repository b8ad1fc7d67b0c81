//! The short-term memory S the part classifiers are fit on: the most recent
//! samples, class-balanced (at most |S|/2 targets and |S|/2 others, FIFO each),
//! with their part features cached per extractor version so a weight update
//! recomputes them before the next fit.

use std::collections::VecDeque;

use rpf_proto::{BodyParts, Orientation, SampleLabel};

use crate::part_features::PartFeatures;

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct MemorySample {
    /// The training sample id it was published under (identifies it across a weight swap).
    pub id: u64,
    pub patch: Vec<u8>,
    pub parts: BodyParts,
    pub orientation: Orientation,
    pub label: SampleLabel,
    pub features: PartFeatures,
    /// Extractor version the features were computed with.
    pub version: u64,
}

#[derive(Debug, Clone)]
pub struct ShortTermMemory {
    capacity: usize,
    targets: VecDeque<MemorySample>,
    others: VecDeque<MemorySample>,
}

impl ShortTermMemory {
    pub fn new(capacity: usize) -> Self {
        ShortTermMemory { capacity, targets: VecDeque::new(), others: VecDeque::new() }
    }

    pub fn push(&mut self, s: MemorySample) {
        let half = (self.capacity / 2).max(1);
        let q = match s.label {
            SampleLabel::Target => &mut self.targets,
            SampleLabel::Other => &mut self.others,
        };
        q.push_back(s);
        while q.len() > half {
            q.pop_front();
        }
    }

    pub fn len(&self) -> usize {
        self.targets.len() + self.others.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn counts(&self) -> (usize, usize) {
        (self.targets.len(), self.others.len())
    }

    pub fn iter(&self) -> impl Iterator<Item = &MemorySample> {
        self.targets.iter().chain(self.others.iter())
    }

    /// Empties the memory.
    pub fn clear(&mut self) {
        self.targets.clear();
        self.others.clear();
    }

    /// Samples whose features are older than `version`.
    pub fn stale_mut(&mut self, version: u64) -> impl Iterator<Item = &mut MemorySample> {
        self.targets.iter_mut().chain(self.others.iter_mut()).filter(move |s| s.version != version)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(label: SampleLabel, tag: u8) -> MemorySample {
        MemorySample {
            id: tag as u64,
            patch: vec![tag],
            parts: BodyParts::default(),
            orientation: Orientation::Front,
            label,
            features: PartFeatures { features: vec![], visible: [false; 10] },
            version: 0,
        }
    }

    #[test]
    fn keeps_the_newest_half_of_each_class() {
        let mut m = ShortTermMemory::new(4);
        for t in 0..5 {
            m.push(sample(SampleLabel::Target, t));
        }
        m.push(sample(SampleLabel::Other, 9));
        assert_eq!(m.counts(), (2, 1));
        let tags: Vec<u8> = m.iter().map(|s| s.patch[0]).collect();
        assert_eq!(tags, [3, 4, 9]);
        assert_eq!(m.stale_mut(1).count(), 3);
    }
}
