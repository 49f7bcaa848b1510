//! The contact observation's mirror ([`printing::residual::ContactMirror`]) against the
//! physics: the mirror image of a target, printed by the mirrored actions, gives the mirrored
//! observations and the mirrored trace. The thread starts without the simulator's seeded
//! asymmetries (its initial offset and the nozzle's jitter), so it is its own mirror image.

use pattern::Polyline;
use printing::env::Environment;
use printing::reference::Plan;
use printing::residual::{ResidualConfig, ResidualEnv};
use printing::{EnvConfig, Observation, PrintingEnv};

/// An arc of radius 8 mm turning 1.5 rad from the origin along +x, to the left (`side` 1) or
/// to the right (−1): each is the other's mirror image across the x axis.
fn arc(side: f64) -> Polyline {
    let radius_m = 8e-3;
    let points = (0..=60)
        .map(|i| {
            let theta = 1.5 * i as f64 / 60.0;
            [
                radius_m * theta.sin(),
                side * radius_m * (1.0 - theta.cos()),
            ]
        })
        .collect();
    Polyline::new(points).unwrap()
}

fn task(thread: &PrintingEnv, side: f64) -> ResidualEnv {
    let target = arc(side);
    let steps = (3.0 * target.length_m() / 0.002 / thread.config().control_period_s) as usize;
    let mut env = ResidualEnv::new(
        thread.with_target(target, steps),
        ResidualConfig::default(),
        Plan::default(),
        1,
    )
    .unwrap();
    env.begin_evaluation();
    env
}

#[test]
fn the_mirrored_target_printed_by_mirrored_actions_is_observed_mirrored() {
    let mut cfg = EnvConfig::straight_line(0.05, 0.05).unwrap();
    cfg.height_m = 0.02;
    cfg.observation = Observation::Contact;
    // no seeded asymmetry: the thread hangs in the vertical plane of the lead-in's motion
    cfg.sim.numerics.initial_offset_radii = 0.0;
    cfg.sim.numerics.nozzle_jitter_rel = 0.0;
    cfg.lead_in_speed_m_s = Some(0.004);
    let thread = PrintingEnv::new(cfg).unwrap();
    let (mut left, mut right) = (task(&thread, 1.0), task(&thread, -1.0));
    let mirror = left
        .contact_mirror()
        .expect("the contact observation has a mirror");
    let bounds = left.action_bounds();
    let (mut seen_left, mut seen_right) = (left.reset().unwrap(), right.reset().unwrap());
    // the largest difference of an observation entry from its mirror image's
    let mut worst = 0.0f64;
    let mut decisions = 0;
    for k in 0..60 {
        // an action that is not its own mirror image
        let action: Vec<f64> = bounds
            .iter()
            .enumerate()
            .map(|(i, (_, hi))| hi * (0.6 * ((k + 3 * i) as f64 * 0.37).sin()))
            .collect();
        let mut mirrored_action = action.clone();
        mirror.action(&mut mirrored_action);
        mirror.observation(&mut seen_left);
        for (a, b) in seen_left.iter().zip(&seen_right) {
            worst = worst.max((a - b).abs());
        }
        let (l, r) = (
            left.step(&action).unwrap(),
            right.step(&mirrored_action).unwrap(),
        );
        assert_eq!(l.end, r.end, "decision {k}");
        decisions += 1;
        if l.end.is_some() {
            break;
        }
        (seen_left, seen_right) = (l.obs, r.obs);
    }
    assert!(decisions > 40, "only {decisions} decisions");
    // reflection changes the sign of lateral values, and the simulator's arithmetic keeps
    // exact negatives exact: nothing in it has a handedness, so the images agree bit for bit
    assert_eq!(worst, 0.0, "an observation differs from its mirror image");
    let (laid_left, laid_right) = (left.inner().printed(), right.inner().printed());
    assert_eq!(laid_left.len(), laid_right.len());
    for (a, b) in laid_left.iter().zip(laid_right) {
        assert_eq!([a[0], -a[1]], *b, "the traces are not mirror images");
    }
    // and the prints did turn: a mirror image of a straight line would prove nothing
    let side_m = laid_left
        .iter()
        .map(|p| p[1] - laid_left[0][1])
        .fold(0.0, f64::max);
    assert!(side_m > 1e-3, "the left print turned only {side_m} m");
}
