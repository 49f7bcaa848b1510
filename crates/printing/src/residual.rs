//! The residual printing task (design note on learning, §6.3): the policy does not command the
//! nozzle's velocity; it moves the reference point of a base controller. Its action, held for a
//! decision period of several control steps over the 100 Hz servo, is
//! - the rate of a normal offset n of the reference point (bounded by ± `normal_rate_lags`·v0;
//!   n is integrated and clamped to ± `normal_limit_lags`·lag), and
//! - a correction of the carrot's progress rate (its speed along the target is (1 + c)·v0,
//!   c ∈ ± `progress_limit`),
//! - with the vz degree of freedom, the vertical velocity (± 0.2 × the speed bound).
//!
//! The base is a [`Plan`] on the `follow-tangent` reference (empty: follow-tangent itself; or
//! the refine plan). A zero action is the base exactly: the tracker's plan time is then the step
//! count and n stays 0, so [`track_step`] gives the base's goals bit for bit. With a dead band
//! ([`ResidualConfig::deadband`]) every action smaller than that fraction of its bound is such
//! a zero action.
//!
//! Observation (`contact`): in the frame of the deposited trace's tangent at the contact point,
//! lengths divided by the lag: 8 target points ahead of the printed arc length S, the nozzle's
//! offset from the contact, the target's and the laid curvature, the contact's along/across error
//! from target(S), S over the target length, the progress error against the carrot, n, the last
//! action (and the height change with vz), and the nozzle height over 5 cm. With `paper` or `rich` the printing environment's
//! own observation is used instead.
//!
//! Reward per decision: the paper's arc-length term plus `contouring_weight` × the mean
//! closest-point distance of the new deposit to the target near S times the new arc length (both
//! m²). In training, a contact further than `off_track_lags`·lag from the target ends the
//! episode (terminal) with the penalty −(remaining length)·that distance.
//!
//! Training episodes are windows: every `full_print_every`-th one is a whole print from the
//! snapshot, the others start from a state of the base roll-out (saved every
//! `snapshot_every_s`) chosen by a seeded hash of the episode index, and last `window_s`.
//! Evaluation is always the whole print from the snapshot.

use crate::PrintingError;
use crate::env::EpisodeEnd;
use crate::env::{Environment, Step};
use crate::reference::{Plan, Residual, TangentReference, Tracker, extended_point, track_step};
use crate::task::{Dof, EpisodeState, Observation, PrintingEnv};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The contact observation's layout version: a policy trained on another layout cannot read
/// this one (pretrained weights record it and loading checks it). 2: the height was appended.
pub const CONTACT_OBSERVATION_LAYOUT: u32 = 2;

/// The unit of the observation's height term, m.
const HEIGHT_SCALE_M: f64 = 0.05;

/// Settings of the residual task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ResidualConfig {
    /// Control steps per decision.
    pub decision_steps: usize,
    /// Length of a training window, s.
    pub window_s: f64,
    /// Spacing of the base roll-out's saved states, s.
    pub snapshot_every_s: f64,
    /// Every this many training episodes, a whole print (1 = always).
    pub full_print_every: usize,
    /// |n| ≤ this × the lag length.
    pub normal_limit_lags: f64,
    /// |dn/dt| ≤ this × v0.
    pub normal_rate_lags: f64,
    /// |c| ≤ this.
    pub progress_limit: f64,
    /// Weight of the contouring term.
    pub contouring_weight: f64,
    /// Weight of the curvature term: 10 mm × |laid − target curvature| × lag × the new arc
    /// length (m², like the others) per decision; 0 in a job (its kept policy is chosen by the
    /// composite score, which scores curvature itself), on in pretraining, where one network
    /// must learn not to wiggle on every curve.
    pub curvature_weight: f64,
    /// Off-track distance as a multiple of the lag length.
    pub off_track_lags: f64,
    /// Dead band of the residual, as a fraction of each action's bound, in [0, 1): an action
    /// smaller than this does nothing, and a larger one is shrunk by it, so that the bound is
    /// still reached. A policy's mean is never exactly zero and the normal offset integrates
    /// the normal rate, so without a dead band a writer drifts off a straight line and waves
    /// along the straights of a corner; inside it the residual is exactly zero. 0 in a job
    /// trained from scratch; a job that starts from the pretrained writer takes the writer's
    /// (chosen on its validation curves).
    pub deadband: f64,
    /// Smoothing of the residual across decisions, in [0, 1): each decision's residual is this
    /// fraction of the last one plus the rest of the new action (through the dead band), an
    /// exponential filter that slows the writer's corrections. On some targets the slower
    /// writer registers the trace better, on others the quicker one does (BENCHMARKS.md
    /// "Smoothing"), so a job's zero-shot print tries several. The observation's last action
    /// is the filtered one, the filter's state. 0 (none) in training;
    /// a job that starts from the pretrained writer may choose another for its zero-shot print.
    pub smoothing: f64,
    /// Share of the lag that the base reference turns with the target's tangent, in [0, 1]
    /// (`TangentReference::with_lag_turn`): 1 is follow-tangent, the base the writer was
    /// trained on; 0 is follow-lagged. Where the thread lags far behind the nozzle, a share
    /// between lays many curves better than either, so a job chooses it on its target from
    /// follow-tangent's and three blends' prints, for its zero-shot print and as the base its
    /// own learners correct. Missing from settings written before it existed: 1.
    pub lag_turn: f64,
    /// Whether the base reference keeps the steady lag, without the snapshot's lateral part
    /// (`TangentReference::with_steady_lag`). False in training (the shipped writers were
    /// trained on the snapshot's lag) and by default; a job's zero-shot print tries both on the
    /// own base of a writer on follow-tangent. Missing from settings written before it existed: false.
    pub steady_lag: bool,
    /// Target points in the observation.
    pub lookahead_points: usize,
    /// Their spacing, m.
    pub lookahead_spacing_m: f64,
}

impl Default for ResidualConfig {
    fn default() -> Self {
        ResidualConfig {
            decision_steps: 5,
            window_s: 2.0,
            snapshot_every_s: 0.5,
            full_print_every: 5,
            normal_limit_lags: 0.4,
            normal_rate_lags: 1.0,
            progress_limit: 0.5,
            contouring_weight: 1.0,
            curvature_weight: 0.0,
            off_track_lags: 0.6,
            deadband: 0.0,
            smoothing: 0.0,
            lag_turn: 1.0,
            steady_lag: false,
            lookahead_points: 8,
            lookahead_spacing_m: 2e-3,
        }
    }
}

impl ResidualConfig {
    /// Check every range; the error names the field (prefixed `residual.`).
    pub fn validate(&self) -> Result<(), PrintingError> {
        if self.decision_steps == 0 {
            return Err(PrintingError::config(
                "residual.decision_steps",
                "must be >= 1",
            ));
        }
        if self.full_print_every == 0 {
            return Err(PrintingError::config(
                "residual.full_print_every",
                "must be >= 1",
            ));
        }
        for (field, v) in [
            ("residual.window_s", self.window_s),
            ("residual.snapshot_every_s", self.snapshot_every_s),
            ("residual.normal_limit_lags", self.normal_limit_lags),
            ("residual.normal_rate_lags", self.normal_rate_lags),
            ("residual.progress_limit", self.progress_limit),
            ("residual.off_track_lags", self.off_track_lags),
            ("residual.lookahead_spacing_m", self.lookahead_spacing_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(PrintingError::config(
                    field,
                    format!("must be finite and > 0, got {v}"),
                ));
            }
        }
        if self.progress_limit >= 1.0 {
            return Err(PrintingError::config(
                "residual.progress_limit",
                "must be < 1 (the carrot may not run backwards)",
            ));
        }
        if !(self.deadband.is_finite() && (0.0..1.0).contains(&self.deadband)) {
            return Err(PrintingError::config(
                "residual.deadband",
                format!(
                    "must be in [0, 1) (a fraction of each bound), got {}",
                    self.deadband
                ),
            ));
        }
        if !(self.smoothing.is_finite() && (0.0..1.0).contains(&self.smoothing)) {
            return Err(PrintingError::config(
                "residual.smoothing",
                format!(
                    "must be in [0, 1) (the last residual's share), got {}",
                    self.smoothing
                ),
            ));
        }
        if !(self.lag_turn.is_finite() && (0.0..=1.0).contains(&self.lag_turn)) {
            return Err(PrintingError::config(
                "residual.lag_turn",
                format!(
                    "must be in [0, 1] (the share of the lag turned with the tangent), got {}",
                    self.lag_turn
                ),
            ));
        }
        for (field, v) in [
            ("residual.contouring_weight", self.contouring_weight),
            ("residual.curvature_weight", self.curvature_weight),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(PrintingError::config(field, "must be finite and >= 0"));
            }
        }
        Ok(())
    }

    /// Whether a policy trained with `other` acts the same way here: the same decision period,
    /// bounds and observation (the reward weights, windows and off-track limit only shape
    /// training; the dead band and the smoothing only filter its actions, and the share of the
    /// lag turned only moves its base, and a job that starts from the writer chooses its own).
    pub fn acts_like(&self, other: &ResidualConfig) -> bool {
        self.decision_steps == other.decision_steps
            && self.normal_limit_lags == other.normal_limit_lags
            && self.normal_rate_lags == other.normal_rate_lags
            && self.progress_limit == other.progress_limit
            && self.lookahead_points == other.lookahead_points
            && self.lookahead_spacing_m == other.lookahead_spacing_m
    }
}

#[derive(Debug, Clone)]
struct StartState {
    env: EpisodeState,
    tracker: Tracker,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    Evaluate,
    Train { episode: u64 },
}

/// The residual environment over a [`PrintingEnv`] (a clone is an independent copy).
#[derive(Clone)]
pub struct ResidualEnv {
    env: PrintingEnv,
    cfg: ResidualConfig,
    reference: TangentReference,
    plan: Plan,
    seed: u64,
    starts: Vec<StartState>,
    mode: Mode,
    tracker: Tracker,
    window_end_step: Option<usize>,
    last_action: Vec<f64>,
}

impl ResidualEnv {
    /// Wrap `env` with the base `plan`; records the base roll-out's states for the windows.
    pub fn new(
        env: PrintingEnv,
        cfg: ResidualConfig,
        plan: Plan,
        seed: u64,
    ) -> Result<Self, PrintingError> {
        cfg.validate()?;
        if !(env.config().dof.contains(&Dof::Vx) && env.config().dof.contains(&Dof::Vy)) {
            return Err(PrintingError::config(
                "env.dof",
                "the residual action moves the reference in the plane: it needs vx and vy",
            ));
        }
        let reference = TangentReference::new(&env)
            .with_lag_turn(cfg.lag_turn)
            .with_steady_lag(cfg.steady_lag);
        let n_act = 2 + usize::from(env.config().dof.contains(&Dof::Vz));
        let mut this = ResidualEnv {
            env,
            cfg,
            reference,
            plan: Plan::default(),
            seed,
            starts: Vec::new(),
            mode: Mode::Evaluate,
            tracker: Tracker::default(),
            window_end_step: None,
            last_action: vec![0.0; n_act],
        };
        this.set_plan(plan);
        Ok(this)
    }

    /// Change the base plan (the windows' start states are recorded anew).
    pub fn set_plan(&mut self, plan: Plan) {
        self.plan = plan;
        let recording = self.env.recording().is_some();
        self.env.set_recording(false);
        self.env
            .reset()
            .expect("reset from the snapshot cannot fail");
        let mut tracker = Tracker::default();
        let every = (self.cfg.snapshot_every_s / self.env.config().control_period_s)
            .round()
            .max(1.0) as usize;
        self.starts.clear();
        loop {
            if self.env.steps() > 0 && self.env.steps().is_multiple_of(every) {
                self.starts.push(StartState {
                    env: self.env.episode_state(),
                    tracker,
                });
            }
            let step = track_step(
                &mut self.env,
                &self.reference,
                &self.plan,
                &mut tracker,
                Residual::default(),
                0.0,
            );
            if step.end.is_some() {
                break;
            }
        }
        self.env.set_recording(recording);
    }

    /// The base plan.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// The reference the plan is on.
    pub fn reference(&self) -> &TangentReference {
        &self.reference
    }

    /// The wrapped printing environment.
    pub fn inner(&self) -> &PrintingEnv {
        &self.env
    }

    /// The wrapped printing environment, mutable (recording, baselines).
    pub fn inner_mut(&mut self) -> &mut PrintingEnv {
        &mut self.env
    }

    /// The next reset starts training episode `episode` (a window or a whole print).
    pub fn begin_training_episode(&mut self, episode: u64) {
        self.mode = Mode::Train { episode };
    }

    /// The next reset starts a whole print (evaluation).
    pub fn begin_evaluation(&mut self) {
        self.mode = Mode::Evaluate;
    }

    /// Where the last action sits in the observation (the contact observation only): a policy
    /// cloned from demonstrations must not read it, or it learns to repeat its last action
    /// (the demonstrations' actions are smooth in time) instead of reading the target.
    pub fn last_action_entries(&self) -> Option<std::ops::Range<usize>> {
        // the last action comes just before the height change (vz) and the height
        (self.env.config().observation == Observation::Contact).then(|| {
            let end = self.obs_dim() - 1 - usize::from(self.has_vz());
            end - self.last_action.len()..end
        })
    }

    /// The residual the last step applied (after the dead band and the smoothing), one value
    /// per action; zeros after a reset.
    pub fn last_residual(&self) -> &[f64] {
        &self.last_action
    }

    /// The residual task's settings.
    pub fn config(&self) -> &ResidualConfig {
        &self.cfg
    }

    /// Act through another dead band from the next step on ([`ResidualConfig::deadband`]).
    pub fn set_deadband(&mut self, deadband: f64) -> Result<(), PrintingError> {
        self.replace_config(ResidualConfig {
            deadband,
            ..self.cfg.clone()
        })
    }

    /// Filter the residual with another smoothing from the next step on
    /// ([`ResidualConfig::smoothing`]).
    pub fn set_smoothing(&mut self, smoothing: f64) -> Result<(), PrintingError> {
        self.replace_config(ResidualConfig {
            smoothing,
            ..self.cfg.clone()
        })
    }

    /// Act on a base reference that turns the share `lag_turn` of the lag with the tangent
    /// ([`ResidualConfig::lag_turn`]); the base roll-out's start states are recorded anew.
    pub fn set_lag_turn(&mut self, lag_turn: f64) -> Result<(), PrintingError> {
        if lag_turn == self.cfg.lag_turn {
            return Ok(());
        }
        self.replace_config(ResidualConfig {
            lag_turn,
            ..self.cfg.clone()
        })?;
        self.reference = self.reference.clone().with_lag_turn(lag_turn);
        self.set_plan(self.plan.clone());
        Ok(())
    }

    /// Act on a base reference on the steady lag where `steady` holds
    /// ([`ResidualConfig::steady_lag`]); the base roll-out's start states are recorded anew.
    pub fn set_steady_lag(&mut self, steady: bool) -> Result<(), PrintingError> {
        if steady == self.cfg.steady_lag {
            return Ok(());
        }
        self.replace_config(ResidualConfig {
            steady_lag: steady,
            ..self.cfg.clone()
        })?;
        self.reference = self.reference.clone().with_steady_lag(steady);
        self.set_plan(self.plan.clone());
        Ok(())
    }

    /// Take `cfg` if it is valid; otherwise keep the current settings.
    fn replace_config(&mut self, cfg: ResidualConfig) -> Result<(), PrintingError> {
        cfg.validate()?;
        self.cfg = cfg;
        Ok(())
    }

    /// The reflection of this task across the trace's tangent, for the contact observation
    /// (`None` for the others, which are in the plate's frame). The physics has no handedness,
    /// so a target's mirror image is printed by the mirror image of a print of it.
    pub fn contact_mirror(&self) -> Option<ContactMirror> {
        (self.env.config().observation == Observation::Contact).then_some(ContactMirror {
            lookahead_points: self.cfg.lookahead_points,
        })
    }

    /// The residual's state: plan time and normal offset.
    pub fn tracker(&self) -> Tracker {
        self.tracker
    }

    /// Saved start states of the base roll-out.
    pub fn start_count(&self) -> usize {
        self.starts.len()
    }

    fn lag(&self) -> f64 {
        self.reference.lag_length_m().max(1e-4)
    }

    /// The bound on |n|, m.
    pub fn normal_limit_m(&self) -> f64 {
        self.cfg.normal_limit_lags * self.lag()
    }

    fn has_vz(&self) -> bool {
        self.env.config().dof.contains(&Dof::Vz)
    }

    fn contact(&self) -> [f64; 2] {
        self.env
            .simulation()
            .contact()
            .map(|c| [c.x_m, c.y_m])
            .unwrap_or_else(|| *self.env.printed().last().expect("printed has its start"))
    }

    /// Direction of the printed curve over its last `arc_m` (ending at point `end` of printed).
    fn trace_direction(&self, end: usize, arc_m: f64) -> Option<[f64; 2]> {
        let pts = self.env.printed();
        let last = pts[end];
        let mut walked = 0.0;
        let mut k = end;
        while k > 0 && walked < arc_m {
            walked += (pts[k][0] - pts[k - 1][0]).hypot(pts[k][1] - pts[k - 1][1]);
            k -= 1;
        }
        let d = [last[0] - pts[k][0], last[1] - pts[k][1]];
        let n = d[0].hypot(d[1]);
        (n > 1e-9).then(|| [d[0] / n, d[1] / n])
    }

    /// The target's curvature at arc length `s`: the turning of its tangent over ±1 mm.
    fn target_curvature(&self, s: f64) -> f64 {
        let target = self.reference.target();
        let (ta, tb) = (
            target.tangent_at_m((s - 1e-3).max(0.0)),
            target.tangent_at_m((s + 1e-3).min(target.length_m())),
        );
        (ta[0] * tb[1] - ta[1] * tb[0]).atan2(ta[0] * tb[0] + ta[1] * tb[1]) / 2e-3
    }

    fn laid_curvature(&self) -> f64 {
        let pts = self.env.printed();
        let half = 1.5e-3;
        let end = pts.len() - 1;
        let Some(recent) = self.trace_direction(end, half) else {
            return 0.0;
        };
        // the point `half` back along the trace
        let mut walked = 0.0;
        let mut k = end;
        while k > 0 && walked < half {
            walked += (pts[k][0] - pts[k - 1][0]).hypot(pts[k][1] - pts[k - 1][1]);
            k -= 1;
        }
        let Some(before) = self.trace_direction(k, half) else {
            return 0.0;
        };
        let cross = before[0] * recent[1] - before[1] * recent[0];
        let dot = before[0] * recent[0] + before[1] * recent[1];
        cross.atan2(dot) / (2.0 * half)
    }

    fn contact_observation(&self) -> Vec<f64> {
        let lag = self.lag();
        let c = self.contact();
        let t = self
            .trace_direction(self.env.printed().len() - 1, 3e-3)
            .unwrap_or_else(|| self.reference.target().tangent_at_m(0.0));
        let frame = |v: [f64; 2]| {
            [
                (v[0] * t[0] + v[1] * t[1]) / lag,
                (-v[0] * t[1] + v[1] * t[0]) / lag,
            ]
        };
        let target = self.reference.target();
        let s = self.env.printed_length_m();
        let mut obs = Vec::with_capacity(32);
        for k in 1..=self.cfg.lookahead_points {
            let p = extended_point(target, s + k as f64 * self.cfg.lookahead_spacing_m);
            obs.extend(frame([p[0] - c[0], p[1] - c[1]]));
        }
        let nozzle = self.env.simulation().nozzle();
        obs.extend(frame([nozzle.x_m - c[0], nozzle.y_m - c[1]]));
        obs.push(self.target_curvature(s) * lag);
        obs.push(self.laid_curvature() * lag);
        let ts = target.tangent_at_m(s.min(target.length_m()));
        let p = extended_point(target, s);
        let e = [c[0] - p[0], c[1] - p[1]];
        obs.push((e[0] * ts[0] + e[1] * ts[1]) / lag);
        obs.push((-e[0] * ts[1] + e[1] * ts[0]) / lag);
        obs.push(s / self.env.target_length_m());
        obs.push((s - self.reference.carrot_arc_m(self.tracker.tau)) / lag);
        obs.push(self.tracker.normal_offset_m / lag);
        let bounds = self.bounds();
        for (a, (_, hi)) in self.last_action.iter().zip(&bounds) {
            obs.push(a / hi);
        }
        if self.has_vz() {
            obs.push((nozzle.z_m - self.env.config().height_m) / lag);
        }
        // The height sets the thread's scales: a policy trained over several heights needs it.
        obs.push(self.env.config().height_m / HEIGHT_SCALE_M);
        obs
    }

    fn observation(&self) -> Vec<f64> {
        match self.env.config().observation {
            Observation::Contact => self.contact_observation(),
            Observation::Paper | Observation::Rich => {
                let mut obs = self.env.observation();
                obs.push(self.tracker.normal_offset_m / self.lag());
                obs
            }
        }
    }

    fn bounds(&self) -> Vec<(f64, f64)> {
        let v0 = self.reference.speed_m_s();
        let mut b = vec![
            (
                -self.cfg.normal_rate_lags * v0,
                self.cfg.normal_rate_lags * v0,
            ),
            (-self.cfg.progress_limit, self.cfg.progress_limit),
        ];
        if self.has_vz() {
            let cap = 0.2 * self.env.config().max_speed_m_s;
            b.push((-cap, cap));
        }
        b
    }

    /// Mean closest distance of `points` to the target within [s0, s1] of its arc.
    fn mean_distance_to_target(&self, points: &[[f64; 2]], s0: f64, s1: f64) -> f64 {
        if points.is_empty() {
            return 0.0;
        }
        let target = self.reference.target();
        let (s0, s1) = (s0.max(0.0), s1.min(target.length_m()).max(s0.max(0.0)));
        let n = (((s1 - s0) / 5e-4).ceil() as usize).clamp(1, 400);
        let samples: Vec<[f64; 2]> = (0..=n)
            .map(|i| target.point_at_m(s0 + (s1 - s0) * i as f64 / n as f64))
            .collect();
        let total: f64 = points
            .iter()
            .map(|p| {
                samples
                    .windows(2)
                    .map(|w| point_segment_distance(*p, w[0], w[1]))
                    .fold(f64::INFINITY, f64::min)
                    .min(dist(*p, samples[0]))
            })
            .sum();
        total / points.len() as f64
    }
}

/// The reflection of the contact observation and of the residual's action across the
/// deposited trace's tangent ([`ResidualEnv::contact_mirror`]): every lateral length, signed
/// curvature and normal offset changes sign, everything along the tangent (and the height)
/// stays. A policy acting on a mirrored observation and mirrored back acts as it would on the
/// mirror image of the task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ContactMirror {
    lookahead_points: usize,
}

impl ContactMirror {
    /// Reflect one contact observation in place (its layout: the module's doc).
    pub fn observation(&self, obs: &mut [f64]) {
        let points = self.lookahead_points + 1; // the target's points ahead, then the nozzle
        for k in 0..points {
            obs[2 * k + 1] = -obs[2 * k + 1];
        }
        let rest = 2 * points;
        // target and laid curvature, along error (kept), across error, S/L and progress error
        // (kept), n, then the last action's normal rate (its progress and vz are kept)
        for i in [rest, rest + 1, rest + 3, rest + 6, rest + 7] {
            obs[i] = -obs[i];
        }
    }

    /// Reflect one action in place: the normal offset's rate changes sign.
    pub fn action(&self, action: &mut [f64]) {
        action[0] = -action[0];
    }
}

/// `action` through a dead band of `deadband` × its bound on its side of 0 (see
/// [`ResidualConfig::deadband`]): 0 inside, shrunk linearly outside, the bound kept.
pub fn apply_deadband(action: f64, (lo, hi): (f64, f64), deadband: f64) -> f64 {
    let bound = if action >= 0.0 { hi } else { -lo };
    if deadband <= 0.0 || bound <= 0.0 {
        return action;
    }
    let u = action.abs() / bound;
    action.signum() * bound * ((u - deadband).max(0.0) / (1.0 - deadband))
}

/// The new residual that the smoothing filter ([`ResidualConfig::smoothing`]) turns into
/// `effective` after `last`, clamped to `(lo, hi)`.
pub fn undo_smoothing(effective: f64, last: f64, (lo, hi): (f64, f64), smoothing: f64) -> f64 {
    if smoothing <= 0.0 {
        return effective;
    }
    ((effective - smoothing * last) / (1.0 - smoothing)).clamp(lo, hi)
}

/// The action that [`apply_deadband`] turns into `effective` (the smallest one; 0 for 0).
pub fn undo_deadband(effective: f64, (lo, hi): (f64, f64), deadband: f64) -> f64 {
    let bound = if effective >= 0.0 { hi } else { -lo };
    if deadband <= 0.0 || bound <= 0.0 || effective == 0.0 {
        return effective;
    }
    let u = (effective.abs() / bound).min(1.0);
    effective.signum() * bound * (deadband + u * (1.0 - deadband))
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn point_segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let ab = [b[0] - a[0], b[1] - a[1]];
    let len2 = ab[0] * ab[0] + ab[1] * ab[1];
    let f = if len2 > 0.0 {
        (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    dist(p, [a[0] + f * ab[0], a[1] + f * ab[1]])
}

impl Environment for ResidualEnv {
    fn obs_dim(&self) -> usize {
        match self.env.config().observation {
            Observation::Contact => {
                2 * self.cfg.lookahead_points
                    + 2
                    + 2
                    + 2
                    + 3
                    + self.last_action.len()
                    + usize::from(self.has_vz())
                    + 1
            }
            Observation::Paper | Observation::Rich => self.env.observation_dim() + 1,
        }
    }

    fn action_bounds(&self) -> Vec<(f64, f64)> {
        self.bounds()
    }

    fn reset(&mut self) -> Result<Vec<f64>, PrintingError> {
        self.tracker = Tracker::default();
        self.window_end_step = None;
        self.last_action = vec![0.0; self.last_action.len()];
        match self.mode {
            Mode::Evaluate => {
                self.env.reset()?;
            }
            Mode::Train { episode } => {
                let full = episode.is_multiple_of(self.cfg.full_print_every as u64)
                    || self.starts.is_empty();
                if full {
                    self.env.reset()?;
                } else {
                    let mut rng = ChaCha8Rng::seed_from_u64(
                        self.seed ^ episode.wrapping_mul(0x9e37_79b9_7f4a_7c15),
                    );
                    let start = &self.starts[rng.random_range(0..self.starts.len())];
                    self.env.restore(&start.env);
                    self.tracker = start.tracker;
                    let window_steps = (self.cfg.window_s / self.env.config().control_period_s)
                        .round()
                        .max(1.0) as usize;
                    self.window_end_step = Some(self.env.steps() + window_steps);
                }
            }
        }
        Ok(self.observation())
    }

    fn step(&mut self, action: &[f64]) -> Result<Step, PrintingError> {
        let bounds = self.bounds();
        if action.len() != bounds.len() {
            return Err(PrintingError::config(
                "env.action",
                format!(
                    "{} values for {} residual actions",
                    action.len(),
                    bounds.len()
                ),
            ));
        }
        let keep = self.cfg.smoothing;
        let a: Vec<f64> = action
            .iter()
            .zip(&bounds)
            .zip(&self.last_action)
            .map(|((a, (lo, hi)), last)| {
                let new = apply_deadband(a.clamp(*lo, *hi), (*lo, *hi), self.cfg.deadband);
                if keep > 0.0 {
                    keep * last + (1.0 - keep) * new
                } else {
                    new
                }
            })
            .collect();
        let residual = Residual {
            normal_rate_m_s: a[0],
            progress: a[1],
            vz_m_s: a.get(2).copied().unwrap_or(0.0),
        };
        self.last_action = a;
        let s_before = self.env.printed_length_m();
        let printed_before = self.env.printed().len();
        let mut reward = 0.0;
        let mut end = None;
        let limit = self.normal_limit_m();
        for _ in 0..self.cfg.decision_steps {
            let step = track_step(
                &mut self.env,
                &self.reference,
                &self.plan,
                &mut self.tracker,
                residual,
                limit,
            );
            reward += step.reward;
            if step.end.is_some() {
                end = step.end;
                break;
            }
        }
        let s_after = self.env.printed_length_m();
        if self.cfg.contouring_weight > 0.0 && s_after > s_before {
            let window = 5e-3;
            let new_points = &self.env.printed()[printed_before..];
            let d = self.mean_distance_to_target(new_points, s_before - window, s_after + window);
            reward -= self.cfg.contouring_weight * d * (s_after - s_before);
        }
        if self.cfg.curvature_weight > 0.0 && s_after > s_before {
            let kappa_target =
                self.target_curvature(s_after.min(self.reference.target().length_m()));
            // |Δκ|·lag is clipped: a corner's spike must not drown the rest of the print
            let mismatch = ((self.laid_curvature() - kappa_target).abs() * self.lag()).min(2.0);
            reward -= self.cfg.curvature_weight * 0.01 * mismatch * (s_after - s_before);
        }
        // Off-track ends training episodes only: an evaluation prints the whole target, so
        // that it is scored on the same footing as every other controller.
        if end != Some(EpisodeEnd::Terminal) && matches!(self.mode, Mode::Train { .. }) {
            let off_track = self.cfg.off_track_lags * self.lag();
            let c = self.contact();
            let s = s_after;
            let d = self.mean_distance_to_target(&[c], s - 5e-3, s + 5e-3);
            if d > off_track {
                reward -= (self.env.target_length_m() - s).max(0.0) * off_track;
                end = Some(EpisodeEnd::Terminal);
            }
        }
        if end.is_none()
            && let Some(last) = self.window_end_step
            && self.env.steps() >= last
        {
            end = Some(EpisodeEnd::Truncated);
        }
        Ok(Step {
            obs: self.observation(),
            reward,
            end,
        })
    }
}
