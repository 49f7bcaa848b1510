//! Symmetric positive definite banded matrix with half-bandwidth 10 and its in-place Cholesky
//! factorisation. Hand-written: nalgebra and the other maintained Rust linear-algebra crates
//! offer no banded Cholesky/LDLᵀ, and with the interleaved DOF order (x_i, spin_i, x_{i+1}, …)
//! every stencil of the thread touches at most 11 consecutive unknowns, so the solve is O(n).

/// Half-bandwidth: the widest stencil (bending at a vertex) spans 11 consecutive DOFs.
pub(crate) const HALF_BANDWIDTH: usize = 10;
const W: usize = HALF_BANDWIDTH + 1;

/// Lower band of a symmetric matrix, row-major with the diagonal last in each row:
/// `a[i * W + (j + 10 − i)]` holds A(i, j) for i − 10 ≤ j ≤ i (entries with j < 0 stay zero),
/// so the dot products of the factorisation run over contiguous, increasing slices.
#[derive(Debug, Default)]
pub(crate) struct BandMatrix {
    n: usize,
    a: Vec<f64>,
}

const B: usize = HALF_BANDWIDTH;

impl BandMatrix {
    /// Resize to n×n and zero, reusing the allocation.
    pub(crate) fn reset(&mut self, n: usize) {
        self.n = n;
        self.a.clear();
        self.a.resize(n * W, 0.0);
    }

    #[inline]
    fn idx(i: usize, j: usize) -> usize {
        i * W + (j + B - i)
    }

    /// Add `v` to A(i, j) (and by symmetry A(j, i)); requires j ≤ i ≤ j + 10.
    #[inline]
    pub(crate) fn add_lower(&mut self, i: usize, j: usize, v: f64) {
        debug_assert!(j <= i && i - j <= HALF_BANDWIDTH);
        self.a[Self::idx(i, j)] += v;
    }

    /// A(i, j) for |i − j| ≤ 10.
    #[inline]
    pub(crate) fn get(&self, i: usize, j: usize) -> f64 {
        let (r, c) = if i >= j { (i, j) } else { (j, i) };
        self.a[Self::idx(r, c)]
    }

    /// Add w·g·gᵀ where g is a dense vector over DOFs offset..offset+g.len() (len ≤ 11).
    #[inline]
    pub(crate) fn add_rank1(&mut self, offset: usize, g: &[f64], w: f64) {
        for (p, &gp) in g.iter().enumerate() {
            if gp == 0.0 {
                continue;
            }
            let wgp = w * gp;
            // Row offset+p, columns offset..=offset+p sit at B−p ..= B of that row.
            let start = (offset + p) * W + B - p;
            let row = &mut self.a[start..start + p + 1];
            for (r, &gq) in row.iter_mut().zip(&g[..=p]) {
                *r += wgp * gq;
            }
        }
    }

    /// Replace row and column i by the identity row (for prescribed DOFs, after their
    /// contribution has been moved to the right-hand side).
    pub(crate) fn set_identity_row(&mut self, i: usize) {
        let lo = i.saturating_sub(B);
        for j in lo..i {
            self.a[Self::idx(i, j)] = 0.0;
        }
        let hi = (i + B).min(self.n - 1);
        for r in (i + 1)..=hi {
            self.a[Self::idx(r, i)] = 0.0;
        }
        self.a[Self::idx(i, i)] = 1.0;
    }

    /// y = A·x for the (unfactored) symmetric band matrix.
    pub(crate) fn mul(&self, x: &[f64], y: &mut [f64]) {
        let n = self.n;
        for v in y.iter_mut() {
            *v = 0.0;
        }
        for i in 0..n {
            let lo = i.saturating_sub(B);
            y[i] += self.a[Self::idx(i, i)] * x[i];
            for j in lo..i {
                let a = self.a[Self::idx(i, j)];
                y[i] += a * x[j];
                y[j] += a * x[i];
            }
        }
    }

    /// In-place Cholesky A = L·Lᵀ, right-looking: each column is scaled, then the (at most
    /// 10×10) trailing triangle is updated with independent multiply-adds (contiguous row
    /// slices, no dependent accumulation chain). Returns the first non-positive pivot's index.
    pub(crate) fn factor(&mut self) -> Result<(), usize> {
        let n = self.n;
        let mut col = [0.0; B];
        for k in 0..n {
            let d = self.a[k * W + B];
            if d.is_nan() || d <= 0.0 || !d.is_finite() {
                return Err(k);
            }
            let d = d.sqrt();
            self.a[k * W + B] = d;
            let m = B.min(n - 1 - k);
            let inv = 1.0 / d;
            for (r, c) in col.iter_mut().enumerate().take(m) {
                let i = k + 1 + r;
                let idx = i * W + (k + B - i);
                self.a[idx] *= inv;
                *c = self.a[idx];
            }
            // a(i, j) -= L(i, k) L(j, k) for k < j <= i <= k + m.
            for r in 0..m {
                let i = k + 1 + r;
                let lik = col[r];
                // Row i, columns k+1 ..= i sit at offsets (k + 1 + B − i) ..= B.
                let start = i * W + (k + 1 + B - i);
                let row = &mut self.a[start..start + r + 1];
                for (x, &ljk) in row.iter_mut().zip(&col[..=r]) {
                    *x -= lik * ljk;
                }
            }
        }
        Ok(())
    }

    /// Solve L·Lᵀ x = b in place (after `factor`).
    pub(crate) fn solve_in_place(&self, b: &mut [f64]) {
        let n = self.n;
        for i in 0..n {
            let lo = i.saturating_sub(B);
            let row = &self.a[i * W + (lo + B - i)..i * W + B];
            let s: f64 = row.iter().zip(&b[lo..i]).map(|(l, x)| l * x).sum();
            b[i] = (b[i] - s) / self.a[i * W + B];
        }
        for i in (0..n).rev() {
            let x = b[i] / self.a[i * W + B];
            b[i] = x;
            // Subtract column i of L (row i of Lᵀ) from the rows above.
            let lo = i.saturating_sub(B);
            let row = &self.a[i * W + (lo + B - i)..i * W + B];
            for (bk, l) in b[lo..i].iter_mut().zip(row) {
                *bk -= l * x;
            }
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
                    .map(|j| {
                        if i.abs_diff(j) <= HALF_BANDWIDTH {
                            m.get(i, j)
                        } else {
                            0.0
                        }
                    })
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
