//! The short-term memory S the part classifiers are fit on: the most recent
//! samples, class-balanced (at most |S|/2 targets and |S|/2 others, FIFO each),
//! with their part features cached per extractor version so a weight update
//! recomputes them before the next fit.
//!
//! With `keep_views` (the `rpf` rule) a full class drops the oldest sample of
//! its most common orientation instead of its oldest sample: the front and the
//! back half of the part classifiers are fit on different samples, and a plain
//! FIFO forgets the view not seen for 32 frames, after which that half scores
//! nothing (0.5) for the returning target.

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
    /// The pretrained extractor's features ([`crate::anchor`]), when the anchor runs.
    /// Not in the snapshot: recomputed from the patch on restore.
    #[serde(skip)]
    pub anchor: Option<PartFeatures>,
    /// Extractor version the features were computed with.
    pub version: u64,
}

#[derive(Debug, Clone)]
pub struct ShortTermMemory {
    capacity: usize,
    keep_views: bool,
    targets: VecDeque<MemorySample>,
    others: VecDeque<MemorySample>,
}

impl ShortTermMemory {
    pub fn new(capacity: usize) -> Self {
        ShortTermMemory { capacity, keep_views: false, targets: VecDeque::new(), others: VecDeque::new() }
    }

    /// A memory that keeps both views when a class is full (see the module doc).
    pub fn keeping_views(capacity: usize) -> Self {
        ShortTermMemory { keep_views: true, ..Self::new(capacity) }
    }

    pub fn push(&mut self, s: MemorySample) {
        let half = (self.capacity / 2).max(1);
        let q = match s.label {
            SampleLabel::Target => &mut self.targets,
            SampleLabel::Other => &mut self.others,
        };
        q.push_back(s);
        while q.len() > half {
            if self.keep_views {
                let front = q.iter().filter(|s| s.orientation != Orientation::Back).count();
                let drop_back = q.len() - front > front;
                let i = q.iter().position(|s| (s.orientation == Orientation::Back) == drop_back).unwrap_or(0);
                q.remove(i);
            } else {
                q.pop_front();
            }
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

    /// Samples by label and orientation (what `frames.jsonl` and the wire report).
    pub fn composition(&self) -> rpf_proto::MemoryComposition {
        let count = |q: &VecDeque<MemorySample>, o: Orientation| q.iter().filter(|s| s.orientation == o).count() as u32;
        rpf_proto::MemoryComposition {
            targets: self.targets.len() as u32,
            others: self.others.len() as u32,
            target_front: count(&self.targets, Orientation::Front),
            target_back: count(&self.targets, Orientation::Back),
            other_front: count(&self.others, Orientation::Front),
            other_back: count(&self.others, Orientation::Back),
        }
    }

    /// Highest cosine similarity of `f`'s whole-body feature to the whole-body
    /// feature of a sample with `label` (either view; features are unit length). 0 when none.
    pub fn nearest_similarity(&self, f: &PartFeatures, label: SampleLabel) -> f32 {
        let Some(x) = f.whole_body() else { return 0.0 };
        let q = match label {
            SampleLabel::Target => &self.targets,
            SampleLabel::Other => &self.others,
        };
        q.iter().filter_map(|s| s.features.whole_body()).map(|y| crate::part_features::similarity(x, y)).fold(0.0, f32::max)
    }

    pub fn iter(&self) -> impl Iterator<Item = &MemorySample> {
        self.targets.iter().chain(self.others.iter())
    }

    /// Empties the memory.
    pub fn clear(&mut self) {
        self.targets.clear();
        self.others.clear();
    }

    /// Every sample, mutably (labels and order are the memory's to keep).
    pub fn iter_mut(&mut self) -> impl Iterator<Item = &mut MemorySample> {
        self.targets.iter_mut().chain(self.others.iter_mut())
    }

    /// Samples whose features are older than `version`.
    pub fn stale_mut(&mut self, version: u64) -> impl Iterator<Item = &mut MemorySample> {
        self.iter_mut().filter(move |s| s.version != version)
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
            anchor: None,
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

    #[test]
    fn keeping_views_drops_the_oldest_of_the_most_common_orientation() {
        let mut m = ShortTermMemory::keeping_views(6);
        let mut back = sample(SampleLabel::Target, 0);
        back.orientation = Orientation::Back;
        m.push(back);
        for t in 1..6 {
            m.push(sample(SampleLabel::Target, t));
        }
        // Three targets fit: the only back view stays, the oldest fronts go.
        let tags: Vec<u8> = m.iter().map(|s| s.patch[0]).collect();
        assert_eq!(tags, [0, 4, 5]);
        assert_eq!(m.composition().target_back, 1);
    }
}
