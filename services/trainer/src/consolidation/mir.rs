//! Maximally Interfered Retrieval (Aljundi et al. 2019). Storage is the
//! reservoir's; retrieval differs: of a random set of long-term candidates,
//! the batch takes those whose loss would rise most under a virtual SGD step
//! on the incoming short-term batch — the samples the update would otherwise
//! forget. The trainer offers the primitives (per-sample losses, a step that
//! can be undone); the retrieval is here.

use std::collections::HashSet;
use std::sync::Arc;

use crate::memory_manager::Batch;
use crate::online_trainer::OnlineTrainer;
use crate::sample::{BufferKey, Sample};

/// MIR's batch of `size`: half from the short-term memory, the rest the
/// long-term candidates (per class: target, others) whose loss a virtual step
/// on the short-term half raises most. `None` when the short-term memory cannot
/// make its half yet.
pub fn batch(trainer: &mut OnlineTrainer, size: usize) -> Option<Batch> {
    let mut short = trainer.memory.draw_short(size / 2)?;
    let per_class = (size - short.samples.len()) / 2;
    let in_short: HashSet<u64> = short.samples.iter().map(|s| s.id).collect();
    let candidates: Vec<Vec<Arc<Sample>>> = [true, false]
        .into_iter()
        .map(|target| {
            let want = per_class * CANDIDATES_PER_SLOT;
            let mut class: Vec<Arc<Sample>> =
                BufferKey::ALL.into_iter().filter(|k| k.is_target() == target).flat_map(|k| trainer.memory.long.random_entries(k, want)).collect();
            class.retain(|s| !in_short.contains(&s.id));
            class.truncate(want);
            class
        })
        .collect();
    if candidates.iter().all(Vec::is_empty) {
        return Some(short);
    }
    let context: Vec<Arc<Sample>> = short.samples.iter().cloned().chain(candidates.iter().flatten().cloned()).collect();
    let before = trainer.sample_losses(&context);
    let saved = trainer.virtual_step(&short.samples);
    let after = trainer.sample_losses(&context);
    trainer.restore_parameters(&saved);
    let mut start = short.samples.len();
    for class in &candidates {
        let n = class.len();
        let pick = most_interfered(&before[start..start + n], &after[start..start + n], per_class);
        short.samples.extend(pick.into_iter().map(|i| class[i].clone()));
        start += n;
    }
    Some(short)
}

/// Indices of the `k` candidates with the largest loss increase `after − before`
/// (ties: the lower index).
pub fn most_interfered(before: &[f32], after: &[f32], k: usize) -> Vec<usize> {
    assert_eq!(before.len(), after.len());
    let mut idx: Vec<usize> = (0..before.len()).collect();
    idx.sort_by(|a, b| (after[*b] - before[*b]).total_cmp(&(after[*a] - before[*a])).then(a.cmp(b)));
    idx.truncate(k);
    idx
}

/// Candidates drawn per retrieved sample.
pub const CANDIDATES_PER_SLOT: usize = 2;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn picks_the_highest_interference_candidates() {
        // Candidate 3's loss rises most, then 0; 1 falls; 2 is high but unchanged.
        let before = [0.2, 0.5, 3.0, 0.1, 0.4];
        let after = [0.9, 0.3, 3.0, 1.5, 0.45];
        assert_eq!(most_interfered(&before, &after, 2), [3, 0]);
        assert_eq!(most_interfered(&before, &after, 10), [3, 0, 4, 2, 1]);
    }
}
