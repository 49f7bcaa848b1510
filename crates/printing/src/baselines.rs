//! The hand-written controllers every result is compared with.
//!
//! - `follow`: the printer without control. The nozzle moves along the target's shape (from where
//!   it stands at the snapshot) at a constant speed, 0.5 cm/s by default (the seed's uncontrolled
//!   translation, its Fig. 1).
//! - `follow-lagged`: the controller a careful engineer would write. The nozzle runs the same
//!   path shifted ahead by the steady nozzle-to-contact lag measured in the lead-in, at the lead-in
//!   speed v0 (≥ the measured laying speed, so the thread does not coil), capped by the speed bound.
//! - `follow-tangent`: the same lag, but rotated with the target's tangent: a carrot runs along
//!   the target at v0 and the nozzle is held at the carrot plus the rotated lag, so the contact
//!   point (which trails the nozzle by the lag) lands on the carrot instead of cutting the corner
//!   ([`crate::reference`]).
//!
//! Both only use the job's x/y degrees of freedom, within their bounds, and stop like an episode
//! (printed length reaches the target's, or the step limit). Past the target's end the path goes
//! on along the final tangent.

use crate::reference::{Plan, TangentReference, run_plan, servo_velocity, shifted_goal};
use crate::task::PrintingEnv;
use serde::{Deserialize, Serialize};

/// Which baseline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Baseline {
    /// Trace the target at a constant speed.
    Follow,
    /// Trace it shifted ahead by the steady lag, at the lead-in speed.
    FollowLagged,
    /// Hold the nozzle at the carrot plus the lag rotated with the target's tangent.
    FollowTangent,
}

impl Baseline {
    /// The name used in results.
    pub fn name(self) -> &'static str {
        match self {
            Baseline::Follow => "follow",
            Baseline::FollowLagged => "follow-lagged",
            Baseline::FollowTangent => "follow-tangent",
        }
    }

    /// Every baseline, in the order results list them.
    pub const ALL: [Baseline; 3] = [
        Baseline::Follow,
        Baseline::FollowLagged,
        Baseline::FollowTangent,
    ];
}

/// Speed and arc-length offset of a baseline in `env`.
pub fn plan(env: &PrintingEnv, baseline: Baseline, follow_speed_m_s: f64) -> (f64, f64) {
    let cap = env.config().max_speed_m_s;
    match baseline {
        Baseline::Follow => (follow_speed_m_s.min(cap), 0.0),
        Baseline::FollowLagged | Baseline::FollowTangent => {
            let lead = env.lead_in();
            (
                lead.lead_in_speed_m_s.min(cap),
                lead.lag_m[0].hypot(lead.lag_m[1]),
            )
        }
    }
}

/// The nozzle velocity a baseline commands for the next control step of `env`'s episode (the
/// step number is `env.steps() + 1`): the baseline as a step-by-step policy, for callers that
/// drive the environment themselves (the Python package). [`run`] steps with exactly these.
/// `reference` is `env`'s follow-tangent reference, needed by `follow-tangent` only.
pub fn velocity(
    env: &PrintingEnv,
    baseline: Baseline,
    follow_speed_m_s: f64,
    reference: &TangentReference,
) -> [f64; 5] {
    let k = env.steps() + 1;
    if baseline == Baseline::FollowTangent {
        // A zero residual on the empty plan: the tracker's plan time is the step number.
        let (goal, _) = Plan::default().goal(reference, k as f64);
        return servo_velocity(env, goal);
    }
    let (speed, offset) = plan(env, baseline, follow_speed_m_s);
    let start = env.start_pose();
    let dt = env.config().control_period_s;
    let goal = shifted_goal(
        env.target(),
        [start.x_m, start.y_m],
        offset,
        speed * dt * k as f64,
    );
    servo_velocity(env, goal)
}

/// Run one baseline episode from the snapshot (recording on); returns its return.
pub fn run(env: &mut PrintingEnv, baseline: Baseline, follow_speed_m_s: f64) -> f64 {
    let reference = TangentReference::new(env);
    if baseline == Baseline::FollowTangent {
        env.set_recording(true);
        return run_plan(env, &reference, &Plan::default()).episode_return;
    }
    env.set_recording(true);
    crate::env::Environment::reset(env).expect("reset from the snapshot cannot fail");
    let mut total = 0.0;
    loop {
        let v = velocity(env, baseline, follow_speed_m_s, &reference);
        let step = env.step_velocity(v);
        total += step.reward;
        if step.end.is_some() {
            return total;
        }
    }
}
