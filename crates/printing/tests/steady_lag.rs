//! Behind a nozzle moving straight over a plate at rest the thread lays on the nozzle's own
//! line: the set-up is its own mirror image about that line, so the steady lag has no lateral
//! part. The contact at the lead-in's snapshot sits a little to the side all the same (40 µm at
//! 2 cm: the phase of the thread's residual wobble), and a target is placed at that contact, so
//! a nozzle kept on the lead-in's line lays the target's line that far beside it. This is why no
//! controller on the snapshot's lag beats another on a straight line at 2 cm by more than a
//! hair (BENCHMARKS.md "The lateral lag at the snapshot"). The reference on the steady lag
//! (`TangentReference::with_steady_lag`) lays it on the target; on a plate moving across the
//! lead-in the lateral lag is real and kept.

use printing::baselines::{self, Baseline};
use printing::env::Environment;
use printing::reference::{Plan, TangentReference, run_plan, steady_lag_m};
use printing::residual::{ResidualConfig, ResidualEnv};
use printing::{EnvConfig, Observation, PrintingEnv};

fn line_at_2_cm() -> EnvConfig {
    let mut cfg = EnvConfig::straight_line(0.05, 0.05).unwrap();
    cfg.height_m = 0.02;
    cfg
}

/// The print's mean signed offset across the placed line (which runs along +x) from `y_m`.
fn mean_offset_m(printed: &[[f64; 2]], y_m: f64) -> f64 {
    printed.iter().map(|p| p[1] - y_m).sum::<f64>() / printed.len() as f64
}

fn printed_by(env: &PrintingEnv, reference: &TangentReference) -> Vec<[f64; 2]> {
    let mut env = env.clone();
    run_plan(&mut env, reference, &Plan::default());
    env.printed().to_vec()
}

#[test]
fn behind_a_nozzle_moving_straight_the_thread_lays_on_the_nozzles_line() {
    let env = PrintingEnv::new(line_at_2_cm()).unwrap();
    let lateral_lag_m = env.lead_in().lag_m[1];
    // the snapshot's contact is off the nozzle's line by more than a tenth of the thread's
    // radius, so what follows tells the two lines apart
    assert!(lateral_lag_m.abs() > 2e-5, "{:?}", env.lead_in());

    // follow-lagged keeps the nozzle on the lead-in's line (y of the snapshot's nozzle)
    let mut print = env.clone();
    baselines::run(&mut print, Baseline::FollowLagged, 0.005);
    let nozzle_line_y = env.start_pose().y_m;
    let printed = print.printed();
    assert!(printed.len() > 50, "{} points", printed.len());
    let mean_offset_m =
        printed.iter().map(|p| p[1] - nozzle_line_y).sum::<f64>() / printed.len() as f64;
    assert!(
        mean_offset_m.abs() < 0.1 * lateral_lag_m.abs(),
        "the print lies {mean_offset_m} m off the nozzle's line; the snapshot's contact {} m",
        -lateral_lag_m
    );
}

#[test]
fn on_the_steady_lag_follow_tangent_lays_the_line_on_the_target() {
    let env = PrintingEnv::new(line_at_2_cm()).unwrap();
    let lag = env.lead_in().lag_m;
    assert!(lag[1].abs() > 2e-5, "{lag:?}");
    assert_eq!(steady_lag_m(&env), [lag[0], 0.0]);
    let target_y = env.target().point_at_m(0.0)[1];
    let snapshot = TangentReference::new(&env);
    let steady = snapshot.clone().with_steady_lag(true);
    assert!(steady.on_steady_lag() && !snapshot.on_steady_lag());
    // the default reference is the snapshot's lag, follow-tangent exactly, and switching back
    // is the same reference
    assert_eq!(steady.clone().with_steady_lag(false), snapshot);
    let on_snapshot = mean_offset_m(&printed_by(&env, &snapshot), target_y);
    let on_steady = mean_offset_m(&printed_by(&env, &steady), target_y);
    assert!(
        (on_snapshot - lag[1]).abs() < 0.25 * lag[1].abs(),
        "on the snapshot's lag the line lies {on_snapshot} m beside the target (lag {lag:?})"
    );
    assert!(
        on_steady.abs() < 0.1 * lag[1].abs(),
        "on the steady lag the line lies {on_steady} m beside the target (lag {lag:?})"
    );
    // the share not turned still follows the target shifted by the snapshot lag's length, so
    // none turned is follow-lagged on either lag
    let mut lagged = env.clone();
    baselines::run(&mut lagged, Baseline::FollowLagged, 0.005);
    assert_eq!(
        printed_by(&env, &steady.clone().with_lag_turn(0.0)),
        lagged.printed()
    );
}

#[test]
fn a_residual_task_switched_to_the_steady_lag_prints_that_base() {
    let mut cfg = line_at_2_cm();
    cfg.observation = Observation::Contact;
    let env = PrintingEnv::new(cfg).unwrap();
    let mut task =
        ResidualEnv::new(env.clone(), ResidualConfig::default(), Plan::default(), 0).unwrap();
    assert!(!task.config().steady_lag && !task.reference().on_steady_lag());
    task.set_steady_lag(true).unwrap();
    assert!(task.config().steady_lag && task.reference().on_steady_lag());
    let zero = vec![0.0; task.action_bounds().len()];
    task.begin_evaluation();
    task.reset().unwrap();
    while task.step(&zero).unwrap().end.is_none() {}
    let steady = TangentReference::new(&env).with_steady_lag(true);
    assert_eq!(task.inner().printed(), printed_by(&env, &steady).as_slice());
}

#[test]
fn a_plate_moving_across_the_lead_in_keeps_the_snapshots_lateral_lag() {
    let mut cfg = line_at_2_cm();
    cfg.sim.substrate_velocity_m_s = [0.0, 1e-3];
    let env = PrintingEnv::new(cfg).unwrap();
    assert_eq!(steady_lag_m(&env), env.lead_in().lag_m);
    assert!(!TangentReference::new(&env).steady_lag_differs());
}
