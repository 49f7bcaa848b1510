//! Separable CMA-ES (Ros & Hansen 2008; Hansen 2016, arXiv 1604.00772): an evolution strategy
//! with a diagonal covariance, step-size control by the cumulative path length, and rank-one
//! plus rank-μ updates, in ask/tell form with a serialisable state.
//!
//! Written here rather than taken from a crate: the maintained `cmaes` crate has no ask/tell
//! interface (the refine loop evaluates each generation in parallel on its own threads and
//! checkpoints between generations) and would bring nalgebra, statrs and rayon for what is, with
//! a diagonal covariance, a hundred lines of vector arithmetic. Full-covariance CMA-ES is not
//! needed: the refine plans have 40–150 knot parameters, where the separable variant learns
//! faster (Ros & Hansen).

use crate::env::RngState;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// The strategy's state between generations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SepCmaes {
    mean: Vec<f64>,
    sigma: f64,
    diag_c: Vec<f64>,
    path_sigma: Vec<f64>,
    path_c: Vec<f64>,
    generation: u64,
    lambda: usize,
    weights: Vec<f64>,
    rng: RngState,
}

/// One sampled candidate: its standard-normal draw and its point.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// z ~ N(0, I).
    pub z: Vec<f64>,
    /// x = mean + σ·√diag(C)·z.
    pub x: Vec<f64>,
}

impl SepCmaes {
    /// Start at `mean` with step size `sigma`; λ = 4 + ⌊3 ln n⌋ unless `lambda` is given.
    pub fn new(mean: Vec<f64>, sigma: f64, lambda: Option<usize>, seed: u64) -> Self {
        let n = mean.len().max(1);
        let lambda = lambda.unwrap_or(4 + (3.0 * (n as f64).ln()).floor() as usize);
        let lambda = lambda.max(2);
        let mu = lambda / 2;
        let raw: Vec<f64> = (0..mu)
            .map(|i| (mu as f64 + 0.5).ln() - ((i + 1) as f64).ln())
            .collect();
        let total: f64 = raw.iter().sum();
        let weights = raw.iter().map(|w| w / total).collect();
        let dim = mean.len();
        SepCmaes {
            mean,
            sigma,
            diag_c: vec![1.0; dim],
            path_sigma: vec![0.0; dim],
            path_c: vec![0.0; dim],
            generation: 0,
            lambda,
            weights,
            rng: RngState::of(&ChaCha8Rng::seed_from_u64(seed)),
        }
    }

    /// Population size λ.
    pub fn lambda(&self) -> usize {
        self.lambda
    }

    /// The distribution mean.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// The step size σ.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    /// Generations told so far.
    pub fn generation(&self) -> u64 {
        self.generation
    }

    /// Sample λ candidates (advances the strategy's own random stream).
    pub fn ask(&mut self) -> Vec<Candidate> {
        let mut rng = self.rng.restore().expect("a state this type wrote");
        let out = (0..self.lambda)
            .map(|_| {
                let z: Vec<f64> = (0..self.mean.len())
                    .map(|_| StandardNormal.sample(&mut rng))
                    .collect();
                let x = self
                    .mean
                    .iter()
                    .zip(&z)
                    .zip(&self.diag_c)
                    .map(|((m, z), c)| m + self.sigma * c.sqrt() * z)
                    .collect();
                Candidate { z, x }
            })
            .collect();
        self.rng = RngState::of(&rng);
        out
    }

    /// Update from the candidates of the last [`ask`](Self::ask) and their costs (lower is
    /// better; non-finite costs rank last).
    pub fn tell(&mut self, candidates: &[Candidate], costs: &[f64]) {
        let n = self.mean.len();
        if n == 0 || candidates.is_empty() {
            self.generation += 1;
            return;
        }
        let nf = n as f64;
        let mut order: Vec<usize> = (0..candidates.len()).collect();
        order.sort_by(|&a, &b| {
            let (ca, cb) = (finite_or_max(costs[a]), finite_or_max(costs[b]));
            ca.total_cmp(&cb).then(a.cmp(&b))
        });
        let mu = self.weights.len().min(order.len());
        let w = &self.weights[..mu];
        let mu_eff = 1.0 / w.iter().map(|x| x * x).sum::<f64>();
        let c_sigma = (mu_eff + 2.0) / (nf + mu_eff + 5.0);
        let d_sigma = 1.0 + 2.0 * (((mu_eff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + c_sigma;
        let c_c = (4.0 + mu_eff / nf) / (nf + 4.0 + 2.0 * mu_eff / nf);
        // Separable learning rates: the full-covariance ones × (n + 2)/3 (Ros & Hansen 2008).
        let sep = (nf + 2.0) / 3.0;
        let c_1 = (2.0 / ((nf + 1.3).powi(2) + mu_eff) * sep).min(1.0);
        let c_mu = (2.0 * (mu_eff - 2.0 + 1.0 / mu_eff) / ((nf + 2.0).powi(2) + mu_eff) * sep)
            .min(1.0 - c_1)
            .max(0.0);
        let chi_n = nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf));

        let mut z_w = vec![0.0; n];
        let mut y_w = vec![0.0; n];
        for (k, &i) in order[..mu].iter().enumerate() {
            for j in 0..n {
                let y = self.diag_c[j].sqrt() * candidates[i].z[j];
                z_w[j] += w[k] * candidates[i].z[j];
                y_w[j] += w[k] * y;
            }
        }
        for (m, y) in self.mean.iter_mut().zip(&y_w) {
            *m += self.sigma * y;
        }
        let ps_gain = (c_sigma * (2.0 - c_sigma) * mu_eff).sqrt();
        for (p, z) in self.path_sigma.iter_mut().zip(&z_w) {
            *p = (1.0 - c_sigma) * *p + ps_gain * z;
        }
        let ps_norm = self.path_sigma.iter().map(|x| x * x).sum::<f64>().sqrt();
        let g = (self.generation + 1) as f64;
        let h_sigma = ps_norm / (1.0 - (1.0 - c_sigma).powf(2.0 * g)).sqrt()
            < (1.4 + 2.0 / (nf + 1.0)) * chi_n;
        let h = if h_sigma { 1.0 } else { 0.0 };
        let pc_gain = (c_c * (2.0 - c_c) * mu_eff).sqrt();
        for (p, y) in self.path_c.iter_mut().zip(&y_w) {
            *p = (1.0 - c_c) * *p + h * pc_gain * y;
        }
        for j in 0..n {
            let rank_mu: f64 = order[..mu]
                .iter()
                .enumerate()
                .map(|(k, &i)| {
                    let y = self.diag_c[j].sqrt() * candidates[i].z[j];
                    w[k] * y * y
                })
                .sum();
            let old = self.diag_c[j];
            self.diag_c[j] = (1.0 - c_1 - c_mu) * old
                + c_1 * (self.path_c[j].powi(2) + (1.0 - h) * c_c * (2.0 - c_c) * old)
                + c_mu * rank_mu;
            self.diag_c[j] = self.diag_c[j].max(1e-20);
        }
        self.sigma *= ((c_sigma / d_sigma) * (ps_norm / chi_n - 1.0)).exp();
        self.generation += 1;
    }
}

fn finite_or_max(x: f64) -> f64 {
    if x.is_finite() { x } else { f64::MAX }
}

#[cfg(test)]
mod tests {
    use super::SepCmaes;

    fn sphere(x: &[f64]) -> f64 {
        x.iter()
            .enumerate()
            .map(|(i, v)| (v - i as f64 * 0.1).powi(2))
            .sum()
    }

    #[test]
    fn minimises_a_shifted_sphere_in_20_dimensions() {
        let mut es = SepCmaes::new(vec![1.0; 20], 0.5, None, 7);
        let mut best = f64::INFINITY;
        for _ in 0..300 {
            let cands = es.ask();
            let costs: Vec<f64> = cands.iter().map(|c| sphere(&c.x)).collect();
            best = costs.iter().copied().fold(best, f64::min);
            es.tell(&cands, &costs);
        }
        assert!(best < 1e-8, "best {best}");
        assert!(sphere(es.mean()) < 1e-8);
    }

    #[test]
    fn minimises_an_ill_conditioned_separable_ellipsoid() {
        // f = Σ 10^(6 i/(n-1)) x_i²: the diagonal covariance must learn six decades of scale.
        let n = 10;
        let f = |x: &[f64]| -> f64 {
            x.iter()
                .enumerate()
                .map(|(i, v)| 10f64.powf(6.0 * i as f64 / (n - 1) as f64) * v * v)
                .sum()
        };
        let mut es = SepCmaes::new(vec![1.0; n], 1.0, None, 1);
        for _ in 0..1500 {
            let cands = es.ask();
            let costs: Vec<f64> = cands.iter().map(|c| f(&c.x)).collect();
            es.tell(&cands, &costs);
        }
        assert!(f(es.mean()) < 1e-10, "f(mean) = {}", f(es.mean()));
    }

    #[test]
    fn same_seed_same_samples_and_state_round_trips() {
        let mut a = SepCmaes::new(vec![0.0; 5], 1.0, None, 3);
        let mut b = SepCmaes::new(vec![0.0; 5], 1.0, None, 3);
        let (ca, cb) = (a.ask(), b.ask());
        assert_eq!(ca, cb);
        let costs: Vec<f64> = ca.iter().map(|c| sphere(&c.x)).collect();
        a.tell(&ca, &costs);
        let json = serde_json::to_string(&a).unwrap();
        let mut c: SepCmaes = serde_json::from_str(&json).unwrap();
        assert_eq!(a.ask(), c.ask());
    }

    #[test]
    fn non_finite_costs_rank_last() {
        let mut es = SepCmaes::new(vec![0.0; 3], 1.0, Some(6), 5);
        let cands = es.ask();
        let mut costs: Vec<f64> = cands.iter().map(|c| sphere(&c.x)).collect();
        costs[0] = f64::NAN;
        costs[1] = f64::INFINITY;
        es.tell(&cands, &costs);
        assert!(es.mean().iter().all(|m| m.is_finite()));
        assert!(es.sigma().is_finite() && es.sigma() > 0.0);
    }
}
