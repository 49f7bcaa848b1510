//! A job spec (`jobs::JobSpec`, what users submit) into the trainer's configuration
//! (`trainer::TrainConfig`): the printing task's set-up comes from the `setup` crate (which the
//! Python package shares), the learner's and the run's settings from here.

use anyhow::{Result, anyhow};
use jobs::JobSpec;
use trainer::{
    ActionKind, Algorithm, BaseKind, InitKind, NetworkKind, RESIDUAL_VALUE_BURN_IN_STEPS,
    TrainConfig, VracerConfig,
};

/// Converts a job spec into a training configuration. Errors name the spec field.
pub fn convert(spec: &JobSpec) -> Result<TrainConfig> {
    let setup::TaskSetup {
        spec,
        env,
        residual_action,
        residual,
        refine,
        follow_speed_m_s,
    } = setup::task_setup(spec).map_err(anyhow::Error::new)?;
    let training = &spec.training;
    let resolved = |what: &str| anyhow!("job spec field `training.{what}` was not normalised");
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
        collector_thread: training.collector_thread,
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
        follow_speed_m_s,
        algorithm: match training.algorithm {
            jobs::Algorithm::Vracer => Algorithm::Vracer,
            jobs::Algorithm::Refine => Algorithm::Refine,
        },
        action: if residual_action {
            ActionKind::Residual
        } else {
            ActionKind::Absolute
        },
        // Zero episodes is the pretrained writer's zero-shot path alone: no refine either.
        base: match training.base {
            _ if training.episodes == 0 => BaseKind::FollowTangent,
            jobs::Base::Refine => BaseKind::Refine,
            jobs::Base::FollowTangent => BaseKind::FollowTangent,
        },
        refine,
        residual,
        // a share the spec fixes (in `residual`) is kept; otherwise the job chooses among these
        // and 1
        base_lag_turns: match training.base_lag_turn {
            Some(_) => Vec::new(),
            None => trainer::ZERO_SHOT_LAG_TURNS.to_vec(),
        },
        mirror_averaged_policy: true,
        fine_tune_critic_first: None,
        init: match training.init {
            jobs::Init::Pretrained => InitKind::Pretrained,
            jobs::Init::Scratch => InitKind::Scratch,
        },
    };
    config
        .validate()
        .map_err(|e| anyhow!("job spec: the trainer refuses it: {e}"))?;
    Ok(config)
}

pub use setup::{load_spec_target, machine_profile, sim_params};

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
    fn the_base_share_of_the_lag_is_chosen_unless_the_spec_fixes_it() {
        let chosen = convert(&spec(r#"{"target": {"preset": "sine"}}"#)).unwrap();
        assert_eq!(chosen.base_lag_turns, trainer::ZERO_SHOT_LAG_TURNS.to_vec());
        assert_eq!(chosen.residual.lag_turn, 1.0);
        let fixed = convert(&spec(
            r#"{"target": {"preset": "sine"}, "training": {"base_lag_turn": 0.5}}"#,
        ))
        .unwrap();
        assert!(fixed.base_lag_turns.is_empty());
        assert_eq!(fixed.residual.lag_turn, 0.5);
        for bad in ["1.5", "-0.1"] {
            let e = JobSpec::from_json(&format!(
                r#"{{"target": {{"preset": "sine"}}, "training": {{"base_lag_turn": {bad}}}}}"#
            ))
            .unwrap()
            .normalised()
            .unwrap_err();
            assert_eq!(e.field, "training.base_lag_turn");
        }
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
