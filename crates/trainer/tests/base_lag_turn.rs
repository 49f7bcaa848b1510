//! A run's own base: the share of the lag its reference turns is chosen from its base prints
//! (`TrainConfig::base_lag_turns`), kept where the configuration fixes it, and the same after a
//! resume.

mod common;

use trainer::baselines::{self, Baseline};
use trainer::{BaseKind, EnvConfig, InitKind, Observation, PrintingEnv, TrainConfig, Trainer};

/// The bend at 8 cm, where the thread lags about 12 mm behind the nozzle.
fn high_bend() -> EnvConfig {
    common::quarter_bend(0.08, Observation::Contact)
}

/// A default job's residual on follow-tangent, trained from scratch, no episodes.
fn job() -> TrainConfig {
    let mut cfg = TrainConfig::job_default(high_bend(), 0);
    cfg.base = BaseKind::FollowTangent;
    cfg.init = InitKind::Scratch;
    cfg.episodes = 0;
    cfg
}

#[test]
fn a_run_takes_the_best_printing_base_and_its_untrained_policy_prints_it() {
    let cfg = job();
    // what the run should choose, printed here independently
    let env = PrintingEnv::new(cfg.env.clone()).unwrap();
    let mut tangent = env.clone();
    baselines::run(&mut tangent, Baseline::FollowTangent, cfg.follow_speed_m_s);
    let tangent_composite_m = tangent.composite_score_m();
    let bases = trainer::print_bases(&env, &cfg.base_lag_turns);
    let expected = trainer::choose_base_lag_turn(&bases, tangent_composite_m);
    assert!(
        expected < 1.0,
        "at 8 cm a blend should print this bend better than follow-tangent: {bases:?} against {tangent_composite_m}"
    );
    let chosen = bases.iter().find(|p| p.lag_turn == expected).unwrap();
    assert!(chosen.composite_m <= trainer::BASE_LAG_TURN_MARGIN * tangent_composite_m);

    let mut trainer = Trainer::new(cfg.clone()).unwrap();
    assert_eq!(trainer.init().base_lag_turn, Some(expected));
    let dir = tempfile::tempdir().unwrap();
    trainer.save_checkpoint(dir.path()).unwrap();
    let outcome = trainer.finish().unwrap();
    // the untrained residual is the chosen base exactly
    assert_eq!(outcome.policy.metrics.composite_score_m, chosen.composite_m);
    assert_eq!(outcome.policy.metrics, chosen.metrics);

    // a resumed run acts on the same base, from the same configuration
    let mut resumed = Trainer::load_checkpoint(cfg, dir.path()).unwrap();
    assert_eq!(resumed.init().base_lag_turn, Some(expected));
    assert_eq!(resumed.finish().unwrap().policy.metrics, chosen.metrics);
}

#[test]
fn a_fixed_share_is_kept() {
    for fixed in [1.0, 0.5] {
        let mut cfg = job();
        cfg.base_lag_turns = Vec::new();
        cfg.residual.lag_turn = fixed;
        let env = PrintingEnv::new(cfg.env.clone()).unwrap();
        let expected = if fixed == 1.0 {
            let mut tangent = env.clone();
            baselines::run(&mut tangent, Baseline::FollowTangent, cfg.follow_speed_m_s);
            tangent.metrics().unwrap()
        } else {
            trainer::print_bases(&env, &[fixed])[0].metrics.clone()
        };
        let mut trainer = Trainer::new(cfg).unwrap();
        assert_eq!(trainer.init().base_lag_turn, Some(fixed));
        assert_eq!(trainer.finish().unwrap().policy.metrics, expected);
    }
}

#[test]
fn a_share_out_of_range_is_refused_by_name() {
    let mut cfg = job();
    cfg.base_lag_turns = vec![0.5, 1.5];
    let err = Trainer::new(cfg).err().expect("refused").to_string();
    assert!(
        err.contains("base_lag_turns") && err.contains("1.5"),
        "{err}"
    );
}

#[test]
fn a_checkpoint_written_before_runs_chose_their_base_resumes_on_its_own() {
    // such a checkpoint has no list, and follow-tangent
    let mut old = job();
    old.base_lag_turns = Vec::new();
    let trainer = Trainer::new(old).unwrap();
    let dir = tempfile::tempdir().unwrap();
    trainer.save_checkpoint(dir.path()).unwrap();
    let mut resumed = Trainer::load_checkpoint(job(), dir.path()).unwrap();
    assert_eq!(resumed.init().base_lag_turn, Some(1.0));
    assert_eq!(resumed.config().residual.lag_turn, 1.0);
    let env = PrintingEnv::new(job().env).unwrap();
    let mut tangent = env.clone();
    baselines::run(
        &mut tangent,
        Baseline::FollowTangent,
        job().follow_speed_m_s,
    );
    assert_eq!(
        resumed.finish().unwrap().policy.metrics,
        tangent.metrics().unwrap()
    );
}
