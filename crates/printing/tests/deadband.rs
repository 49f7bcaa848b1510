//! The residual's dead band: small actions do nothing, the bound is still reached, and the
//! relabelled hindsight actions are the commands that give the wanted motion through it.

use printing::curves::{CurveFamily, sample_curve_of};
use printing::env::Environment;
use printing::hindsight::{RelabelSettings, noisy_print, relabel};
use printing::reference::Plan;
use printing::residual::{ResidualConfig, ResidualEnv, apply_deadband, undo_deadband};
use printing::{EnvConfig, Observation, PrintingEnv};

fn task(deadband: f64) -> ResidualEnv {
    let mut cfg = EnvConfig::straight_line(0.05, 0.05).unwrap();
    cfg.height_m = 0.02;
    cfg.observation = Observation::Contact;
    let env = PrintingEnv::new(cfg).unwrap();
    let curve = sample_curve_of(&[CurveFamily::Smooth], 3, 0, 4e-3).curve;
    let steps = (3.0 * curve.length_m() / 0.002 / env.config().control_period_s) as usize;
    let env = env.with_target(curve, steps);
    let residual = ResidualConfig {
        deadband,
        ..ResidualConfig::default()
    };
    ResidualEnv::new(env, residual, Plan::default(), 1).unwrap()
}

#[test]
fn the_dead_band_zeroes_small_actions_and_keeps_the_bound() {
    let bounds = (-0.02, 0.02);
    assert_eq!(apply_deadband(0.0029, bounds, 0.15), 0.0);
    assert_eq!(apply_deadband(-0.0029, bounds, 0.15), 0.0);
    assert!((apply_deadband(0.02, bounds, 0.15) - 0.02).abs() < 1e-15);
    assert!((apply_deadband(-0.02, bounds, 0.15) + 0.02).abs() < 1e-15);
    // halfway between the band's edge and the bound gives half the bound
    let half = 0.02 * (0.15 + 0.85 * 0.5);
    assert!((apply_deadband(half, bounds, 0.15) - 0.01).abs() < 1e-15);
    // no band: the action itself
    assert_eq!(apply_deadband(0.0029, bounds, 0.0), 0.0029);
    // undo gives back a command that the band turns into the wanted action
    for &e in &[-0.02, -0.013, -1e-5, 0.0, 2e-4, 0.0071, 0.02] {
        let command = undo_deadband(e, bounds, 0.15);
        assert!(command.abs() <= 0.02 + 1e-15, "{e}: command {command}");
        assert!((apply_deadband(command, bounds, 0.15) - e).abs() < 1e-15);
    }
}

#[test]
fn an_action_inside_the_dead_band_prints_exactly_the_base() {
    let mut banded = task(0.15);
    let mut plain = task(0.0);
    let bounds = banded.action_bounds();
    let small: Vec<f64> = bounds.iter().map(|(_, hi)| 0.1 * hi).collect();
    let zero = vec![0.0; bounds.len()];
    for (env, action) in [(&mut banded, &small), (&mut plain, &zero)] {
        env.begin_evaluation();
        env.reset().unwrap();
        for _ in 0..40 {
            if env.step(action).unwrap().end.is_some() {
                break;
            }
        }
    }
    assert_eq!(banded.inner().printed(), plain.inner().printed());
    assert_eq!(banded.tracker().normal_offset_m, 0.0);
    // the same action without the band moves the nozzle off the base
    let mut moved = task(0.0);
    moved.begin_evaluation();
    moved.reset().unwrap();
    for _ in 0..40 {
        moved.step(&small).unwrap();
    }
    assert!(moved.tracker().normal_offset_m > 0.0);
}

#[test]
fn a_dead_band_outside_zero_to_one_is_refused_by_name() {
    for bad in [-0.1, 1.0, f64::NAN] {
        let cfg = ResidualConfig {
            deadband: bad,
            ..ResidualConfig::default()
        };
        let err = cfg.validate().unwrap_err().to_string();
        assert!(err.contains("residual.deadband"), "{bad}: {err}");
    }
    let mut env = task(0.0);
    assert!(env.set_deadband(1.5).is_err());
    assert_eq!(env.config().deadband, 0.0);
}

/// Relabelled through a dead band, a print is laid again as well as without one: the recorded
/// commands are the ones the band turns into the motion.
#[test]
fn hindsight_relabels_through_the_dead_band() {
    let settings = RelabelSettings {
        noise_std: 0.25,
        noise_correlation_s: 1.0,
        max_deviation_lags: 0.1,
    };
    let banded = task(0.15);
    let print = noisy_print(&banded, &settings, 3, &mut |_| vec![0.0, 0.0]).unwrap();
    let demo = relabel(&banded, &print, &settings, 3)
        .unwrap()
        .expect("the replay lays the print");
    assert!(
        demo.mean_deviation_m < 0.05 * demo.lag_m,
        "replayed to {} m, lag {} m",
        demo.mean_deviation_m,
        demo.lag_m
    );
    // a non-zero command is never inside the band
    for a in demo.actions.iter().flatten() {
        assert!(*a == 0.0 || a.abs() >= 0.15 - 1e-12, "command {a}");
    }
}
