//! A job spec (`jobs::JobSpec`, what users submit) into the printing task's set-up: the target
//! loaded and normalised by `pattern` against the machine profile's bed, the simulator's
//! parameters (the named configuration overridden by the spec's fluid and nozzle), the printing
//! environment's configuration and the residual and refine settings. The worker builds its
//! trainer on this; the Python package builds its Gymnasium environment on it, so both train on
//! exactly the same task. No libtorch and no database (jobs without its `queue` feature).
//!
//! The spec is normalised first, so every default is explicit and every range checked. Every
//! error names the spec field.
//!
//! [`advice`] is the printability advice a user gets before training: the target's smallest
//! features against the coil the thread lays at the spec's height.

pub mod advice;

use jobs::JobSpec;
use pattern::gcode::{GcodeError, MachineProfile};
use pattern::{Normalisation, Target};
use printing::{Dof, EnvConfig, Observation, RefineConfig, ResidualConfig};
use thiserror::Error;
use viscous_thread::{Fluid, NozzleParams, SimParams};

/// Longest episode, in simulated seconds, as a multiple of the time the thread needs to lay the
/// target at the slowest speed it plausibly lays at (it lays at roughly the free-fall speed,
/// whatever the nozzle does; 2 mm/s is well below every configuration's).
const EPISODE_TIME_MARGIN: f64 = 3.0;
const SLOWEST_LAYING_SPEED_M_S: f64 = 0.002;
/// Speed of the `follow` baseline when the spec leaves it open: the seed paper's uncontrolled
/// translation of 0.5 cm/s (its Fig. 1).
pub const DEFAULT_FOLLOW_SPEED_M_S: f64 = 0.005;

/// A spec the printing task cannot be set up from, naming the field.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("job spec field `{field}`: {reason}")]
pub struct SetupError {
    /// The spec field, dotted (`target`, `machine.bed_size_m[0]`, `training.observation`).
    pub field: String,
    /// Why.
    pub reason: String,
}

impl SetupError {
    fn new(field: impl Into<String>, reason: impl ToString) -> Self {
        SetupError {
            field: field.into(),
            reason: reason.to_string(),
        }
    }
}

/// The printing task a spec describes.
#[derive(Debug, Clone)]
pub struct TaskSetup {
    /// The spec, normalised.
    pub spec: JobSpec,
    /// The printing environment's configuration (target, simulator, nozzle, observation).
    pub env: EnvConfig,
    /// Whether the policy's action is a residual on a base plan (else the nozzle velocities).
    pub residual_action: bool,
    /// The residual task's settings (decision period, the base's share of the lag turned).
    pub residual: ResidualConfig,
    /// Refine's budget.
    pub refine: RefineConfig,
    /// Speed of the `follow` baseline, m/s.
    pub follow_speed_m_s: f64,
}

/// Sets up the printing task of `spec` (normalised here).
pub fn task_setup(spec: &JobSpec) -> Result<TaskSetup, SetupError> {
    let spec = spec
        .clone()
        .normalised()
        .map_err(|e| SetupError::new(e.field, e.reason))?;
    let target = load_spec_target(&spec)?;
    let sim = sim_params(&spec)?;
    let nozzle = &spec.nozzle;
    let training = &spec.training;

    let episode_time_s = EPISODE_TIME_MARGIN * target.length_m / SLOWEST_LAYING_SPEED_M_S;
    let max_steps = (episode_time_s / nozzle.control_period_s).ceil().max(1.0) as usize;

    // Start from the environment's own set-up so every field this spec does not carry keeps
    // its default; then set what the spec decides.
    let mut env = EnvConfig::straight_line(target.length_m, nozzle.max_speed_m_s)
        .map_err(|e| SetupError::new("target", e))?;
    env.sim = sim;
    env.target = target.curve;
    env.height_m = nozzle.height_m;
    env.min_height_m = nozzle.min_height_m;
    env.max_height_m = nozzle.max_height_m;
    env.dof = nozzle.dof.iter().map(|d| dof(*d)).collect();
    env.max_speed_m_s = nozzle.max_speed_m_s;
    env.max_angular_speed_rad_s = nozzle.max_angular_speed_rad_s;
    env.control_period_s = nozzle.control_period_s;
    env.lead_in_speed_m_s = None;
    env.max_steps = max_steps;
    // normalised() resolved every per-action default
    let resolved = |what: &str| SetupError::new(format!("training.{what}"), "was not normalised");
    env.observation = match training
        .observation
        .ok_or_else(|| resolved("observation"))?
    {
        jobs::Observation::Paper => Observation::Paper,
        jobs::Observation::Rich => Observation::Rich,
        jobs::Observation::Contact => Observation::Contact,
    };
    let decision_period_s = training
        .decision_period_s
        .ok_or_else(|| resolved("decision_period_s"))?;
    let residual = ResidualConfig {
        decision_steps: (decision_period_s / nozzle.control_period_s)
            .round()
            .max(1.0) as usize,
        // a share the spec fixes; otherwise follow-tangent's (a worker's job then chooses its
        // own among blends, the Python environment keeps this one)
        lag_turn: training.base_lag_turn.unwrap_or(1.0),
        ..ResidualConfig::default()
    };
    let refine = RefineConfig {
        ilc_iterations: training.refine_ilc_iterations as usize,
        cma_generations: training.refine_generations as usize,
        ..RefineConfig::default()
    };
    let residual_action = training.action == jobs::Action::Residual;
    let follow_speed_m_s = training
        .follow_speed_m_s
        .unwrap_or(DEFAULT_FOLLOW_SPEED_M_S);
    Ok(TaskSetup {
        spec,
        env,
        residual_action,
        residual,
        refine,
        follow_speed_m_s,
    })
}

/// The spec's target, loaded and normalised by `pattern` (fit to `fit.width_m` if given), and
/// refused if it does not fit the machine profile's bed (as the server checks it).
pub fn load_spec_target(spec: &JobSpec) -> Result<Target, SetupError> {
    // jobs and pattern agree on the target's JSON shape; going through JSON keeps the jobs
    // crate free of a pattern dependency (architecture: jobs knows nothing of pattern).
    let value = serde_json::to_value(&spec.target).map_err(|e| SetupError::new("target", e))?;
    let target_spec: pattern::TargetSpec =
        serde_json::from_value(value).map_err(|e| SetupError::new("target", e))?;
    let profile = machine_profile(spec)?;
    let normalisation = Normalisation {
        fit_width_m: spec.fit.width_m,
        bed_size_m: [profile.bed_size_m[0], profile.bed_size_m[1]],
        ..Normalisation::default()
    };
    pattern::load_target(&target_spec, &normalisation).map_err(|e| SetupError::new("target", e))
}

/// The spec's G-code machine profile, validated (an error names the `machine.` field). Read
/// when a job starts, so a bad profile fails it before training rather than after.
pub fn machine_profile(spec: &JobSpec) -> Result<MachineProfile, SetupError> {
    let profile: MachineProfile =
        serde_json::from_value(serde_json::Value::Object(spec.machine.clone()))
            .map_err(|e| SetupError::new("machine", e))?;
    profile.validate().map_err(|e| match e {
        GcodeError::InvalidProfile { field, reason } => {
            SetupError::new(format!("machine.{field}"), reason)
        }
        other => SetupError::new("machine", other),
    })?;
    Ok(profile)
}

/// Simulator parameters: the named configuration, overridden by the spec's fluid and nozzle.
pub fn sim_params(spec: &JobSpec) -> Result<SimParams, SetupError> {
    let name = spec.configuration.name();
    let Some(mut sim) = SimParams::named(name) else {
        return Err(SetupError::new(
            "configuration",
            format!("the simulator does not know `{name}`"),
        ));
    };
    let fluid = spec.resolved_fluid();
    sim.fluid = Fluid {
        viscosity_pa_s: fluid.viscosity_pa_s,
        density_kg_m3: fluid.density_kg_m3,
        surface_tension_n_m: fluid.surface_tension_n_m,
    };
    // A surface tension of 0 in the spec means "off" (jobs documents it so).
    sim.surface_tension = fluid.surface_tension_n_m > 0.0;
    sim.nozzle = NozzleParams {
        radius_m: spec.resolved_radius_m(),
        flow_rate_m3_s: spec.resolved_flow_rate_m3_s(),
    };
    sim.validate().map_err(|e| {
        SetupError::new(
            "fluid",
            format!("the simulator refuses its parameters: {e}"),
        )
    })?;
    Ok(sim)
}

fn dof(d: jobs::Dof) -> Dof {
    match d {
        jobs::Dof::Vx => Dof::Vx,
        jobs::Dof::Vy => Dof::Vy,
        jobs::Dof::Vz => Dof::Vz,
        jobs::Dof::Vphi => Dof::Vphi,
        jobs::Dof::Vtheta => Dof::Vtheta,
    }
}

#[cfg(test)]
mod tests {
    /// The job specs under `examples/` (the README runs them) set up as a worker would.
    #[test]
    fn the_example_job_specs_set_up() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples");
        let mut seen = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            if !name.ends_with("-job.json") {
                continue;
            }
            let spec = jobs::JobSpec::from_json(&std::fs::read_to_string(&path).unwrap())
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            super::task_setup(&spec).unwrap_or_else(|e| panic!("{name}: {e}"));
            seen += 1;
        }
        assert!(seen >= 2, "found {seen} example job specs");
    }
}
