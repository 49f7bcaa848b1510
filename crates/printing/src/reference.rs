//! Reference paths: where a controller wants the nozzle at each control step, and the servo that
//! takes it there.
//!
//! - [`TangentReference`] is `follow-tangent` (design note on learning, §6.1): a carrot runs along
//!   the target at the lead-in speed v0, s = v0·dt·τ (τ the plan time in control steps), and the
//!   nozzle goal is the carrot plus the nozzle-to-contact lag measured in the lead-in (the
//!   snapshot's, or optionally the steady lag [`steady_lag_m`] without its lateral part),
//!   rotated with the target's tangent (averaged over s ± lag/2). The contact point trails the
//!   nozzle by that lag, so it lands on the carrot; `follow-lagged` instead shifts the whole
//!   target ahead along its own arc, which cuts every corner by the lag.
//! - [`Plan`] adds offsets to that reference: per control step (what iterative learning control
//!   writes) and at knots along the carrot's arc, in the frame of the target's tangent (what
//!   CMA-ES searches). An empty plan is the reference itself.
//! - [`Tracker`] is the state a residual policy moves: the plan time τ (its rate is 1 + the
//!   progress correction) and a normal offset n (integrated from its rate). With a zero residual
//!   τ is the step count and n stays 0, so the goal is the plan's exactly, bit for bit.
//! - [`servo_velocity`] is the dead-beat position servo every controller uses:
//!   v = (goal − nozzle)/dt on the job's x/y degrees of freedom, clamped to the speed bound.

use crate::env::Step;
use crate::task::{Dof, PrintingEnv};
use pattern::Polyline;
use serde::{Deserialize, Serialize};

/// Samples on each side of the carrot when the tangent is averaged.
const TANGENT_SAMPLES_PER_SIDE: usize = 8;

/// target(s) for any s: before the start along the initial tangent (the lead-in's +x), past the
/// end along the final tangent.
pub fn extended_point(target: &Polyline, s: f64) -> [f64; 2] {
    let length = target.length_m();
    if s <= 0.0 {
        let start = target.point_at_m(0.0);
        let t = target.tangent_at_m(0.0);
        return [start[0] + s * t[0], start[1] + s * t[1]];
    }
    if s <= length {
        return target.point_at_m(s);
    }
    let end = target.point_at_m(length);
    let t = target.tangent_at_m(length);
    [end[0] + (s - length) * t[0], end[1] + (s - length) * t[1]]
}

/// The goal of a controller that follows the target shifted ahead by `offset_m` along its arc
/// (`follow` with 0, `follow-lagged` with the lag's length): the nozzle's `start` moved by
/// target(offset + arc) − target(offset), at carrot arc `arc_m`.
pub fn shifted_goal(target: &Polyline, start: [f64; 2], offset_m: f64, arc_m: f64) -> [f64; 2] {
    let anchor = extended_point(target, offset_m);
    let p = extended_point(target, offset_m + arc_m);
    [start[0] + p[0] - anchor[0], start[1] + p[1] - anchor[1]]
}

/// The lag the thread keeps behind a nozzle moving steadily along +x, m: the lead-in's along
/// +x. Across it, on a plate at rest or moving along the lead-in, the set-up is its own mirror
/// image about the lead-in's line, so the thread lays on the nozzle's own line and the steady
/// lag has no lateral part; the snapshot's (40 µm at 2 cm, 45 µm at 10 cm) is the phase of the
/// thread's residual wobble (`tests/steady_lag.rs`). A plate moving across the lead-in drags
/// the thread sideways, and there the snapshot's lateral lag is kept.
pub fn steady_lag_m(env: &PrintingEnv) -> [f64; 2] {
    let lag = env.lead_in().lag_m;
    if env.config().sim.substrate_velocity_m_s[1] == 0.0 {
        [lag[0], 0.0]
    } else {
        lag
    }
}

fn extended_tangent(target: &Polyline, s: f64) -> [f64; 2] {
    target.tangent_at_m(s.clamp(0.0, target.length_m()))
}

/// The `follow-tangent` reference of one placed target.
#[derive(Debug, Clone, PartialEq)]
pub struct TangentReference {
    target: Polyline,
    speed_m_s: f64,
    dt_s: f64,
    /// The lead-in's lag at the snapshot, m.
    snapshot_lag_m: [f64; 2],
    /// [`steady_lag_m`] of the same lead-in, m.
    steady_lag_m: [f64; 2],
    /// Whether the goal keeps the steady lag instead of the snapshot's.
    steady: bool,
    smoothing_m: f64,
    lag_turn: f64,
    start_m: [f64; 2],
}

impl TangentReference {
    /// The reference of `env`'s placed target: v0 (capped by the speed bound) and the measured
    /// lag of its lead-in.
    pub fn new(env: &PrintingEnv) -> Self {
        let lead = env.lead_in();
        TangentReference {
            target: env.target().clone(),
            speed_m_s: lead.lead_in_speed_m_s.min(env.config().max_speed_m_s),
            dt_s: env.config().control_period_s,
            snapshot_lag_m: lead.lag_m,
            steady_lag_m: steady_lag_m(env),
            steady: false,
            smoothing_m: 0.5 * lead.lag_m[0].hypot(lead.lag_m[1]),
            lag_turn: 1.0,
            start_m: [env.start_pose().x_m, env.start_pose().y_m],
        }
    }

    /// The same reference with the share `lag_turn` (in [0, 1]) of the lag turning with the
    /// target's tangent, the rest following the target ahead along its own arc as
    /// `follow-lagged` does: the goal is `lag_turn` × follow-tangent's goal + (1 − `lag_turn`)
    /// × follow-lagged's. 1 (the default) is follow-tangent exactly, 0 is follow-lagged. Where
    /// the thread lags far behind the nozzle (8 cm and up), turning the whole lag at every
    /// bend asks the nozzle to swing faster than its speed bound and the deposit kinks, while
    /// follow-lagged cuts every bend by the lag; a share between lays many curves better than
    /// either (BENCHMARKS.md "Turning part of the lag").
    pub fn with_lag_turn(mut self, lag_turn: f64) -> Self {
        self.lag_turn = lag_turn;
        self
    }

    /// The same reference on the steady lag ([`steady_lag_m`]: no lateral part on a plate at
    /// rest) where `steady` holds, else on the snapshot's lag (the default, and what the
    /// shipped writers were trained on). On the snapshot's lag every controller lays a
    /// straight stretch at 2 cm 40 µm beside the target, which the target's start placed at
    /// the snapshot's contact; on the steady lag, on it. Over curves the two are level within
    /// noise (BENCHMARKS.md "The lateral lag at the snapshot"), so a job's zero-shot print tries
    /// both. The part not turned ([`with_lag_turn`](Self::with_lag_turn)) follows the target
    /// shifted by the snapshot lag's length either way, as follow-lagged does.
    pub fn with_steady_lag(mut self, steady: bool) -> Self {
        self.steady = steady;
        self
    }

    /// Whether the reference is on the steady lag ([`with_steady_lag`](Self::with_steady_lag)).
    pub fn on_steady_lag(&self) -> bool {
        self.steady
    }

    /// The lag the goal keeps, m: the steady one or the snapshot's.
    fn lag_m(&self) -> [f64; 2] {
        if self.steady {
            self.steady_lag_m
        } else {
            self.snapshot_lag_m
        }
    }

    /// Whether the steady lag differs from the snapshot's (it does wherever the snapshot's
    /// contact is not exactly on the lead-in's line).
    pub fn steady_lag_differs(&self) -> bool {
        self.steady_lag_m != self.snapshot_lag_m
    }

    /// The share of the lag that turns with the target's tangent ([`with_lag_turn`](Self::with_lag_turn)).
    pub fn lag_turn(&self) -> f64 {
        self.lag_turn
    }

    /// The carrot's speed along the target, m/s.
    pub fn speed_m_s(&self) -> f64 {
        self.speed_m_s
    }

    /// Length of the steady lag, m.
    pub fn lag_length_m(&self) -> f64 {
        let lag = self.lag_m();
        lag[0].hypot(lag[1])
    }

    /// The placed target.
    pub fn target(&self) -> &Polyline {
        &self.target
    }

    /// Control period, s.
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// The carrot's arc length at plan time `tau` (control steps), m.
    pub fn carrot_arc_m(&self, tau: f64) -> f64 {
        self.speed_m_s * self.dt_s * tau
    }

    /// The target's unit tangent at `s`, averaged over s ± lag/2 (a corner turns the lag over
    /// the time the thread needs to follow it, not in one step).
    pub fn smoothed_tangent(&self, s: f64) -> [f64; 2] {
        let n = TANGENT_SAMPLES_PER_SIDE as f64;
        let mut sum = [0.0, 0.0];
        for j in -(TANGENT_SAMPLES_PER_SIDE as i64)..=(TANGENT_SAMPLES_PER_SIDE as i64) {
            let t = extended_tangent(&self.target, s + j as f64 / n * self.smoothing_m);
            sum[0] += t[0];
            sum[1] += t[1];
        }
        let norm = sum[0].hypot(sum[1]);
        if norm > 1e-9 {
            [sum[0] / norm, sum[1] / norm]
        } else {
            extended_tangent(&self.target, s)
        }
    }

    /// Nozzle goal and the smoothed tangent at plan time `tau`.
    pub fn goal(&self, tau: f64) -> ([f64; 2], [f64; 2]) {
        let s = self.carrot_arc_m(tau);
        let carrot = extended_point(&self.target, s);
        let t = self.smoothed_tangent(s);
        let [lx, ly] = self.lag_m();
        let turned = [
            carrot[0] + t[0] * lx - t[1] * ly,
            carrot[1] + t[1] * lx + t[0] * ly,
        ];
        if self.lag_turn == 1.0 {
            // follow-tangent exactly, with no arithmetic on it
            return (turned, t);
        }
        let snapshot_length_m = self.snapshot_lag_m[0].hypot(self.snapshot_lag_m[1]);
        let lagged = shifted_goal(&self.target, self.start_m, snapshot_length_m, s);
        let a = self.lag_turn;
        (
            [
                a * turned[0] + (1.0 - a) * lagged[0],
                a * turned[1] + (1.0 - a) * lagged[1],
            ],
            t,
        )
    }
}

/// Offsets on a reference (see the module doc). Knot `i` sits at carrot arc (i + 1)·spacing; the
/// offset is 0 at s = 0 (the print starts where the lead-in left it) and held past the last knot.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Plan {
    /// World-frame offset of the goal at control step k (index k), m; held past the end.
    pub step_offsets_m: Vec<[f64; 2]>,
    /// Spacing of the knots along the carrot's arc, m (0 with no knots).
    pub knot_spacing_m: f64,
    /// (tangential, normal) offsets at the knots, m.
    pub knot_offsets_m: Vec<[f64; 2]>,
}

fn lerp2(a: [f64; 2], b: [f64; 2], f: f64) -> [f64; 2] {
    [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]
}

impl Plan {
    /// The step offset at plan time `tau` (linear between steps).
    fn step_offset(&self, tau: f64) -> [f64; 2] {
        let n = self.step_offsets_m.len();
        if n == 0 {
            return [0.0, 0.0];
        }
        let tau = tau.max(0.0);
        let i = tau.floor() as usize;
        if i + 1 >= n {
            return self.step_offsets_m[n - 1];
        }
        lerp2(
            self.step_offsets_m[i],
            self.step_offsets_m[i + 1],
            tau - i as f64,
        )
    }

    /// The (tangential, normal) knot offset at carrot arc `s`.
    pub fn knot_offset(&self, s: f64) -> [f64; 2] {
        let n = self.knot_offsets_m.len();
        if n == 0 || self.knot_spacing_m <= 0.0 || s <= 0.0 {
            return [0.0, 0.0];
        }
        let x = s / self.knot_spacing_m; // knot i at x = i + 1
        if x >= n as f64 {
            return self.knot_offsets_m[n - 1];
        }
        let i = x.floor() as usize; // between knot i-1 (or 0 at x = 0) and knot i
        let lo = if i == 0 {
            [0.0, 0.0]
        } else {
            self.knot_offsets_m[i - 1]
        };
        lerp2(lo, self.knot_offsets_m[i], x - i as f64)
    }

    /// Nozzle goal and the smoothed tangent at plan time `tau`. An empty plan gives the
    /// reference's goal unchanged (no arithmetic is done on it).
    pub fn goal(&self, reference: &TangentReference, tau: f64) -> ([f64; 2], [f64; 2]) {
        let (mut g, t) = reference.goal(tau);
        if !self.step_offsets_m.is_empty() {
            let d = self.step_offset(tau);
            g[0] += d[0];
            g[1] += d[1];
        }
        if !self.knot_offsets_m.is_empty() {
            let [along, across] = self.knot_offset(reference.carrot_arc_m(tau));
            g[0] += along * t[0] - across * t[1];
            g[1] += along * t[1] + across * t[0];
        }
        (g, t)
    }
}

/// The state a residual moves (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Tracker {
    /// Plan time, control steps.
    pub tau: f64,
    /// Offset along the smoothed normal, m.
    pub normal_offset_m: f64,
}

/// One control step's residual: the normal-offset rate, the progress-rate correction (the
/// carrot's speed is (1 + it)·v0) and, with `vz`, the vertical velocity.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Residual {
    /// dn/dt, m/s.
    pub normal_rate_m_s: f64,
    /// Relative progress-rate correction.
    pub progress: f64,
    /// Vertical velocity, m/s (ignored without the vz degree of freedom).
    pub vz_m_s: f64,
}

/// The dead-beat servo towards `goal` on `env`'s x/y degrees of freedom.
pub fn servo_velocity(env: &PrintingEnv, goal: [f64; 2]) -> [f64; 5] {
    let cfg = env.config();
    let dt = cfg.control_period_s;
    let cap = cfg.max_speed_m_s;
    let now = env.simulation().nozzle();
    let mut v = [0.0; 5];
    if cfg.dof.contains(&Dof::Vx) {
        v[0] = ((goal[0] - now.x_m) / dt).clamp(-cap, cap);
    }
    if cfg.dof.contains(&Dof::Vy) {
        v[1] = ((goal[1] - now.y_m) / dt).clamp(-cap, cap);
    }
    v
}

/// One control step of `plan` with `residual` applied: advances the tracker, moves the nozzle.
/// `normal_limit_m` bounds |n|.
pub fn track_step(
    env: &mut PrintingEnv,
    reference: &TangentReference,
    plan: &Plan,
    tracker: &mut Tracker,
    residual: Residual,
    normal_limit_m: f64,
) -> Step {
    let dt = env.config().control_period_s;
    tracker.tau += 1.0 + residual.progress;
    tracker.normal_offset_m = (tracker.normal_offset_m + residual.normal_rate_m_s * dt)
        .clamp(-normal_limit_m, normal_limit_m);
    let (mut goal, t) = plan.goal(reference, tracker.tau);
    if tracker.normal_offset_m != 0.0 {
        goal[0] -= tracker.normal_offset_m * t[1];
        goal[1] += tracker.normal_offset_m * t[0];
    }
    let mut v = servo_velocity(env, goal);
    if env.config().dof.contains(&Dof::Vz) {
        let cap = env.config().max_speed_m_s;
        v[2] = residual.vz_m_s.clamp(-cap, cap);
    }
    env.step_velocity(v)
}

/// What one deterministic run of a plan gave.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PlanRun {
    /// Sum of the environment's rewards.
    pub episode_return: f64,
    /// Contact point after each control step (the last deposit when there is none).
    pub contacts_m: Vec<[f64; 2]>,
    /// Carrot (target at s = v0·dt·k) at each control step.
    pub carrots_m: Vec<[f64; 2]>,
}

/// Run `plan` from the snapshot with no residual until the episode ends.
pub fn run_plan(env: &mut PrintingEnv, reference: &TangentReference, plan: &Plan) -> PlanRun {
    crate::env::Environment::reset(env).expect("reset from the snapshot cannot fail");
    let mut tracker = Tracker::default();
    let mut run = PlanRun::default();
    loop {
        let step = track_step(env, reference, plan, &mut tracker, Residual::default(), 0.0);
        run.episode_return += step.reward;
        let contact = env
            .simulation()
            .contact()
            .map(|c| [c.x_m, c.y_m])
            .unwrap_or_else(|| *env.printed().last().expect("printed has its start"));
        run.contacts_m.push(contact);
        run.carrots_m.push(extended_point(
            reference.target(),
            reference.carrot_arc_m(tracker.tau),
        ));
        if step.end.is_some() {
            return run;
        }
    }
}
