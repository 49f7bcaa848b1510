//! State and reward normalisation (Novati & Koumoutsakos 2019): the network sees (s − mean)/std, and
//! rewards are scaled by 1/√E[r²] without centring (the S-ICML form; centring would change the
//! incentive when an invalid height ends an episode early).

use crate::buffer::ReplayBuffer;
use serde::{Deserialize, Serialize};

/// Running statistics; identity until first computed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normaliser {
    /// Per-dimension state mean.
    pub mean: Vec<f64>,
    /// Per-dimension state standard deviation (floored).
    pub std: Vec<f64>,
    /// Multiplier applied to raw rewards.
    pub reward_scale: f64,
}

/// Smallest std used for a state dimension (constant observations stay finite).
const MIN_STD: f64 = 1e-8;

impl Normaliser {
    /// Identity normalisation for `obs_dim` inputs.
    pub fn identity(obs_dim: usize) -> Self {
        Normaliser {
            mean: vec![0.0; obs_dim],
            std: vec![1.0; obs_dim],
            reward_scale: 1.0,
        }
    }

    /// The mean and standard deviation (floored) of every entry over `rows`, with
    /// `reward_scale`: the normalisation of observations gathered outside a replay buffer.
    pub fn fit(rows: &[&[f64]], reward_scale: f64) -> Self {
        let dim = rows.first().map_or(0, |r| r.len());
        let n = rows.len().max(1) as f64;
        let mut mean = vec![0.0; dim];
        for r in rows {
            for (m, v) in mean.iter_mut().zip(r.iter()) {
                *m += v / n;
            }
        }
        let mut var = vec![0.0; dim];
        for r in rows {
            for ((s, v), m) in var.iter_mut().zip(r.iter()).zip(&mean) {
                *s += (v - m) * (v - m) / n;
            }
        }
        Normaliser {
            mean,
            std: var.iter().map(|v| v.sqrt().max(MIN_STD)).collect(),
            reward_scale,
        }
    }

    /// Normalise one observation into `out` (as f32, the network's precision).
    pub fn apply(&self, state: &[f64], out: &mut Vec<f32>) {
        for ((s, m), sd) in state.iter().zip(&self.mean).zip(&self.std) {
            out.push(((s - m) / sd) as f32);
        }
    }

    /// Move the statistics toward those of the buffer with `rate` (1 = replace). Returns whether
    /// the reward scale changed (Q^ret must then be recomputed).
    pub fn update_from(&mut self, buffer: &ReplayBuffer, rate: f64) -> bool {
        let dim = self.mean.len();
        let mut count = 0usize;
        let mut sum = vec![0.0; dim];
        let mut sum_sq = vec![0.0; dim];
        let mut r_count = 0usize;
        let mut r_sq = 0.0;
        for ep in buffer.episodes() {
            for t in 0..=ep.len() {
                for (d, s) in ep.state(t).iter().enumerate() {
                    sum[d] += s;
                    sum_sq[d] += s * s;
                }
                count += 1;
            }
            for r in &ep.rewards[1..] {
                r_sq += r * r;
                r_count += 1;
            }
        }
        if count == 0 {
            return false;
        }
        for d in 0..dim {
            let mean = sum[d] / count as f64;
            let var = (sum_sq[d] / count as f64 - mean * mean).max(0.0);
            self.mean[d] += rate * (mean - self.mean[d]);
            self.std[d] += rate * (var.sqrt().max(MIN_STD) - self.std[d]);
            self.std[d] = self.std[d].max(MIN_STD);
        }
        let old = self.reward_scale;
        if r_count > 0 && r_sq > 0.0 {
            let scale = 1.0 / (r_sq / r_count as f64).sqrt();
            self.reward_scale += rate * (scale - self.reward_scale);
        }
        old != self.reward_scale
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::buffer::dummy_episode;

    #[test]
    fn statistics_of_the_buffer() {
        let mut ep = dummy_episode(3, 1, 1);
        ep.states = vec![1.0, 2.0, 3.0, 4.0];
        ep.rewards = vec![0.0, 2.0, -2.0, 2.0];
        let mut buf = ReplayBuffer::new();
        buf.push(ep);
        let mut n = Normaliser::identity(1);
        assert!(n.update_from(&buf, 1.0));
        assert!((n.mean[0] - 2.5).abs() < 1e-12);
        assert!((n.std[0] - 1.25f64.sqrt()).abs() < 1e-12);
        assert!((n.reward_scale - 0.5).abs() < 1e-12);
        let mut out = Vec::new();
        n.apply(&[2.5], &mut out);
        assert_eq!(out, vec![0.0]);
    }

    #[test]
    fn statistics_of_rows_with_the_floor_on_a_constant_entry() {
        let rows: [&[f64]; 4] = [&[1.0, 7.0], &[2.0, 7.0], &[3.0, 7.0], &[4.0, 7.0]];
        let n = Normaliser::fit(&rows, 0.5);
        assert!((n.mean[0] - 2.5).abs() < 1e-12 && (n.mean[1] - 7.0).abs() < 1e-12);
        assert!((n.std[0] - 1.25f64.sqrt()).abs() < 1e-12);
        assert_eq!(n.std[1], MIN_STD);
        assert_eq!(n.reward_scale, 0.5);
    }
}
