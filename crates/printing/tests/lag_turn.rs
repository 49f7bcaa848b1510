//! The base reference's share of the lag turned with the target's tangent: at 1 it is
//! follow-tangent, at 0 follow-lagged, each bit for bit; between, the goal is the blend of the
//! two; out of [0, 1] it is refused by name; a residual task switched to another share acts on
//! that base.

use printing::baselines::{self, Baseline};
use printing::curves::{CurveFamily, sample_curve_of};
use printing::env::Environment;
use printing::reference::{Plan, TangentReference, run_plan};
use printing::residual::{ResidualConfig, ResidualEnv};
use printing::{EnvConfig, Observation, PrintingEnv};

/// A bend at 2 cm, long enough for the lag to turn.
fn bend() -> PrintingEnv {
    let mut cfg = EnvConfig::straight_line(0.05, 0.05).unwrap();
    cfg.height_m = 0.02;
    cfg.observation = Observation::Contact;
    let env = PrintingEnv::new(cfg).unwrap();
    let curve = sample_curve_of(&[CurveFamily::Smooth], 3, 0, 4e-3).curve;
    let steps = (1.5 * curve.length_m() / 0.002 / env.config().control_period_s) as usize;
    env.with_target(curve, steps)
}

fn printed_by(env: &PrintingEnv, reference: &TangentReference) -> Vec<[f64; 2]> {
    let mut env = env.clone();
    run_plan(&mut env, reference, &Plan::default());
    env.printed().to_vec()
}

fn baseline_print(env: &PrintingEnv, baseline: Baseline) -> Vec<[f64; 2]> {
    let mut env = env.clone();
    baselines::run(&mut env, baseline, 0.005);
    env.printed().to_vec()
}

#[test]
fn the_whole_lag_turned_is_follow_tangent_and_none_is_follow_lagged() {
    let env = bend();
    let reference = TangentReference::new(&env);
    assert_eq!(reference.lag_turn(), 1.0);
    assert_eq!(
        printed_by(&env, &reference.clone().with_lag_turn(1.0)),
        baseline_print(&env, Baseline::FollowTangent)
    );
    let lagged = baseline_print(&env, Baseline::FollowLagged);
    assert_eq!(
        printed_by(&env, &reference.clone().with_lag_turn(0.0)),
        lagged
    );
    // and the two differ on this bend, so the equalities above say something
    assert_ne!(lagged, baseline_print(&env, Baseline::FollowTangent));
}

#[test]
fn a_share_between_aims_at_the_blend_of_the_two_goals() {
    let env = bend();
    let turned = TangentReference::new(&env);
    let lagged = turned.clone().with_lag_turn(0.0);
    let quarter = turned.clone().with_lag_turn(0.25);
    let mut apart = 0.0_f64;
    for k in [1.0, 40.0, 120.0, 300.0, 600.0] {
        let (a, ta) = turned.goal(k);
        let (b, tb) = lagged.goal(k);
        let (g, tg) = quarter.goal(k);
        for i in 0..2 {
            assert!(
                (g[i] - (0.25 * a[i] + 0.75 * b[i])).abs() < 1e-12,
                "step {k}"
            );
        }
        // the tangent, the frame of the residual's offsets, does not change
        assert_eq!(ta, tg);
        assert_eq!(tb, tg);
        apart = apart.max((a[0] - b[0]).hypot(a[1] - b[1]));
    }
    assert!(apart > 1e-4, "the two goals part on the bend ({apart} m)");
}

#[test]
fn a_share_outside_zero_to_one_is_refused_by_name() {
    for bad in [-0.1, 1.5, f64::NAN] {
        let cfg = ResidualConfig {
            lag_turn: bad,
            ..ResidualConfig::default()
        };
        let err = cfg.validate().unwrap_err().to_string();
        assert!(err.contains("residual.lag_turn"), "{bad}: {err}");
    }
    assert_eq!(ResidualConfig::default().lag_turn, 1.0);
    // settings written before the share existed read as follow-tangent
    let old: ResidualConfig = serde_json::from_str("{\"deadband\": 0.15}").unwrap();
    assert_eq!(old.lag_turn, 1.0);
}

#[test]
fn a_residual_task_switched_to_another_share_prints_that_base() {
    let env = bend();
    let mut task =
        ResidualEnv::new(env.clone(), ResidualConfig::default(), Plan::default(), 1).unwrap();
    let zero = vec![0.0; task.action_bounds().len()];
    let print = |task: &mut ResidualEnv| {
        task.begin_evaluation();
        task.reset().unwrap();
        while task.step(&zero).unwrap().end.is_none() {}
        task.inner().printed().to_vec()
    };
    assert_eq!(
        print(&mut task),
        baseline_print(&env, Baseline::FollowTangent)
    );
    task.set_lag_turn(0.5).unwrap();
    assert_eq!(task.config().lag_turn, 0.5);
    assert_eq!(task.reference().lag_turn(), 0.5);
    let reference = TangentReference::new(&env).with_lag_turn(0.5);
    assert_eq!(print(&mut task), printed_by(&env, &reference));
    // a bad share leaves the task as it was
    assert!(task.set_lag_turn(2.0).is_err());
    assert_eq!(task.config().lag_turn, 0.5);
}
