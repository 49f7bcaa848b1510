//! A job spec (`jobs::JobSpec`, what users submit) into the typed parameters of the simulator
//! and the trainer (`trainer::TrainConfig`). The spec is normalised first, so every default is
//! explicit and every range checked; what the spec leaves to the configuration ("ribe-2006" or
//! "seed-5pas") comes from the simulator's named parameter set.

use anyhow::{Context, Result, anyhow, bail};
use jobs::JobSpec;
use pattern::gcode::{GcodeError, MachineProfile};
use pattern::{Normalisation, Target};
use trainer::{
    ActionKind, Algorithm, BaseKind, Dof, EnvConfig, NetworkKind, Observation,
    RESIDUAL_VALUE_BURN_IN_STEPS, RefineConfig, ResidualConfig, TrainConfig, VracerConfig,
};
use viscous_thread::{Fluid, NozzleParams, SimParams};

/// Longest episode, in simulated seconds, as a multiple of the time the thread needs to lay the
/// target at the slowest speed it plausibly lays at (it lays at roughly the free-fall speed,
/// whatever the nozzle does; 2 mm/s is well below every configuration's).
const EPISODE_TIME_MARGIN: f64 = 3.0;
const SLOWEST_LAYING_SPEED_M_S: f64 = 0.002;
/// Speed of the `follow` baseline when the spec leaves it open: the seed paper's uncontrolled
/// translation of 0.5 cm/s (its Fig. 1), as issue 4 specifies.
const DEFAULT_FOLLOW_SPEED_M_S: f64 = 0.005;

/// Converts a job spec into a training configuration. Errors name the spec field.
pub fn convert(spec: &JobSpec) -> Result<TrainConfig> {
    let spec = spec
        .clone()
        .normalised()
        .map_err(|e| anyhow!("job spec field `{}`: {}", e.field, e.reason))?;
    let target = load_spec_target(&spec)?;
    let sim = sim_params(&spec)?;
    let nozzle = &spec.nozzle;
    let training = &spec.training;

    let episode_time_s = EPISODE_TIME_MARGIN * target.length_m / SLOWEST_LAYING_SPEED_M_S;
    let max_steps = (episode_time_s / nozzle.control_period_s).ceil().max(1.0) as usize;

    // Start from the trainer's own set-up so every environment field this spec does not
    // carry keeps the trainer's default; then set what the spec decides.
    let mut env = EnvConfig::straight_line(target.length_m, nozzle.max_speed_m_s)
        .map_err(|e| anyhow!("job spec field `target`: {e}"))?;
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
    // normalised() resolved every per-action default
    let resolved = |what: &str| anyhow!("job spec field `training.{what}` was not normalised");
    env.observation = match training
        .observation
        .ok_or_else(|| resolved("observation"))?
    {
        jobs::Observation::Paper => Observation::Paper,
        jobs::Observation::Rich => Observation::Rich,
        jobs::Observation::Contact => Observation::Contact,
    };
    let residual_action = training.action == jobs::Action::Residual;
    let decision_period_s = training
        .decision_period_s
        .ok_or_else(|| resolved("decision_period_s"))?;
    let residual = ResidualConfig {
        decision_steps: (decision_period_s / nozzle.control_period_s)
            .round()
            .max(1.0) as usize,
        ..ResidualConfig::default()
    };
    let refine = RefineConfig {
        ilc_iterations: training.refine_ilc_iterations as usize,
        cma_generations: training.refine_generations as usize,
        ..RefineConfig::default()
    };
    env.max_steps = max_steps;
    let learner = VracerConfig {
        learning_rate: training.learning_rate,
        batch_size: training.batch_size as usize,
        gamma: training.gamma.ok_or_else(|| resolved("gamma"))?,
        hidden_sizes: training.hidden_layers.iter().map(|&w| w as usize).collect(),
        buffer_max_steps: training.replay_size as usize,
        buffer_min_steps: training.replay_start_size as usize,
        initial_std: training
            .initial_std
            .ok_or_else(|| resolved("initial_std"))?,
        clip_imp_weight: training.ref_er_c,
        far_policy_target: training.ref_er_d,
        grad_steps_per_env_step: training
            .update_to_data
            .ok_or_else(|| resolved("update_to_data"))?,
        zero_mean_head: residual_action,
        value_burn_in_steps: if residual_action {
            RESIDUAL_VALUE_BURN_IN_STEPS
        } else {
            0
        },
        ..VracerConfig::default()
    };
    learner
        .validate()
        .map_err(|e| anyhow!("job spec field `training`: {e}"))?;
    let config = TrainConfig {
        env,
        learner,
        network: match training.network {
            jobs::Network::Mlp => NetworkKind::Mlp,
            jobs::Network::Lstm => NetworkKind::Lstm,
        },
        episodes: training.episodes as usize,
        seed: training.seed,
        eval_every: training.eval_every as usize,
        torch_threads: None,
        follow_speed_m_s: training
            .follow_speed_m_s
            .unwrap_or(DEFAULT_FOLLOW_SPEED_M_S),
        algorithm: match training.algorithm {
            jobs::Algorithm::Vracer => Algorithm::Vracer,
            jobs::Algorithm::Refine => Algorithm::Refine,
        },
        action: if residual_action {
            ActionKind::Residual
        } else {
            ActionKind::Absolute
        },
        base: match training.base {
            jobs::Base::Refine => BaseKind::Refine,
            jobs::Base::FollowTangent => BaseKind::FollowTangent,
        },
        refine,
        residual,
    };
    config
        .validate()
        .map_err(|e| anyhow!("job spec: the trainer refuses it: {e}"))?;
    Ok(config)
}

/// The spec's target, loaded and normalised by `pattern` (fit to `fit.width_m` if given).
pub fn load_spec_target(spec: &JobSpec) -> Result<Target> {
    // jobs and pattern agree on the target's JSON shape; going through JSON keeps the jobs
    // crate free of a pattern dependency (architecture: jobs knows nothing of pattern).
    let value = serde_json::to_value(&spec.target).context("serialising the spec's target")?;
    let target_spec: pattern::TargetSpec =
        serde_json::from_value(value).map_err(|e| anyhow!("job spec field `target`: {e}"))?;
    // The target must fit the printer's bed: the machine profile's, as the server checks it.
    let profile = machine_profile(spec)?;
    let normalisation = Normalisation {
        fit_width_m: spec.fit.width_m,
        bed_size_m: [profile.bed_size_m[0], profile.bed_size_m[1]],
        ..Normalisation::default()
    };
    pattern::load_target(&target_spec, &normalisation)
        .map_err(|e| anyhow!("job spec field `target`: {e}"))
}

/// The spec's G-code machine profile, validated (an error names the `machine.` field). Read
/// when the job starts, so a bad profile fails it before training rather than after.
pub fn machine_profile(spec: &JobSpec) -> Result<MachineProfile> {
    let profile: MachineProfile =
        serde_json::from_value(serde_json::Value::Object(spec.machine.clone()))
            .map_err(|e| anyhow!("job spec field `machine`: {e}"))?;
    profile.validate().map_err(|e| match e {
        GcodeError::InvalidProfile { field, reason } => {
            anyhow!("job spec field `machine.{field}`: {reason}")
        }
        other => anyhow!("job spec field `machine`: {other}"),
    })?;
    Ok(profile)
}

/// Simulator parameters: the named configuration, overridden by the spec's fluid and nozzle.
pub fn sim_params(spec: &JobSpec) -> Result<SimParams> {
    let name = spec.configuration.name();
    let Some(mut sim) = SimParams::named(name) else {
        bail!("job spec field `configuration`: the simulator does not know `{name}`");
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
    sim.validate()
        .map_err(|e| anyhow!("job spec: the simulator refuses its parameters: {e}"))?;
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
    use super::convert;
    use jobs::JobSpec;
    use trainer::TrainConfig;

    fn spec(json: &str) -> JobSpec {
        JobSpec::from_json(json).unwrap().normalised().unwrap()
    }

    #[test]
    fn the_target_is_checked_against_the_machine_profiles_bed() {
        // A 21 cm line fits the default profile's 22 cm bed, which the server checks it against;
        // the worker used to apply pattern's own 20 cm default instead and failed the job.
        let line = r#"{"target": {"points_m": [[0, 0], [0.21, 0]]}}"#;
        assert!(convert(&spec(line)).is_ok());
        // and a smaller bed in the profile refuses it, naming the target
        let small_bed = r#"{"target": {"points_m": [[0, 0], [0.21, 0]]},
            "machine": {"bed_size_m": [0.15, 0.15, 0.1]}}"#;
        let error = format!("{:#}", convert(&spec(small_bed)).unwrap_err());
        assert!(error.contains("target"), "{error}");
        // a bad profile fails before training, naming the field
        let bad = r#"{"target": {"preset": "line"}, "machine": {"bed_size_m": [-1, 0.2, 0.1]}}"#;
        let error = format!("{:#}", convert(&spec(bad)).unwrap_err());
        assert!(error.contains("machine.bed_size_m"), "{error}");
    }

    #[test]
    fn a_default_spec_trains_what_the_trainer_calls_the_job_default() {
        let converted = convert(&spec(r#"{"target": {"preset": "zigzag"}}"#)).unwrap();
        let expected = TrainConfig::job_default(converted.env.clone(), 0);
        assert_eq!(converted, expected);
        assert_eq!(converted.env.observation, trainer::Observation::Contact);
    }

    #[test]
    fn the_absolute_action_keeps_the_papers_learner() {
        let converted = convert(&spec(
            r#"{"target": {"preset": "line"}, "training": {"action": "absolute"}}"#,
        ))
        .unwrap();
        assert_eq!(converted.action, trainer::ActionKind::Absolute);
        assert_eq!(converted.env.observation, trainer::Observation::Paper);
        assert_eq!(converted.learner.gamma, 0.995);
        assert!((converted.learner.initial_std - 0.2f64.sqrt()).abs() < 1e-6);
        assert_eq!(converted.learner.grad_steps_per_env_step, 1.0);
        assert!(!converted.learner.zero_mean_head);
        // every control period is a decision
        assert_eq!(converted.residual.decision_steps, 1);
    }

    #[test]
    fn refine_and_its_budget_come_from_the_spec() {
        let converted = convert(&spec(
            r#"{"target": {"preset": "circle"}, "training": {"algorithm": "refine", "refine_generations": 7, "refine_ilc_iterations": 3}}"#,
        ))
        .unwrap();
        assert_eq!(converted.algorithm, trainer::Algorithm::Refine);
        assert_eq!(converted.refine.cma_generations, 7);
        assert_eq!(converted.refine.ilc_iterations, 3);
        assert_eq!(converted.total_steps(), 10);
    }

    #[test]
    fn a_decision_period_that_is_not_whole_control_periods_is_refused_by_name() {
        let e = JobSpec::from_json(
            r#"{"target": {"preset": "line"}, "training": {"decision_period_s": 0.015}}"#,
        )
        .unwrap()
        .normalised()
        .unwrap_err();
        assert_eq!(e.field, "training.decision_period_s");
        let e = JobSpec::from_json(
            r#"{"target": {"preset": "line"}, "training": {"action": "absolute", "observation": "contact"}}"#,
        )
        .unwrap()
        .normalised()
        .unwrap_err();
        assert_eq!(e.field, "training.observation");
    }
}
