//! The episode replay memory of ReF-ER (Novati & Koumoutsakos 2019): whole episodes, uniform
//! sampling of transitions without duplicates inside a batch, FIFO eviction ("oldest", the
//! smarties default), and the per-step learner metadata (V, ρ, far flag, Q^ret, KL).

use rand::Rng;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// One complete episode with its learner metadata. Index t runs over states 0..=T.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// Insertion stamp (episodes stored so far), for FIFO eviction.
    pub id: u64,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub act_dim: usize,
    /// Raw observations s_0..s_T, flattened (T + 1) × obs_dim.
    pub states: Vec<f64>,
    /// Pre-tanh actions u_0..u_{T−1}, flattened T × act_dim.
    pub actions: Vec<f64>,
    /// Behaviour means m_μ (pre-tanh), T × act_dim.
    pub mu_mean: Vec<f64>,
    /// Behaviour standard deviations σ_μ, T × act_dim.
    pub mu_std: Vec<f64>,
    /// Raw (unscaled) rewards; `rewards[t]` arrives with s_t, `rewards[0] = 0`.
    pub rewards: Vec<f64>,
    /// True: s_T is terminal (V = 0); false: truncated (bootstrap).
    pub terminal: bool,
    /// Latest V estimates, length T + 1 (network units, i.e. of scaled rewards).
    pub values: Vec<f64>,
    /// Latest importance weights, length T + 1 (ρ_T = 0).
    pub rho: Vec<f64>,
    /// Retrace targets, length T + 1.
    pub qret: Vec<f64>,
    /// Far-policy flags, length T.
    pub far: Vec<bool>,
    /// Latest KL per step, length T.
    pub kl: Vec<f64>,
}

impl Episode {
    /// Number of transitions T.
    pub fn len(&self) -> usize {
        self.rewards.len() - 1
    }

    /// True when the episode has no transition.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Observation s_t.
    pub fn state(&self, t: usize) -> &[f64] {
        &self.states[t * self.obs_dim..(t + 1) * self.obs_dim]
    }

    /// Pre-tanh action u_t.
    pub fn action(&self, t: usize) -> &[f64] {
        &self.actions[t * self.act_dim..(t + 1) * self.act_dim]
    }

    /// Behaviour mean at t.
    pub fn mean(&self, t: usize) -> &[f64] {
        &self.mu_mean[t * self.act_dim..(t + 1) * self.act_dim]
    }

    /// Behaviour std at t.
    pub fn std(&self, t: usize) -> &[f64] {
        &self.mu_std[t * self.act_dim..(t + 1) * self.act_dim]
    }

    /// Number of far-policy steps.
    pub fn far_count(&self) -> usize {
        self.far.iter().filter(|f| **f).count()
    }

    /// Undiscounted sum of raw rewards.
    pub fn raw_return(&self) -> f64 {
        self.rewards.iter().sum()
    }
}

/// The replay memory.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ReplayBuffer {
    episodes: VecDeque<Episode>,
    stored_steps: usize,
    far_steps: usize,
    next_id: u64,
    /// `offsets[i]` = transitions stored before episode i (rebuilt when episodes change).
    #[serde(skip)]
    offsets: Vec<usize>,
}

impl ReplayBuffer {
    /// An empty buffer.
    pub fn new() -> Self {
        Self::default()
    }

    /// Transitions stored.
    pub fn stored_steps(&self) -> usize {
        self.stored_steps
    }

    /// Far-policy transitions stored (as last flagged).
    pub fn far_steps(&self) -> usize {
        self.far_steps
    }

    /// Fraction of stored transitions flagged far-policy.
    pub fn far_fraction(&self) -> f64 {
        if self.stored_steps == 0 {
            0.0
        } else {
            self.far_steps as f64 / self.stored_steps as f64
        }
    }

    /// Episodes stored.
    pub fn episodes(&self) -> &VecDeque<Episode> {
        &self.episodes
    }

    /// Mutable access to one episode (the caller keeps far counts right with [`Self::set_far`]).
    pub fn episode_mut(&mut self, index: usize) -> &mut Episode {
        &mut self.episodes[index]
    }

    /// Append a completed episode; its id is assigned here.
    pub fn push(&mut self, mut episode: Episode) {
        episode.id = self.next_id;
        self.next_id += 1;
        self.stored_steps += episode.len();
        self.far_steps += episode.far_count();
        self.episodes.push_back(episode);
        self.rebuild_offsets();
    }

    /// Set the far flag of (episode, t), keeping the counters right.
    pub fn set_far(&mut self, index: usize, t: usize, far: bool) {
        let ep = &mut self.episodes[index];
        if ep.far[t] != far {
            ep.far[t] = far;
            if far {
                self.far_steps += 1;
            } else {
                self.far_steps -= 1;
            }
        }
    }

    /// FIFO eviction: drop the oldest episodes while the rest still hold more than `max_steps`.
    /// Returns how many episodes were removed.
    pub fn evict(&mut self, max_steps: usize) -> usize {
        let mut removed = 0;
        while let Some(front) = self.episodes.front() {
            if self.stored_steps - front.len() > max_steps {
                self.stored_steps -= front.len();
                self.far_steps -= front.far_count();
                self.episodes.pop_front();
                removed += 1;
            } else {
                break;
            }
        }
        if removed > 0 {
            self.rebuild_offsets();
        }
        removed
    }

    /// Rebuild the sampling index (after deserialising).
    pub fn rebuild_offsets(&mut self) {
        self.offsets.clear();
        let mut acc = 0;
        for ep in &self.episodes {
            self.offsets.push(acc);
            acc += ep.len();
        }
    }

    /// Map a flat transition index to (episode index, t).
    fn locate(&self, flat: usize) -> (usize, usize) {
        let i = self.offsets.partition_point(|&o| o <= flat) - 1;
        (i, flat - self.offsets[i])
    }

    /// `count` distinct transitions drawn uniformly (draw, sort, dedup, redraw the missing ones,
    /// as smarties' `Sample_uniform`), returned sorted as (episode index, t).
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R, count: usize) -> Vec<(usize, usize)> {
        assert!(
            count <= self.stored_steps,
            "sample of {count} from {} transitions",
            self.stored_steps
        );
        let mut flat: Vec<usize> = Vec::with_capacity(count);
        while flat.len() < count {
            let missing = count - flat.len();
            for _ in 0..missing {
                flat.push(rng.random_range(0..self.stored_steps));
            }
            flat.sort_unstable();
            flat.dedup();
        }
        flat.into_iter().map(|f| self.locate(f)).collect()
    }
}

#[cfg(test)]
pub(crate) fn dummy_episode(len: usize, obs_dim: usize, act_dim: usize) -> Episode {
    Episode {
        id: 0,
        obs_dim,
        act_dim,
        states: vec![0.0; (len + 1) * obs_dim],
        actions: vec![0.0; len * act_dim],
        mu_mean: vec![0.0; len * act_dim],
        mu_std: vec![1.0; len * act_dim],
        rewards: vec![0.0; len + 1],
        terminal: false,
        values: vec![0.0; len + 1],
        rho: vec![1.0; len + 1],
        qret: vec![0.0; len + 1],
        far: vec![false; len],
        kl: vec![0.0; len],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn sampling_is_uniform_without_duplicates() {
        let mut buf = ReplayBuffer::new();
        for len in [3, 10, 1, 6] {
            buf.push(dummy_episode(len, 2, 1));
        }
        assert_eq!(buf.stored_steps(), 20);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let mut counts = vec![0usize; 20];
        for _ in 0..4000 {
            let batch = buf.sample(&mut rng, 8);
            assert_eq!(batch.len(), 8);
            let mut seen = batch.clone();
            seen.dedup();
            assert_eq!(seen.len(), 8, "duplicates in {batch:?}");
            for (e, t) in batch {
                assert!(t < buf.episodes()[e].len());
                counts[buf.offsets[e] + t] += 1;
            }
        }
        // every transition is drawn with probability 8/20: 1600 of 4000, ± 5σ (σ ≈ 31)
        for c in counts {
            assert!((c as f64 - 1600.0).abs() < 160.0, "{c}");
        }
        // the whole buffer: every transition exactly once
        let all = buf.sample(&mut rng, 20);
        assert_eq!(all.len(), 20);
    }

    #[test]
    fn fifo_eviction_keeps_at_least_max() {
        let mut buf = ReplayBuffer::new();
        for _ in 0..5 {
            buf.push(dummy_episode(10, 1, 1));
        }
        buf.set_far(0, 3, true);
        buf.set_far(4, 1, true);
        assert_eq!(buf.far_steps(), 2);
        let removed = buf.evict(25);
        assert_eq!(removed, 2);
        assert_eq!(buf.stored_steps(), 30);
        assert_eq!(buf.episodes().front().unwrap().id, 2, "oldest go first");
        assert_eq!(buf.far_steps(), 1);
        assert_eq!(buf.evict(30), 0);
    }
}
