//! Maximally Interfered Retrieval (Aljundi et al. 2019). Storage is the
//! reservoir's; retrieval differs: of a random set of long-term candidates,
//! the batch takes those whose loss would rise most under a virtual SGD step
//! on the incoming short-term batch — the samples the update would otherwise
//! forget. The virtual step itself is run by the trainer
//! ([`crate::online_trainer`]); this module picks from its losses.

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
