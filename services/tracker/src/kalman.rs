//! The two Kalman filters the trackers use.
//!
//! - [`XyahKalman`]: ByteTrack's (from DeepSORT): state (cx, cy, a, h) and their
//!   velocities, constant velocity, noise scaled by the box height
//!   (position h/20, velocity h/160).
//! - [`XysrKalman`]: SORT's and OC-SORT's (filterpy): state (cx, cy, s = area,
//!   r = aspect) plus velocities of cx, cy, s; r is constant.

/// Small dense matrix helpers (row-major `[[f64; N]; N]`).
fn matmul<const A: usize, const B: usize, const C: usize>(x: &[[f64; B]; A], y: &[[f64; C]; B]) -> [[f64; C]; A] {
    let mut out = [[0.0; C]; A];
    for i in 0..A {
        for k in 0..B {
            let xik = x[i][k];
            for j in 0..C {
                out[i][j] += xik * y[k][j];
            }
        }
    }
    out
}

fn transpose<const A: usize, const B: usize>(x: &[[f64; B]; A]) -> [[f64; A]; B] {
    let mut out = [[0.0; A]; B];
    for i in 0..A {
        for j in 0..B {
            out[j][i] = x[i][j];
        }
    }
    out
}

/// Solves `S X = B` for symmetric positive-definite 4×4 `S` (Cholesky), `B` 4×N.
fn cholesky_solve<const N: usize>(s: &[[f64; 4]; 4], b: &[[f64; N]; 4]) -> [[f64; N]; 4] {
    let mut l = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..=i {
            let mut sum = s[i][j];
            for k in 0..j {
                sum -= l[i][k] * l[j][k];
            }
            l[i][j] = if i == j { sum.max(1e-300).sqrt() } else { sum / l[j][j] };
        }
    }
    let mut x = *b;
    for c in 0..N {
        for i in 0..4 {
            let mut v = x[i][c];
            for k in 0..i {
                v -= l[i][k] * x[k][c];
            }
            x[i][c] = v / l[i][i];
        }
        for i in (0..4).rev() {
            let mut v = x[i][c];
            for k in i + 1..4 {
                v -= l[k][i] * x[k][c];
            }
            x[i][c] = v / l[i][i];
        }
    }
    x
}

/// ByteTrack's Kalman filter over (cx, cy, a, h, vcx, vcy, va, vh).
#[derive(Debug, Clone, Copy)]
pub struct XyahKalman {
    pub std_weight_position: f64,
    pub std_weight_velocity: f64,
}

impl Default for XyahKalman {
    fn default() -> Self {
        XyahKalman { std_weight_position: 1.0 / 20.0, std_weight_velocity: 1.0 / 160.0 }
    }
}

pub type Mean8 = [f64; 8];
pub type Cov8 = [[f64; 8]; 8];

fn diag8(d: [f64; 8]) -> Cov8 {
    let mut m = [[0.0; 8]; 8];
    for i in 0..8 {
        m[i][i] = d[i] * d[i];
    }
    m
}

impl XyahKalman {
    pub fn initiate(&self, z: [f64; 4]) -> (Mean8, Cov8) {
        let (p, v) = (self.std_weight_position, self.std_weight_velocity);
        let h = z[3];
        let mean = [z[0], z[1], z[2], z[3], 0.0, 0.0, 0.0, 0.0];
        let cov = diag8([2.0 * p * h, 2.0 * p * h, 1e-2, 2.0 * p * h, 10.0 * v * h, 10.0 * v * h, 1e-5, 10.0 * v * h]);
        (mean, cov)
    }

    pub fn predict(&self, mean: &mut Mean8, cov: &mut Cov8) {
        let (p, v) = (self.std_weight_position, self.std_weight_velocity);
        let h = mean[3];
        let q = diag8([p * h, p * h, 1e-2, p * h, v * h, v * h, 1e-5, v * h]);
        for i in 0..4 {
            mean[i] += mean[i + 4];
        }
        // F P Fᵀ with F = [[I, I], [0, I]].
        let mut fp = *cov;
        for i in 0..4 {
            for j in 0..8 {
                fp[i][j] += cov[i + 4][j];
            }
        }
        let mut out = fp;
        for i in 0..8 {
            for j in 0..4 {
                out[i][j] += fp[i][j + 4];
            }
        }
        for i in 0..8 {
            for j in 0..8 {
                cov[i][j] = out[i][j] + q[i][j];
            }
        }
    }

    pub fn update(&self, mean: &mut Mean8, cov: &mut Cov8, z: [f64; 4]) {
        let p = self.std_weight_position;
        let h = mean[3];
        let r = [p * h, p * h, 1e-1, p * h];
        // Projection: H = [I 0].
        let mut s = [[0.0; 4]; 4];
        for i in 0..4 {
            for j in 0..4 {
                s[i][j] = cov[i][j];
            }
            s[i][i] += r[i] * r[i];
        }
        // K = P Hᵀ S⁻¹  ⇔  Kᵀ = S⁻¹ (P Hᵀ)ᵀ = S⁻¹ P[0..4, :].
        let mut pht_t = [[0.0; 8]; 4];
        pht_t.copy_from_slice(&cov[..4]);
        let kt = cholesky_solve(&s, &pht_t);
        let k = transpose(&kt); // 8×4
        let innov = [z[0] - mean[0], z[1] - mean[1], z[2] - mean[2], z[3] - mean[3]];
        for i in 0..8 {
            mean[i] += (0..4).map(|j| k[i][j] * innov[j]).sum::<f64>();
        }
        let ks = matmul(&k, &s);
        let kskt = matmul(&ks, &kt);
        for i in 0..8 {
            for j in 0..8 {
                cov[i][j] -= kskt[i][j];
            }
        }
    }
}

/// SORT's Kalman filter (filterpy defaults, SORT's noise settings), state
/// (cx, cy, s, r, vcx, vcy, vs).
#[derive(Debug, Clone)]
pub struct XysrKalman {
    pub x: [f64; 7],
    pub p: [[f64; 7]; 7],
    q: [[f64; 7]; 7],
    r: [[f64; 4]; 4],
}

/// `[x1, y1, x2, y2]` → `[cx, cy, area, aspect]`.
pub fn tlbr_to_xysr(b: [f64; 4]) -> [f64; 4] {
    let (w, h) = (b[2] - b[0], b[3] - b[1]);
    [b[0] + w / 2.0, b[1] + h / 2.0, w * h, w / h]
}

/// `[cx, cy, area, aspect]` → `[x1, y1, x2, y2]`.
pub fn xysr_to_tlbr(x: &[f64]) -> [f64; 4] {
    let w = (x[2] * x[3]).sqrt();
    let h = x[2] / w;
    [x[0] - w / 2.0, x[1] - h / 2.0, x[0] + w / 2.0, x[1] + h / 2.0]
}

impl XysrKalman {
    pub fn new(tlbr: [f64; 4]) -> XysrKalman {
        let mut p = [[0.0; 7]; 7];
        let mut q = [[0.0; 7]; 7];
        for i in 0..7 {
            p[i][i] = if i >= 4 { 10000.0 } else { 10.0 };
            q[i][i] = if i >= 4 { 0.01 } else { 1.0 };
        }
        q[6][6] *= 0.01;
        let mut r = [[0.0; 4]; 4];
        for (i, row) in r.iter_mut().enumerate() {
            row[i] = if i >= 2 { 10.0 } else { 1.0 };
        }
        let z = tlbr_to_xysr(tlbr);
        XysrKalman { x: [z[0], z[1], z[2], z[3], 0.0, 0.0, 0.0], p, q, r }
    }

    pub fn predict(&mut self) {
        for i in 0..3 {
            self.x[i] += self.x[i + 4];
        }
        let mut f = [[0.0; 7]; 7];
        for (i, row) in f.iter_mut().enumerate() {
            row[i] = 1.0;
        }
        for i in 0..3 {
            f[i][i + 4] = 1.0;
        }
        let fp = matmul(&f, &self.p);
        let fpf = matmul(&fp, &transpose(&f));
        for i in 0..7 {
            for j in 0..7 {
                self.p[i][j] = fpf[i][j] + self.q[i][j];
            }
        }
    }

    pub fn update(&mut self, z: [f64; 4]) {
        let mut s = self.r;
        for i in 0..4 {
            for j in 0..4 {
                s[i][j] += self.p[i][j];
            }
        }
        let mut ph_t = [[0.0; 7]; 4]; // (P Hᵀ)ᵀ = H P (first 4 rows of P)
        ph_t[..4].copy_from_slice(&self.p[..4]);
        let kt = cholesky_solve(&s, &ph_t);
        let k = transpose(&kt); // 7×4
        let y = [z[0] - self.x[0], z[1] - self.x[1], z[2] - self.x[2], z[3] - self.x[3]];
        for i in 0..7 {
            self.x[i] += (0..4).map(|j| k[i][j] * y[j]).sum::<f64>();
        }
        // Joseph form, as filterpy: P = (I − KH) P (I − KH)ᵀ + K R Kᵀ.
        let mut ikh = [[0.0; 7]; 7];
        for i in 0..7 {
            ikh[i][i] = 1.0;
            for j in 0..4 {
                ikh[i][j] -= k[i][j];
            }
        }
        let a = matmul(&matmul(&ikh, &self.p), &transpose(&ikh));
        let krk = matmul(&matmul(&k, &self.r), &kt);
        for i in 0..7 {
            for j in 0..7 {
                self.p[i][j] = a[i][j] + krk[i][j];
            }
        }
    }

    pub fn tlbr(&self) -> [f64; 4] {
        xysr_to_tlbr(&self.x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xyah_tracks_a_box_moving_at_constant_speed() {
        let kf = XyahKalman::default();
        let (mut m, mut c) = kf.initiate([100.0, 50.0, 0.5, 80.0]);
        for t in 1..30 {
            kf.predict(&mut m, &mut c);
            kf.update(&mut m, &mut c, [100.0 + 3.0 * t as f64, 50.0, 0.5, 80.0]);
        }
        assert!((m[4] - 3.0).abs() < 0.05, "velocity {}", m[4]);
        kf.predict(&mut m, &mut c);
        assert!((m[0] - (100.0 + 3.0 * 30.0)).abs() < 0.5);
        // Covariance stays symmetric.
        for i in 0..8 {
            for j in 0..8 {
                assert!((c[i][j] - c[j][i]).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn xysr_round_trips_boxes_and_follows_motion() {
        let b = [10.0, 20.0, 40.0, 80.0];
        let back = xysr_to_tlbr(&tlbr_to_xysr(b));
        assert!(b.iter().zip(back).all(|(a, b)| (a - b).abs() < 1e-9));
        let mut kf = XysrKalman::new(b);
        for t in 1..20 {
            kf.predict();
            kf.update(tlbr_to_xysr([10.0 + 2.0 * t as f64, 20.0, 40.0 + 2.0 * t as f64, 80.0]));
        }
        assert!((kf.x[4] - 2.0).abs() < 0.1, "velocity {}", kf.x[4]);
    }
}
