//! The per-part target classifier: ridge regression in closed form,
//! `W = (XᵀX + λI)⁻¹ Xᵀ y` (target 1, others 0), solved in its dual form
//! `W = Xᵀ (XXᵀ + λI)⁻¹ y` when there are fewer samples K than feature
//! dimensions C (the usual case: |S| = 64 samples, C = 128 or 512), so the
//! system is K×K instead of C×C. Both forms give the same W.
//!
//! λ may also be chosen per fit ([`Ridge::fit_choosing_lambda`]): the candidate whose
//! leave-one-out error on the samples themselves is smallest. Its closed form
//! needs no refits: with `A = XXᵀ + λI` and `α = A⁻¹y`, the residual of sample
//! i predicted by the fit without it is `αᵢ / (A⁻¹)ᵢᵢ` (the hat matrix is
//! `I − λA⁻¹`), so each candidate costs one K×K factorisation.

/// Cholesky factor `L` of symmetric positive-definite `A` (n×n, row-major), in place (lower triangle).
fn cholesky_factor(a: &mut [f64], n: usize) -> Result<(), RidgeError> {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if d <= 0.0 || !d.is_finite() {
            return Err(RidgeError::NotPositiveDefinite);
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
    Ok(())
}

/// Solves `L Lᵀ x = b` in place of `b`, `l` from [`cholesky_factor`].
fn cholesky_substitute(l: &[f64], b: &mut [f64], n: usize) {
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i * n + k] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= l[k * n + i] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
}

/// Solves `A x = b` for symmetric positive-definite `A` (n×n, row-major), in place of `b`.
fn cholesky_solve(a: &mut [f64], b: &mut [f64], n: usize) -> Result<(), RidgeError> {
    cholesky_factor(a, n)?;
    cholesky_substitute(a, b, n);
    Ok(())
}

/// The diagonal of `A⁻¹` from its Cholesky factor: `(A⁻¹)ᵢᵢ = Σₖ ((L⁻¹)ₖᵢ)²`.
fn inverse_diagonal(l: &[f64], n: usize) -> Vec<f64> {
    let mut diag = vec![0.0; n];
    let mut col = vec![0.0; n];
    for i in 0..n {
        // Column i of L⁻¹: forward substitution of eᵢ (zero above row i).
        for r in 0..n {
            col[r] = 0.0;
        }
        for r in i..n {
            let mut s = if r == i { 1.0 } else { 0.0 };
            for k in i..r {
                s -= l[r * n + k] * col[k];
            }
            col[r] = s / l[r * n + r];
        }
        diag[i] = col[i..].iter().map(|v| v * v).sum();
    }
    diag
}

/// The Gram matrix `XXᵀ` of K samples (K×K, row-major).
fn gram(samples: &[&[f32]]) -> Vec<f64> {
    let k = samples.len();
    let mut g = vec![0.0; k * k];
    for i in 0..k {
        for j in 0..=i {
            let v: f64 = samples[i].iter().zip(samples[j]).map(|(a, b)| *a as f64 * *b as f64).sum();
            g[i * k + j] = v;
            g[j * k + i] = v;
        }
    }
    g
}

/// Mean squared leave-one-out residual of ridge with `lambda` on a Gram matrix,
/// and the fit's dual coefficients `α`.
fn leave_one_out(g: &[f64], targets: &[f64], lambda: f64) -> Result<(f64, Vec<f64>), RidgeError> {
    let k = targets.len();
    let mut a = g.to_vec();
    for i in 0..k {
        a[i * k + i] += lambda;
    }
    cholesky_factor(&mut a, k)?;
    let mut alpha = targets.to_vec();
    cholesky_substitute(&a, &mut alpha, k);
    let diag = inverse_diagonal(&a, k);
    let error = alpha.iter().zip(&diag).map(|(al, d)| (al / d).powi(2)).sum::<f64>() / k as f64;
    Ok((error, alpha))
}

/// The feature count C of K samples, checked to be the same in each and K to match the targets.
fn check_samples(samples: &[&[f32]], targets: &[f64]) -> Result<usize, RidgeError> {
    if samples.is_empty() || samples.len() != targets.len() {
        return Err(RidgeError::Empty);
    }
    let c = samples[0].len();
    if let Some((index, s)) = samples.iter().enumerate().find(|(_, s)| s.len() != c) {
        return Err(RidgeError::Dimension { index, got: s.len(), expected: c });
    }
    Ok(c)
}

/// `W = Xᵀα`, the primal weights of the dual coefficients.
fn dual_weights(samples: &[&[f32]], alpha: &[f64]) -> Vec<f64> {
    let c = samples[0].len();
    (0..c).map(|d| samples.iter().zip(alpha).map(|(s, a)| s[d] as f64 * a).sum()).collect()
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RidgeError {
    #[error("no samples")]
    Empty,
    #[error("sample {index} has {got} dimensions, expected {expected}")]
    Dimension { index: usize, got: usize, expected: usize },
    #[error("the regularised system is not positive definite (λ must be > 0)")]
    NotPositiveDefinite,
}

/// A fitted ridge regressor (no intercept, as the paper's Eq. 3 uses it).
#[derive(Debug, Clone, PartialEq)]
pub struct Ridge {
    pub weights: Vec<f64>,
}

impl Ridge {
    /// Fits `samples` (K rows of C features) to `targets` with regulariser `lambda`.
    pub fn fit(samples: &[&[f32]], targets: &[f64], lambda: f64) -> Result<Ridge, RidgeError> {
        let c = check_samples(samples, targets)?;
        let k = samples.len();
        if k < c {
            // Dual: α = (XXᵀ + λI)⁻¹ y, W = Xᵀα.
            let mut g = gram(samples);
            for i in 0..k {
                g[i * k + i] += lambda;
            }
            let mut alpha = targets.to_vec();
            cholesky_solve(&mut g, &mut alpha, k)?;
            Ok(Ridge { weights: dual_weights(samples, &alpha) })
        } else {
            // Primal: (XᵀX + λI) W = Xᵀy.
            let x = |i: usize, j: usize| samples[i][j] as f64;
            let mut a = vec![0.0; c * c];
            for p in 0..c {
                for q in 0..=p {
                    let v: f64 = (0..k).map(|i| x(i, p) * x(i, q)).sum::<f64>() + if p == q { lambda } else { 0.0 };
                    a[p * c + q] = v;
                    a[q * c + p] = v;
                }
            }
            let mut w: Vec<f64> = (0..c).map(|p| (0..k).map(|i| x(i, p) * targets[i]).sum()).collect();
            cholesky_solve(&mut a, &mut w, c)?;
            Ok(Ridge { weights: w })
        }
    }

    /// As [`Self::fit`], with the λ of `candidates` whose fit predicts each sample
    /// best when left out (smallest mean squared leave-one-out residual; the first
    /// on a tie), which it returns too. One candidate: [`Self::fit`] with it,
    /// nothing else computed.
    pub fn fit_choosing_lambda(samples: &[&[f32]], targets: &[f64], candidates: &[f64]) -> Result<(Ridge, f64), RidgeError> {
        let c = check_samples(samples, targets)?;
        let lambdas = match candidates {
            [] => return Err(RidgeError::Empty),
            [lambda] => return Ok((Ridge::fit(samples, targets, *lambda)?, *lambda)),
            several => several,
        };
        let g = gram(samples);
        let mut best: Option<(f64, f64, Vec<f64>)> = None;
        for &lambda in lambdas {
            let (error, alpha) = leave_one_out(&g, targets, lambda)?;
            if best.as_ref().is_none_or(|(_, e, _)| error < *e) {
                best = Some((lambda, error, alpha));
            }
        }
        let (lambda, _, alpha) = best.expect("two or more candidates");
        // The chosen λ's α solves the system the dual form of `fit` solves: no second fit,
        // unless `fit` would take the primal form.
        let ridge = if samples.len() < c { Ridge { weights: dual_weights(samples, &alpha) } } else { Ridge::fit(samples, targets, lambda)? };
        Ok((ridge, lambda))
    }

    pub fn predict(&self, feature: &[f32]) -> f64 {
        self.weights.iter().zip(feature).map(|(w, f)| w * *f as f64).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(seed: &mut u64) -> f32 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*seed >> 33) as f32 / (1u64 << 31) as f32) - 0.5
    }

    /// Normal equations solved by Gaussian elimination with partial pivoting, in f64:
    /// an independent reference for the closed form.
    fn reference(samples: &[Vec<f32>], y: &[f64], lambda: f64) -> Vec<f64> {
        let c = samples[0].len();
        let mut a = vec![vec![0.0; c + 1]; c];
        for p in 0..c {
            for q in 0..c {
                a[p][q] = samples.iter().map(|s| s[p] as f64 * s[q] as f64).sum::<f64>() + if p == q { lambda } else { 0.0 };
            }
            a[p][c] = samples.iter().zip(y).map(|(s, t)| s[p] as f64 * t).sum();
        }
        for col in 0..c {
            let piv = (col..c).max_by(|i, j| a[*i][col].abs().total_cmp(&a[*j][col].abs())).unwrap();
            a.swap(col, piv);
            for r in 0..c {
                if r != col {
                    let f = a[r][col] / a[col][col];
                    for k in col..=c {
                        a[r][k] -= f * a[col][k];
                    }
                }
            }
        }
        (0..c).map(|i| a[i][c] / a[i][i]).collect()
    }

    #[test]
    fn closed_form_matches_the_normal_equations_in_both_forms() {
        let mut seed = 7u64;
        for (k, c) in [(12usize, 40usize), (40, 12)] {
            let samples: Vec<Vec<f32>> = (0..k).map(|_| (0..c).map(|_| lcg(&mut seed)).collect()).collect();
            let y: Vec<f64> = (0..k).map(|i| (i % 2) as f64).collect();
            let refs: Vec<&[f32]> = samples.iter().map(|s| s.as_slice()).collect();
            let got = Ridge::fit(&refs, &y, 1.0).unwrap();
            let want = reference(&samples, &y, 1.0);
            let err = got.weights.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(err < 1e-6, "K={k} C={c}: max |ΔW| = {err:e}");
        }
    }

    #[test]
    fn the_closed_form_leave_one_out_error_is_that_of_refitting_without_each_sample() {
        let mut seed = 11u64;
        let (k, c) = (14usize, 30usize);
        let samples: Vec<Vec<f32>> = (0..k).map(|_| (0..c).map(|_| lcg(&mut seed)).collect()).collect();
        let y: Vec<f64> = (0..k).map(|i| (i % 3 == 0) as u8 as f64).collect();
        let refs: Vec<&[f32]> = samples.iter().map(|s| s.as_slice()).collect();
        for lambda in [0.05, 0.5, 5.0] {
            let brute: f64 = (0..k)
                .map(|i| {
                    let rest: Vec<&[f32]> = (0..k).filter(|&j| j != i).map(|j| refs[j]).collect();
                    let ys: Vec<f64> = (0..k).filter(|&j| j != i).map(|j| y[j]).collect();
                    (y[i] - Ridge::fit(&rest, &ys, lambda).unwrap().predict(refs[i])).powi(2)
                })
                .sum::<f64>()
                / k as f64;
            let (closed, _) = leave_one_out(&gram(&refs), &y, lambda).unwrap();
            assert!((closed - brute).abs() < 1e-9 * brute.max(1.0), "λ = {lambda}: closed form {closed}, refits {brute}");
        }
    }

    #[test]
    fn leave_one_out_picks_a_small_lambda_for_separable_classes_and_a_large_one_for_noise() {
        let mut seed = 3u64;
        let c = 20;
        // Two tight clusters, one per class: little regularisation predicts left-out samples best.
        let centre: [Vec<f32>; 2] = [(0..c).map(|_| lcg(&mut seed)).collect(), (0..c).map(|_| lcg(&mut seed)).collect()];
        let clustered: Vec<Vec<f32>> = (0..16).map(|i| centre[i % 2].iter().map(|v| v + 0.01 * lcg(&mut seed)).collect()).collect();
        let y: Vec<f64> = (0..16).map(|i| (i % 2) as f64).collect();
        let refs: Vec<&[f32]> = clustered.iter().map(|s| s.as_slice()).collect();
        let candidates = [0.01, 0.1, 1.0, 10.0];
        let chosen = |refs: &[&[f32]], candidates: &[f64]| Ridge::fit_choosing_lambda(refs, &y, candidates).map(|(_, l)| l);
        assert_eq!(chosen(&refs, &candidates).unwrap(), 0.01);
        // The fit is the chosen λ's own.
        assert_eq!(Ridge::fit_choosing_lambda(&refs, &y, &candidates).unwrap().0, Ridge::fit(&refs, &y, 0.01).unwrap());
        // Labels unrelated to the features: the fit that predicts least (λ large, scores near 0) wins.
        let noise: Vec<Vec<f32>> = (0..16).map(|_| (0..c).map(|_| lcg(&mut seed)).collect()).collect();
        let refs: Vec<&[f32]> = noise.iter().map(|s| s.as_slice()).collect();
        assert_eq!(chosen(&refs, &candidates).unwrap(), 10.0);
        // One candidate is the fixed λ of the paper: returned as it is.
        assert_eq!(chosen(&refs, &[1.0]).unwrap(), 1.0);
        assert_eq!(chosen(&refs, &[]), Err(RidgeError::Empty));
    }

    #[test]
    fn bad_input_is_an_error() {
        assert_eq!(Ridge::fit(&[], &[], 1.0), Err(RidgeError::Empty));
        let a = [1.0f32, 2.0];
        let b = [1.0f32];
        assert_eq!(Ridge::fit(&[&a, &b], &[1.0, 0.0], 1.0), Err(RidgeError::Dimension { index: 1, got: 1, expected: 2 }));
        let zero = [0.0f32, 0.0];
        assert_eq!(Ridge::fit(&[&zero], &[1.0], 0.0).unwrap_err(), RidgeError::NotPositiveDefinite);
    }
}
