//! Symmetric positive definite banded matrix with half-bandwidth 10 and its in-place Cholesky
//! factorisation. Hand-written: nalgebra and the other maintained Rust linear-algebra crates
//! offer no banded Cholesky/LDLᵀ, and with the interleaved DOF order (x_i, spin_i, x_{i+1}, …)
//! every stencil of the thread touches at most 11 consecutive unknowns, so the solve is O(n).

/// Half-bandwidth: the widest stencil (bending at a vertex) spans 11 consecutive DOFs.
pub(crate) const HALF_BANDWIDTH: usize = 10;
const W: usize = HALF_BANDWIDTH + 1;

/// Lower band of a symmetric matrix, row-major: `a[i * W + (i - j)]` holds A(i, j), j ≤ i.
#[derive(Debug, Default)]
pub(crate) struct BandMatrix {
    n: usize,
    a: Vec<f64>,
}

impl BandMatrix {
    /// Resize to n×n and zero, reusing the allocation.
    pub(crate) fn reset(&mut self, n: usize) {
        self.n = n;
        self.a.clear();
        self.a.resize(n * W, 0.0);
    }

    /// Add `v` to A(i, j) (and by symmetry A(j, i)); requires j ≤ i ≤ j + 10.
    #[inline]
    pub(crate) fn add_lower(&mut self, i: usize, j: usize, v: f64) {
        debug_assert!(j <= i && i - j <= HALF_BANDWIDTH);
        self.a[i * W + (i - j)] += v;
    }

    /// A(i, j) for |i − j| ≤ 10.
    #[inline]
    pub(crate) fn get(&self, i: usize, j: usize) -> f64 {
        let (r, c) = if i >= j { (i, j) } else { (j, i) };
        self.a[r * W + (r - c)]
    }

    /// Add w·g·gᵀ where g is a dense vector over DOFs offset..offset+g.len() (len ≤ 11).
    #[inline]
    pub(crate) fn add_rank1(&mut self, offset: usize, g: &[f64], w: f64) {
        for (p, &gp) in g.iter().enumerate() {
            if gp == 0.0 {
                continue;
            }
            let wgp = w * gp;
            let row = (offset + p) * W;
            for (q, &gq) in g[..=p].iter().enumerate() {
                self.a[row + (p - q)] += wgp * gq;
            }
        }
    }

    /// Replace row and column i by the identity row (for prescribed DOFs, after their
    /// contribution has been moved to the right-hand side).
    pub(crate) fn set_identity_row(&mut self, i: usize) {
        let lo = i.saturating_sub(HALF_BANDWIDTH);
        for j in lo..i {
            self.a[i * W + (i - j)] = 0.0;
        }
        let hi = (i + HALF_BANDWIDTH).min(self.n - 1);
        for r in (i + 1)..=hi {
            self.a[r * W + (r - i)] = 0.0;
        }
        self.a[i * W] = 1.0;
    }

    /// y = A·x for the (unfactored) symmetric band matrix.
    pub(crate) fn mul(&self, x: &[f64], y: &mut [f64]) {
        let n = self.n;
        for v in y.iter_mut() {
            *v = 0.0;
        }
        for i in 0..n {
            let lo = i.saturating_sub(HALF_BANDWIDTH);
            y[i] += self.a[i * W] * x[i];
            for j in lo..i {
                let a = self.a[i * W + (i - j)];
                y[i] += a * x[j];
                y[j] += a * x[i];
            }
        }
    }

    /// In-place Cholesky A = L·Lᵀ. Returns the index of the first non-positive pivot on failure.
    pub(crate) fn factor(&mut self) -> Result<(), usize> {
        let n = self.n;
        for i in 0..n {
            let lo = i.saturating_sub(HALF_BANDWIDTH);
            for j in lo..=i {
                let klo = lo.max(j.saturating_sub(HALF_BANDWIDTH));
                let mut s = self.a[i * W + (i - j)];
                for k in klo..j {
                    s -= self.a[i * W + (i - k)] * self.a[j * W + (j - k)];
                }
                if i == j {
                    if !(s > 0.0) || !s.is_finite() {
                        return Err(i);
                    }
                    self.a[i * W] = s.sqrt();
                } else {
                    self.a[i * W + (i - j)] = s / self.a[j * W];
                }
            }
        }
        Ok(())
    }

    /// Solve L·Lᵀ x = b in place (after `factor`).
    pub(crate) fn solve_in_place(&self, b: &mut [f64]) {
        let n = self.n;
        for i in 0..n {
            let lo = i.saturating_sub(HALF_BANDWIDTH);
            let mut s = b[i];
            for k in lo..i {
                s -= self.a[i * W + (i - k)] * b[k];
            }
            b[i] = s / self.a[i * W];
        }
        for i in (0..n).rev() {
            let hi = (i + HALF_BANDWIDTH).min(n - 1);
            let mut s = b[i];
            for k in (i + 1)..=hi {
                s -= self.a[k * W + (k - i)] * b[k];
            }
            b[i] = s / self.a[i * W];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_banded_spd_system_exactly() {
        // Tridiagonal-plus-band SPD matrix; compare A·x with b.
        let n = 40;
        let mut m = BandMatrix::default();
        m.reset(n);
        for i in 0..n {
            m.add_lower(i, i, 30.0 + i as f64);
            for d in 1..=HALF_BANDWIDTH.min(i) {
                m.add_lower(i, i - d, 1.0 / (1.0 + d as f64 + i as f64 * 0.1));
            }
        }
        let dense: Vec<Vec<f64>> = (0..n)
            .map(|i| {
                (0..n)
                    .map(|j| if i.abs_diff(j) <= HALF_BANDWIDTH { m.get(i, j) } else { 0.0 })
                    .collect()
            })
            .collect();
        let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
        let mut x = b.clone();
        m.factor().expect("spd");
        m.solve_in_place(&mut x);
        for i in 0..n {
            let ax: f64 = (0..n).map(|j| dense[i][j] * x[j]).sum();
            assert!((ax - b[i]).abs() < 1e-12, "row {i}: {ax} vs {}", b[i]);
        }
    }

    #[test]
    fn rejects_an_indefinite_matrix() {
        let mut m = BandMatrix::default();
        m.reset(2);
        m.add_lower(0, 0, 1.0);
        m.add_lower(1, 0, 2.0);
        m.add_lower(1, 1, 1.0);
        assert_eq!(m.factor(), Err(1));
    }
}
