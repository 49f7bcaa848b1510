//! The `refine` peer (design note on learning, §3 and §6.2): a nozzle path optimised for one
//! fixed target over the deterministic simulator, with no network.
//!
//! 1. Iterative learning control on `follow-tangent`: after each roll-out the contact's error
//!    from the carrot, e_k = target(v0·t_k) − contact_k, low-pass filtered (a Gaussian "Q-filter"
//!    over `ilc_filter_m` of carrot arc) and shifted earlier by a phase lead of half the lag (the
//!    contact answers the nozzle about that much later), is added to the per-step offsets with a
//!    learning gain, each offset clamped. The first iteration is `follow-tangent` itself.
//! 2. Separable CMA-ES ([`crate::cmaes`]) over (tangential, normal) offsets at knots every
//!    `knot_spacing_m` of carrot arc, on top of the best ILC plan, from zero with σ₀ =
//!    `cma_sigma_m`; each generation's candidates are rolled out on `threads` threads.
//!
//! Every roll-out is scored with the composite shape score (`pattern`), and the best plan seen
//! is kept, so the result is never worse than `follow-tangent`. Each call of [`Refine::step`] is
//! one ILC iteration or one CMA-ES generation; the state is serialisable for checkpoints, and
//! the same seed gives the same plan whatever the thread count (every roll-out is deterministic).

use crate::PrintingError;
use crate::cmaes::SepCmaes;
use crate::reference::{Plan, TangentReference, run_plan};
use crate::task::PrintingEnv;
use serde::{Deserialize, Serialize};

/// Settings of the refine peer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RefineConfig {
    /// ILC iterations (the first is follow-tangent itself).
    pub ilc_iterations: usize,
    /// ILC learning gain.
    pub ilc_gain: f64,
    /// Phase lead as a fraction of the lag length.
    pub ilc_lead_fraction: f64,
    /// Standard deviation of the Q-filter along the carrot's arc, m.
    pub ilc_filter_m: f64,
    /// Bound on each per-step offset, m.
    pub ilc_clamp_m: f64,
    /// CMA-ES generations.
    pub cma_generations: usize,
    /// Knot spacing along the carrot's arc, m.
    pub knot_spacing_m: f64,
    /// Initial CMA-ES step size, m.
    pub cma_sigma_m: f64,
    /// Bound on each knot offset, m.
    pub knot_limit_m: f64,
    /// Roll-out threads (0 = the machine's available parallelism).
    pub threads: usize,
}

impl Default for RefineConfig {
    fn default() -> Self {
        RefineConfig {
            ilc_iterations: 20,
            ilc_gain: 0.3,
            ilc_lead_fraction: 0.5,
            ilc_filter_m: 1.5e-3,
            ilc_clamp_m: 6e-3,
            cma_generations: 40,
            knot_spacing_m: 4e-3,
            cma_sigma_m: 1e-3,
            knot_limit_m: 6e-3,
            threads: 0,
        }
    }
}

impl RefineConfig {
    /// Check every range; the error names the field (prefixed `refine.`).
    pub fn validate(&self) -> Result<(), PrintingError> {
        for (field, v) in [
            ("refine.ilc_gain", self.ilc_gain),
            ("refine.ilc_filter_m", self.ilc_filter_m),
            ("refine.ilc_clamp_m", self.ilc_clamp_m),
            ("refine.knot_spacing_m", self.knot_spacing_m),
            ("refine.cma_sigma_m", self.cma_sigma_m),
            ("refine.knot_limit_m", self.knot_limit_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(PrintingError::config(
                    field,
                    format!("must be finite and > 0, got {v}"),
                ));
            }
        }
        if !(self.ilc_lead_fraction.is_finite() && self.ilc_lead_fraction >= 0.0) {
            return Err(PrintingError::config(
                "refine.ilc_lead_fraction",
                "must be finite and >= 0",
            ));
        }
        Ok(())
    }

    /// Steps (ILC iterations + CMA-ES generations) of a full refine.
    pub fn total_steps(&self) -> usize {
        self.ilc_iterations + self.cma_generations
    }
}

/// Which part of refine a step was.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RefinePhase {
    /// Iterative learning control.
    Ilc,
    /// CMA-ES over knot offsets.
    CmaEs,
}

/// What one step gave.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefineStep {
    /// Which phase.
    pub phase: RefinePhase,
    /// Best composite score among this step's roll-outs, m.
    pub score_m: f64,
    /// Best composite score so far, m.
    pub best_score_m: f64,
    /// Environment return of this step's best roll-out (m², ≤ 0).
    pub episode_return: f64,
    /// Roll-outs so far.
    pub rollouts: u64,
}

/// The refine state between steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Refine {
    cfg: RefineConfig,
    seed: u64,
    /// The best plan seen.
    best_plan: Plan,
    #[serde(deserialize_with = "crate::null_as_inf")]
    best_score_m: f64,
    /// The ILC plan being iterated.
    ilc_plan: Plan,
    ilc_done: usize,
    cma: Option<SepCmaes>,
    cma_base: Option<Plan>,
    cma_done: usize,
    rollouts: u64,
}

impl Refine {
    /// A refine that has run nothing yet.
    pub fn new(cfg: RefineConfig, seed: u64) -> Self {
        Refine {
            cfg,
            seed,
            best_plan: Plan::default(),
            best_score_m: f64::INFINITY,
            ilc_plan: Plan::default(),
            ilc_done: 0,
            cma: None,
            cma_base: None,
            cma_done: 0,
            rollouts: 0,
        }
    }

    /// Whether every step has run.
    pub fn is_done(&self) -> bool {
        self.ilc_done >= self.cfg.ilc_iterations && self.cma_done >= self.cfg.cma_generations
    }

    /// Steps run so far.
    pub fn steps_done(&self) -> usize {
        self.ilc_done + self.cma_done
    }

    /// The best plan seen (empty = follow-tangent).
    pub fn best_plan(&self) -> &Plan {
        &self.best_plan
    }

    /// Its composite score, m (+∞ before the first roll-out).
    pub fn best_score_m(&self) -> f64 {
        self.best_score_m
    }

    /// Roll-outs so far.
    pub fn rollouts(&self) -> u64 {
        self.rollouts
    }

    fn offer(&mut self, plan: &Plan, score: f64) {
        if score < self.best_score_m {
            self.best_score_m = score;
            self.best_plan = plan.clone();
        }
    }

    /// Run the next ILC iteration or CMA-ES generation (`None` when done).
    pub fn step(
        &mut self,
        env: &mut PrintingEnv,
        reference: &TangentReference,
    ) -> Option<RefineStep> {
        if self.ilc_done < self.cfg.ilc_iterations {
            let plan = self.ilc_plan.clone();
            let run = run_plan(env, reference, &plan);
            let score = env.composite_score_m();
            self.rollouts += 1;
            self.offer(&plan, score);
            self.ilc_update(reference, &run.carrots_m, &run.contacts_m);
            self.ilc_done += 1;
            return Some(RefineStep {
                phase: RefinePhase::Ilc,
                score_m: score,
                best_score_m: self.best_score_m,
                episode_return: run.episode_return,
                rollouts: self.rollouts,
            });
        }
        if self.cma_done < self.cfg.cma_generations {
            if self.cma.is_none() {
                let knots = (reference.target().length_m() / self.cfg.knot_spacing_m)
                    .ceil()
                    .max(1.0) as usize;
                self.cma = Some(SepCmaes::new(
                    vec![0.0; 2 * knots],
                    self.cfg.cma_sigma_m,
                    None,
                    self.seed ^ 0x5eed_c3a5,
                ));
                self.cma_base = Some(self.best_plan.clone());
            }
            let cma = self.cma.as_mut().expect("set above");
            let candidates = cma.ask();
            let base = self.cma_base.clone().expect("set with the strategy");
            let plans: Vec<Plan> = candidates
                .iter()
                .map(|c| with_knots(&base, &c.x, &self.cfg))
                .collect();
            let scored = score_plans(env, reference, &plans, self.cfg.threads);
            self.rollouts += plans.len() as u64;
            let scores: Vec<f64> = scored.iter().map(|(s, _)| *s).collect();
            let cma = self.cma.as_mut().expect("set above");
            cma.tell(&candidates, &scores);
            let (mut gen_best, mut gen_return) = (f64::INFINITY, 0.0);
            for (plan, &(score, ret)) in plans.iter().zip(&scored) {
                if score < gen_best {
                    gen_best = score;
                    gen_return = ret;
                }
                self.offer(plan, score);
            }
            self.cma_done += 1;
            return Some(RefineStep {
                phase: RefinePhase::CmaEs,
                score_m: gen_best,
                best_score_m: self.best_score_m,
                episode_return: gen_return,
                rollouts: self.rollouts,
            });
        }
        None
    }

    fn ilc_update(
        &mut self,
        reference: &TangentReference,
        carrots: &[[f64; 2]],
        contacts: &[[f64; 2]],
    ) {
        let n = carrots.len().min(contacts.len());
        if n == 0 {
            return;
        }
        let step_arc = (reference.speed_m_s() * reference.dt_s()).max(1e-9);
        let sigma_steps = (self.cfg.ilc_filter_m / step_arc).max(0.5);
        let lead =
            (self.cfg.ilc_lead_fraction * reference.lag_length_m() / step_arc).round() as usize;
        // e[k] for plan time τ = k + 1 (contacts[k] is after step k + 1).
        let error: Vec<[f64; 2]> = (0..n)
            .map(|k| {
                [
                    carrots[k][0] - contacts[k][0],
                    carrots[k][1] - contacts[k][1],
                ]
            })
            .collect();
        let filtered = gaussian_filter(&error, sigma_steps);
        let offsets = &mut self.ilc_plan.step_offsets_m;
        if offsets.len() < n + 1 {
            let last = offsets.last().copied().unwrap_or([0.0, 0.0]);
            offsets.resize(n + 1, last);
        }
        let clamp = self.cfg.ilc_clamp_m;
        for (k, e) in filtered.iter().enumerate() {
            let tau = k + 1;
            if tau < lead {
                continue;
            }
            let o = &mut offsets[tau - lead];
            o[0] = (o[0] + self.cfg.ilc_gain * e[0]).clamp(-clamp, clamp);
            o[1] = (o[1] + self.cfg.ilc_gain * e[1]).clamp(-clamp, clamp);
        }
    }
}

/// `base` with knot offsets from a CMA-ES point (pairs of tangential, normal), each clamped.
fn with_knots(base: &Plan, x: &[f64], cfg: &RefineConfig) -> Plan {
    let limit = cfg.knot_limit_m;
    let mut plan = base.clone();
    plan.knot_spacing_m = cfg.knot_spacing_m;
    plan.knot_offsets_m = x
        .chunks(2)
        .map(|c| {
            [
                c[0].clamp(-limit, limit),
                c.get(1).copied().unwrap_or(0.0).clamp(-limit, limit),
            ]
        })
        .collect();
    plan
}

/// (composite score, return) of each plan's roll-out, on up to `threads` threads (0 = all
/// cores).
pub fn score_plans(
    env: &PrintingEnv,
    reference: &TangentReference,
    plans: &[Plan],
    threads: usize,
) -> Vec<(f64, f64)> {
    let threads = if threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        threads
    }
    .clamp(1, plans.len().max(1));
    let chunk = plans.len().div_ceil(threads).max(1);
    std::thread::scope(|scope| {
        let handles: Vec<_> = plans
            .chunks(chunk)
            .map(|part| {
                let mut local = env.clone();
                local.set_recording(false);
                scope.spawn(move || {
                    part.iter()
                        .map(|plan| {
                            let ret = run_plan(&mut local, reference, plan).episode_return;
                            (local.composite_score_m(), ret)
                        })
                        .collect::<Vec<(f64, f64)>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("a roll-out thread panicked"))
            .collect()
    })
}

/// Gaussian smoothing of a 2-D sequence with edge values held (σ in samples).
fn gaussian_filter(x: &[[f64; 2]], sigma: f64) -> Vec<[f64; 2]> {
    let radius = (3.0 * sigma).ceil() as i64;
    let kernel: Vec<f64> = (-radius..=radius)
        .map(|j| (-0.5 * (j as f64 / sigma).powi(2)).exp())
        .collect();
    let total: f64 = kernel.iter().sum();
    let n = x.len() as i64;
    (0..n)
        .map(|i| {
            let mut acc = [0.0, 0.0];
            for (j, w) in (-radius..=radius).zip(&kernel) {
                let k = (i + j).clamp(0, n - 1) as usize;
                acc[0] += w * x[k][0];
                acc[1] += w * x[k][1];
            }
            [acc[0] / total, acc[1] / total]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::gaussian_filter;

    #[test]
    fn the_q_filter_keeps_constants_and_damps_alternation() {
        let flat = vec![[1.0, -2.0]; 50];
        for v in gaussian_filter(&flat, 3.0) {
            assert!((v[0] - 1.0).abs() < 1e-12 && (v[1] + 2.0).abs() < 1e-12);
        }
        let zigzag: Vec<[f64; 2]> = (0..50)
            .map(|i| [if i % 2 == 0 { 1.0 } else { -1.0 }, 0.0])
            .collect();
        let out = gaussian_filter(&zigzag, 3.0);
        assert!(out[10..40].iter().all(|v| v[0].abs() < 1e-3));
    }
}
