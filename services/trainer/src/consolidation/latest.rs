//! FIFO: the newest |L|/4 samples of each buffer.

use std::sync::Arc;

use super::{Buffer, MemoryOp};
use crate::sample::Sample;

pub fn offer(b: &mut Buffer, sample: Arc<Sample>, embedding: Option<Vec<f32>>, log: &mut Vec<MemoryOp>) -> bool {
    b.count_seen(log);
    if b.is_full() {
        b.remove_at(0, log);
    }
    b.push(sample, embedding, log);
    true
}

#[cfg(test)]
mod tests {
    use super::super::test_support::sample;
    use super::super::{LongTermMemory, Strategy};
    use rpf_proto::{Orientation, SampleLabel};

    #[test]
    fn keeps_the_newest() {
        let mut l = LongTermMemory::new(Strategy::Latest, 12, 0);
        for id in 0..20 {
            l.offer(sample(id, SampleLabel::Target, Orientation::Back), None);
        }
        assert_eq!(l.ids(), [17, 18, 19]);
    }
}
