//! Behind a nozzle moving straight over a plate at rest the thread lays on the nozzle's own
//! line: the set-up is its own mirror image about that line, so the steady lag has no lateral
//! part. The contact at the lead-in's snapshot sits a little to the side all the same (40 µm at
//! 2 cm: the phase of the thread's residual wobble), and a target is placed at that contact, so
//! a nozzle kept on the lead-in's line lays the target's line that far beside it. This is why no
//! controller on the snapshot's lag beats another on a straight line at 2 cm by more than a
//! hair (BENCHMARKS.md "The lateral lag at the snapshot").

use printing::baselines::{self, Baseline};
use printing::{EnvConfig, PrintingEnv};

#[test]
fn behind_a_nozzle_moving_straight_the_thread_lays_on_the_nozzles_line() {
    let mut cfg = EnvConfig::straight_line(0.05, 0.05).unwrap();
    cfg.height_m = 0.02;
    let env = PrintingEnv::new(cfg).unwrap();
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
