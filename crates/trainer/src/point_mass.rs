//! A cheap continuous-control check for the learner: a point in the plane driven by a bounded
//! velocity toward the origin. Reward −|p| dt per step (the same "integrated distance" form as the
//! printing reward), fixed horizon (truncated, bootstrapped). Start positions are uniform in
//! [−1, 1]² from the environment's own seeded stream.

use crate::env::{Environment, Step};
use crate::learner::{EpisodeEnd, RngState};
use printing::PrintingError;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The point-mass reaching task.
pub struct PointMass {
    /// Position.
    pub position: [f64; 2],
    /// Time step.
    pub dt_s: f64,
    /// Steps per episode.
    pub horizon: usize,
    /// Speed bound per axis.
    pub max_speed: f64,
    steps: usize,
    rng: ChaCha8Rng,
    fixed_start: Option<[f64; 2]>,
}

impl PointMass {
    /// dt = 0.1, 40 steps, |v_i| ≤ 1, random starts from `seed`.
    pub fn new(seed: u64) -> Self {
        PointMass {
            position: [0.0; 2],
            dt_s: 0.1,
            horizon: 40,
            max_speed: 1.0,
            steps: 0,
            rng: ChaCha8Rng::seed_from_u64(seed),
            fixed_start: None,
        }
    }

    /// Start every episode at `start` (for evaluation on fixed cases).
    pub fn with_start(mut self, start: [f64; 2]) -> Self {
        self.fixed_start = Some(start);
        self
    }

    /// The start stream's position (for checkpoints).
    pub fn rng_state(&self) -> RngState {
        RngState::of(&self.rng)
    }

    /// Restore the start stream.
    pub fn set_rng_state(&mut self, state: &RngState) -> Result<(), PrintingError> {
        self.rng = state.restore()?;
        Ok(())
    }

    /// The return of `policy` (a map from position to velocity) from `start`, for references.
    pub fn rollout_return(&self, start: [f64; 2], policy: impl Fn([f64; 2]) -> [f64; 2]) -> f64 {
        let mut p = start;
        let mut total = 0.0;
        for _ in 0..self.horizon {
            let v = policy(p);
            for i in 0..2 {
                p[i] += v[i].clamp(-self.max_speed, self.max_speed) * self.dt_s;
            }
            total -= (p[0] * p[0] + p[1] * p[1]).sqrt() * self.dt_s;
        }
        total
    }

    /// The optimal return from `start`: each axis at full speed toward 0, never overshooting.
    pub fn optimal_return(&self, start: [f64; 2]) -> f64 {
        let (dt, vmax) = (self.dt_s, self.max_speed);
        self.rollout_return(start, |p| {
            let v = |x: f64| (-x / dt).clamp(-vmax, vmax);
            [v(p[0]), v(p[1])]
        })
    }
}

impl Environment for PointMass {
    fn obs_dim(&self) -> usize {
        2
    }

    fn action_bounds(&self) -> Vec<(f64, f64)> {
        vec![(-self.max_speed, self.max_speed); 2]
    }

    fn reset(&mut self) -> Result<Vec<f64>, PrintingError> {
        self.position = match self.fixed_start {
            Some(p) => p,
            None => [
                self.rng.random_range(-1.0..1.0),
                self.rng.random_range(-1.0..1.0),
            ],
        };
        self.steps = 0;
        Ok(self.position.to_vec())
    }

    fn step(&mut self, action: &[f64]) -> Result<Step, PrintingError> {
        for (p, a) in self.position.iter_mut().zip(action) {
            *p += a.clamp(-self.max_speed, self.max_speed) * self.dt_s;
        }
        self.steps += 1;
        let [x, y] = self.position;
        Ok(Step {
            obs: self.position.to_vec(),
            reward: -(x * x + y * y).sqrt() * self.dt_s,
            end: (self.steps >= self.horizon).then_some(EpisodeEnd::Truncated),
        })
    }
}
