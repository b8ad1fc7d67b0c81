//! Linear assignment, the one solver behind every association in rpf:
//!
//! - [`solve`]: exact minimum-cost assignment of a rectangular matrix
//!   (Kuhn-Munkres with potentials, O(n²m));
//! - [`assign_with_limit`]: what ByteTrack calls `lap.lapjv(cost, extend_cost=True,
//!   cost_limit=t)`: pairs costing more than the limit are left unmatched (the
//!   matrix is extended with `t/2` dummy costs and solved exactly);
//! - [`assign_finite`]: what py-motmetrics does with NaN-masked distances: as
//!   many finite pairs as possible, then the cheapest.

/// Minimum-cost assignment; `cost` is row-major `rows × cols`, all finite.
/// Returns, for each row, its column (every row gets one when rows ≤ cols).
pub fn solve(cost: &[f64], rows: usize, cols: usize) -> Vec<Option<usize>> {
    assert_eq!(cost.len(), rows * cols, "cost matrix is {rows}×{cols}");
    if rows == 0 || cols == 0 {
        return vec![None; rows];
    }
    if rows > cols {
        // Solve the transpose and invert.
        let t: Vec<f64> = (0..cols * rows).map(|k| cost[(k % rows) * cols + k / rows]).collect();
        let by_col = solve(&t, cols, rows);
        let mut out = vec![None; rows];
        for (c, r) in by_col.into_iter().enumerate() {
            if let Some(r) = r {
                out[r] = Some(c);
            }
        }
        return out;
    }
    // e-maxx Hungarian, 1-based with a virtual column 0.
    let (n, m) = (rows, cols);
    let a = |i: usize, j: usize| cost[(i - 1) * m + (j - 1)];
    let mut u = vec![0.0f64; n + 1];
    let mut v = vec![0.0f64; m + 1];
    let mut p = vec![0usize; m + 1];
    let mut way = vec![0usize; m + 1];
    for i in 1..=n {
        p[0] = i;
        let mut j0 = 0usize;
        let mut minv = vec![f64::INFINITY; m + 1];
        let mut used = vec![false; m + 1];
        loop {
            used[j0] = true;
            let i0 = p[j0];
            let mut delta = f64::INFINITY;
            let mut j1 = 0usize;
            for j in 1..=m {
                if !used[j] {
                    let cur = a(i0, j) - u[i0] - v[j];
                    if cur < minv[j] {
                        minv[j] = cur;
                        way[j] = j0;
                    }
                    if minv[j] < delta {
                        delta = minv[j];
                        j1 = j;
                    }
                }
            }
            for j in 0..=m {
                if used[j] {
                    u[p[j]] += delta;
                    v[j] -= delta;
                } else {
                    minv[j] -= delta;
                }
            }
            j0 = j1;
            if p[j0] == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            p[j0] = p[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    let mut out = vec![None; n];
    for j in 1..=m {
        if p[j] != 0 {
            out[p[j] - 1] = Some(j - 1);
        }
    }
    out
}

/// Matches and the unmatched rows and columns of an assignment.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Assignment {
    pub matches: Vec<(usize, usize)>,
    pub unmatched_rows: Vec<usize>,
    pub unmatched_cols: Vec<usize>,
}

/// `lap.lapjv(cost, extend_cost=True, cost_limit=limit)`: the square matrix
/// `[[cost, limit/2], [limit/2, 0]]` solved exactly, so a pair is matched only
/// when that beats leaving both unmatched.
pub fn assign_with_limit(cost: &[f64], rows: usize, cols: usize, limit: f64) -> Assignment {
    if rows == 0 || cols == 0 {
        return Assignment { matches: vec![], unmatched_rows: (0..rows).collect(), unmatched_cols: (0..cols).collect() };
    }
    let n = rows + cols;
    let mut ext = vec![limit / 2.0; n * n];
    for i in 0..n {
        for j in 0..n {
            if i < rows && j < cols {
                ext[i * n + j] = cost[i * cols + j];
            } else if i >= rows && j >= cols {
                ext[i * n + j] = 0.0;
            }
        }
    }
    let sol = solve(&ext, n, n);
    let mut a = Assignment::default();
    let mut col_used = vec![false; cols];
    for (i, c) in sol.iter().enumerate().take(rows) {
        match c {
            Some(j) if *j < cols => {
                a.matches.push((i, *j));
                col_used[*j] = true;
            }
            _ => a.unmatched_rows.push(i),
        }
    }
    a.unmatched_cols = (0..cols).filter(|j| !col_used[*j]).collect();
    a
}

/// Assignment over the finite entries only (NaN or ∞ = not allowed): the most
/// finite pairs possible, and among those the cheapest.
pub fn assign_finite(cost: &[f64], rows: usize, cols: usize) -> Vec<(usize, usize)> {
    let finite: Vec<f64> = cost.iter().copied().filter(|c| c.is_finite()).collect();
    if finite.is_empty() {
        return vec![];
    }
    let (lo, hi) = finite.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), c| (l.min(*c), h.max(*c)));
    // Costlier than any assignment of finite pairs: using one fewer finite pair never pays.
    let big = (hi - lo + 1.0) * (rows.min(cols) as f64 + 1.0) + hi.abs() + 1.0;
    let filled: Vec<f64> = cost.iter().map(|c| if c.is_finite() { *c } else { big }).collect();
    solve(&filled, rows, cols).into_iter().enumerate().filter_map(|(i, j)| j.filter(|j| cost[i * cols + j].is_finite()).map(|j| (i, j))).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn brute_force(cost: &[f64], rows: usize, cols: usize) -> f64 {
        // Every injection of rows into columns (rows ≤ cols, small sizes).
        fn go(r: usize, rows: usize, cols: usize, used: &mut Vec<bool>, cost: &[f64]) -> f64 {
            if r == rows {
                return 0.0;
            }
            let mut best = f64::INFINITY;
            for c in 0..cols {
                if !used[c] {
                    used[c] = true;
                    best = best.min(cost[r * cols + c] + go(r + 1, rows, cols, used, cost));
                    used[c] = false;
                }
            }
            best
        }
        go(0, rows, cols, &mut vec![false; cols], cost)
    }

    proptest! {
        #[test]
        fn hungarian_is_optimal(rows in 1usize..5, extra in 0usize..3, seed in proptest::collection::vec(0u32..1000, 64)) {
            let cols = rows + extra;
            let cost: Vec<f64> = (0..rows * cols).map(|k| seed[k % seed.len()] as f64 / 100.0 + k as f64 * 1e-6).collect();
            let sol = solve(&cost, rows, cols);
            let total: f64 = sol.iter().enumerate().map(|(r, c)| cost[r * cols + c.unwrap()]).sum();
            prop_assert!((total - brute_force(&cost, rows, cols)).abs() < 1e-9);
            // The transpose gives the same optimum.
            let t: Vec<f64> = (0..cols * rows).map(|k| cost[(k % rows) * cols + k / rows]).collect();
            let sol_t = solve(&t, cols, rows);
            let total_t: f64 = sol_t.iter().enumerate().filter_map(|(c, r)| r.map(|r| t[c * rows + r])).sum();
            prop_assert!((total - total_t).abs() < 1e-9);
        }
    }

    #[test]
    fn the_limit_leaves_expensive_pairs_unmatched() {
        // 2 tracks × 3 detections.
        let cost = [0.1, 0.9, 0.95, 0.85, 0.2, 0.99];
        let a = assign_with_limit(&cost, 2, 3, 0.8);
        assert_eq!(a.matches, vec![(0, 0), (1, 1)]);
        assert_eq!(a.unmatched_cols, vec![2]);
        let a = assign_with_limit(&cost, 2, 3, 0.15);
        assert_eq!(a.matches, vec![(0, 0)]);
        assert_eq!(a.unmatched_rows, vec![1]);
        assert_eq!(a.unmatched_cols, vec![1, 2]);
    }

    #[test]
    fn finite_assignment_prefers_more_pairs() {
        // Greedy-cheapest would take (0,0) and leave row 1 without a finite partner.
        let nan = f64::NAN;
        let cost = [0.1, 0.4, 0.2, nan];
        assert_eq!(assign_finite(&cost, 2, 2), vec![(0, 1), (1, 0)]);
        assert!(assign_finite(&[nan, nan], 1, 2).is_empty());
    }
}
