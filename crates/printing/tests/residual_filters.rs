//! The residual's action filters. The dead band: small actions do nothing, the bound is still
//! reached. The smoothing: an exponential filter across decisions whose state is the last
//! applied residual (the observation's last action), off at 0. Both are refused outside
//! [0, 1), and the relabelled hindsight actions are the commands that give the wanted motion
//! through them.

use printing::curves::{CurveFamily, sample_curve_of};
use printing::env::Environment;
use printing::hindsight::{RelabelSettings, noisy_print, relabel};
use printing::reference::Plan;
use printing::residual::{
    ResidualConfig, ResidualEnv, apply_deadband, undo_deadband, undo_smoothing,
};
use printing::{EnvConfig, Observation, PrintingEnv};

fn task(deadband: f64) -> ResidualEnv {
    filtered_task(deadband, 0.0)
}

fn smoothed_task(smoothing: f64) -> ResidualEnv {
    filtered_task(0.0, smoothing)
}

fn filtered_task(deadband: f64, smoothing: f64) -> ResidualEnv {
    let mut cfg = EnvConfig::straight_line(0.05, 0.05).unwrap();
    cfg.height_m = 0.02;
    cfg.observation = Observation::Contact;
    let env = PrintingEnv::new(cfg).unwrap();
    let curve = sample_curve_of(&[CurveFamily::Smooth], 3, 0, 4e-3).curve;
    let steps = (3.0 * curve.length_m() / 0.002 / env.config().control_period_s) as usize;
    let env = env.with_target(curve, steps);
    let residual = ResidualConfig {
        deadband,
        smoothing,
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

/// Relabelled through a dead band or a smoothing, a print is laid again as well as without
/// one: the recorded commands are the ones the filter turns into the motion.
#[test]
fn hindsight_relabels_through_the_dead_band_and_the_smoothing() {
    let settings = RelabelSettings {
        noise_std: 0.25,
        noise_correlation_s: 1.0,
        max_deviation_lags: 0.1,
    };
    for (deadband, smoothing) in [(0.15, 0.0), (0.0, 0.5)] {
        let filtered = filtered_task(deadband, smoothing);
        let print = noisy_print(&filtered, &settings, 3, &mut |_| vec![0.0, 0.0]).unwrap();
        let demo = relabel(&filtered, &print, &settings, 3)
            .unwrap()
            .expect("the replay lays the print");
        assert!(
            demo.mean_deviation_m < 0.05 * demo.lag_m,
            "band {deadband}, smoothing {smoothing}: replayed to {} m, lag {} m",
            demo.mean_deviation_m,
            demo.lag_m
        );
        if smoothing == 0.0 {
            // a non-zero command is never inside the band
            for a in demo.actions.iter().flatten() {
                assert!(*a == 0.0 || a.abs() >= deadband - 1e-12, "command {a}");
            }
        }
    }
}

#[test]
fn the_applied_residual_is_the_exponential_filter_of_the_actions() {
    let mut env = smoothed_task(0.5);
    let bounds = env.action_bounds();
    let hi: Vec<f64> = bounds.iter().map(|b| b.1).collect();
    env.begin_evaluation();
    env.reset().unwrap();
    assert_eq!(env.last_residual(), &[0.0, 0.0]);
    let full: Vec<f64> = hi.clone();
    env.step(&full).unwrap();
    // half the first action, then three quarters, then seven eighths
    for (k, share) in [0.5, 0.75, 0.875].iter().enumerate() {
        if k > 0 {
            env.step(&full).unwrap();
        }
        for (applied, bound) in env.last_residual().iter().zip(&hi) {
            assert!(
                (applied - share * bound).abs() < 1e-15 * bound.abs().max(1.0),
                "decision {k}: {applied} for {share} of {bound}"
            );
        }
    }
    // a zero action halves what is left
    let before = env.last_residual().to_vec();
    env.step(&[0.0, 0.0]).unwrap();
    for (now, was) in env.last_residual().iter().zip(&before) {
        assert!((now - 0.5 * was).abs() < 1e-15, "{now} after {was}");
    }
    // undo gives the action that the filter turns into the wanted residual
    let wanted = 0.3 * hi[0];
    let last = env.last_residual()[0];
    let command = undo_smoothing(wanted, last, bounds[0], 0.5);
    assert!((0.5 * last + 0.5 * command - wanted).abs() < 1e-15);
}

#[test]
fn no_smoothing_applies_each_action_as_it_is() {
    let mut env = smoothed_task(0.0);
    let bounds = env.action_bounds();
    env.begin_evaluation();
    env.reset().unwrap();
    let a = [0.7 * bounds[0].1, -0.2 * bounds[1].1];
    env.step(&a).unwrap();
    let b = [-0.1 * bounds[0].1, 0.4 * bounds[1].1];
    env.step(&b).unwrap();
    assert_eq!(env.last_residual(), &b);
}

#[test]
fn a_smoothing_outside_zero_to_one_is_refused_by_name() {
    for bad in [-0.1, 1.0, f64::INFINITY, f64::NAN] {
        let cfg = ResidualConfig {
            smoothing: bad,
            ..ResidualConfig::default()
        };
        let err = cfg.validate().unwrap_err().to_string();
        assert!(err.contains("residual.smoothing"), "{bad}: {err}");
    }
    let mut env = smoothed_task(0.0);
    assert!(env.set_smoothing(1.0).is_err());
    assert_eq!(env.config().smoothing, 0.0);
    env.set_smoothing(0.5).unwrap();
    assert_eq!(env.config().smoothing, 0.5);
}

/// Relabelling inverts the smoothing: the same print relabelled through a smoothed task and
/// through a plain one gives commands that, passed through the filter, are the plain task's
/// commands (both replays then make the same motion). Compared up to the first command at its
/// bound (the end of the print, where the carrot's progress is held at its limit and the
/// inversion must clamp), which must come after most of the print.
#[test]
fn relabelled_commands_through_the_smoothing_filter_to_the_plain_ones() {
    let settings = RelabelSettings {
        noise_std: 0.25,
        noise_correlation_s: 1.0,
        max_deviation_lags: 0.1,
    };
    let smoothing = 0.3;
    let plain = smoothed_task(0.0);
    let smoothed = smoothed_task(smoothing);
    let print = noisy_print(&plain, &settings, 3, &mut |_| vec![0.0, 0.0]).unwrap();
    let want = relabel(&plain, &print, &settings, 3)
        .unwrap()
        .expect("plain replay");
    let got = relabel(&smoothed, &print, &settings, 3)
        .unwrap()
        .expect("smoothed replay");
    assert_eq!(want.actions.len(), got.actions.len());
    let at_bound = |a: &[f64]| a.iter().any(|x| x.abs() >= 1.0 - 1e-12);
    let mut last = [0.0, 0.0];
    let mut compared = 0;
    for (k, (w, g)) in want.actions.iter().zip(&got.actions).enumerate() {
        if at_bound(w) || at_bound(g) {
            break;
        }
        for i in 0..2 {
            last[i] = smoothing * last[i] + (1.0 - smoothing) * g[i];
            assert!(
                (last[i] - w[i]).abs() < 1e-9,
                "decision {k}, action {i}: filtered {} against {}",
                last[i],
                w[i]
            );
        }
        compared += 1;
    }
    assert!(
        compared >= 9 * want.actions.len() / 10,
        "only {compared} of {} decisions before a bound",
        want.actions.len()
    );
}
