//! Hindsight relabelling on the real simulator: a print taken as its own target is written
//! again by the relabelled residual actions.

use printing::curves::{CurveFamily, sample_curve_of};
use printing::hindsight::{RelabelSettings, invert_reference, noisy_print, relabel};
use printing::reference::Plan;
use printing::residual::{ResidualConfig, ResidualEnv};
use printing::{EnvConfig, Observation, PrintingEnv};

fn task(height_m: f64, family: CurveFamily) -> ResidualEnv {
    let mut cfg = EnvConfig::straight_line(0.05, 0.05).unwrap();
    cfg.height_m = height_m;
    cfg.observation = Observation::Contact;
    let env = PrintingEnv::new(cfg).unwrap();
    let curve = sample_curve_of(&[family], 3, 0, 4e-3).curve;
    let steps = (3.0 * curve.length_m() / 0.002 / env.config().control_period_s) as usize;
    let env = env.with_target(curve, steps);
    let residual = ResidualConfig {
        decision_steps: 5,
        ..ResidualConfig::default()
    };
    ResidualEnv::new(env, residual, Plan::default(), 1).unwrap()
}

/// The pretraining's defaults (`trainer::generalist::HindsightConfig`).
const SETTINGS: RelabelSettings = RelabelSettings {
    noise_std: 0.25,
    noise_correlation_s: 1.0,
    max_deviation_lags: 0.1,
};

#[test]
fn the_inversion_finds_the_plan_time_and_offset_of_a_goal() {
    let task = task(0.03, CurveFamily::Arc);
    let reference = task.reference();
    for &(tau, n) in &[(0.0, 0.0), (40.0, 3e-4), (333.3, -5e-4), (900.0, 1e-4)] {
        let (g, t) = reference.goal(tau);
        let goal = [g[0] - n * t[1], g[1] + n * t[0]];
        let (found_tau, found_n) = invert_reference(reference, goal, tau + 4.0);
        assert!(
            (found_tau - tau).abs() < 1e-6,
            "tau {tau}: found {found_tau}"
        );
        assert!((found_n - n).abs() < 1e-9, "n {n}: found {found_n}");
    }
}

/// Without noise the relabelled print (the base's own, which cuts its target's turns, so the
/// actions are not zero on it) is laid again to a fiftieth of the lag: the inversion and the
/// closed-loop replay reproduce the nozzle path up to the interpolation within a decision.
#[test]
fn the_base_print_relabelled_is_laid_again_to_a_fiftieth_of_the_lag() {
    let task = task(0.02, CurveFamily::Smooth);
    let quiet = RelabelSettings {
        noise_std: 0.0,
        ..SETTINGS
    };
    let print = noisy_print(&task, &quiet, 7, &mut |_| vec![0.0, 0.0]).unwrap();
    let demo = relabel(&task, &print, &quiet, 7)
        .unwrap()
        .expect("a demonstration");
    assert!(
        demo.mean_deviation_m < 0.02 * demo.lag_m,
        "{} of lag {}",
        demo.mean_deviation_m,
        demo.lag_m
    );
}

/// A print of the base plus noise, relabelled, is laid again by its relabelled actions (the
/// replay's deviation from it is a small fraction of the lag), at a low and a high nozzle; the
/// actions stay in their bounds; one seed gives one print.
#[test]
fn a_noisy_print_relabelled_as_its_own_target_is_laid_again() {
    for (h, family) in [(0.02, CurveFamily::Smooth), (0.05, CurveFamily::Arc)] {
        let task = task(h, family);
        let print = noisy_print(&task, &SETTINGS, 7, &mut |_| vec![0.0, 0.0]).unwrap();
        // the snapshot, then one position per control step, five to a decision
        assert_eq!(
            print.observations.len(),
            (print.nozzle_m.len() - 1).div_ceil(5)
        );
        let again = noisy_print(&task, &SETTINGS, 7, &mut |_| vec![0.0, 0.0]).unwrap();
        assert_eq!(print, again);
        let other = noisy_print(&task, &SETTINGS, 8, &mut |_| vec![0.0, 0.0]).unwrap();
        assert_ne!(print.printed_m, other.printed_m);
        let demo = relabel(&task, &print, &SETTINGS, 7)
            .unwrap()
            .expect("the replay lays the print");
        assert!(demo.actions.iter().flatten().all(|a| a.abs() <= 1.0));
        assert!(
            demo.actions.iter().flatten().any(|a| a.abs() > 0.1),
            "noise was relabelled"
        );
        assert_eq!(demo.observations.len(), demo.actions.len());
        assert!(
            demo.mean_deviation_m < 0.1 * demo.lag_m,
            "h {h}: {} of lag {}",
            demo.mean_deviation_m,
            demo.lag_m
        );
    }
}
