//! Determinism (bit-identical deposits, snapshot = restart) and robustness under 1000 random
//! bounded control sequences (no panic, no non-finite output, typed errors only).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use viscous_thread::{NozzlePose, SimError, SimParams, Simulation};

fn bits(sim: &Simulation) -> Vec<[u64; 4]> {
    sim.deposited()
        .iter()
        .map(|p| {
            [
                p.x_m.to_bits(),
                p.y_m.to_bits(),
                p.t_s.to_bits(),
                p.radius_m.to_bits(),
            ]
        })
        .collect()
}

fn wavy_run(sim: &mut Simulation) {
    for k in 0..200 {
        let v = [0.01 * (k as f64 * 0.1).sin(), 0.005, 0.0, 0.5, 0.0];
        sim.advance(v, 0.02).unwrap();
    }
}

#[test]
fn same_configuration_gives_a_bit_identical_deposit() {
    let run = || {
        let mut sim = Simulation::new(SimParams::ribe_2006(), NozzlePose::at_height(0.03)).unwrap();
        wavy_run(&mut sim);
        sim
    };
    let (a, b) = (run(), run());
    assert!(a.deposited_len() > 50, "{}", a.deposited_len());
    assert_eq!(bits(&a), bits(&b));
}

#[test]
fn snapshot_restores_the_whole_state() {
    let mut sim = Simulation::new(SimParams::ribe_2006(), NozzlePose::at_height(0.03)).unwrap();
    sim.advance([0.0; 5], 1.0).unwrap();
    let snapshot = sim.clone();
    wavy_run(&mut sim);
    let mut restored = snapshot.clone();
    wavy_run(&mut restored);
    assert_eq!(bits(&sim), bits(&restored));
    assert_eq!(sim.stats(), restored.stats());
    assert_eq!(snapshot.time_s(), 1.0);
}

#[test]
fn thousand_random_control_sequences_never_panic_or_go_non_finite() {
    // Stabilised starting states (as the trainer does), one per height.
    let bases: Vec<Simulation> = [0.02, 0.035]
        .iter()
        .map(|&h| {
            let mut s = Simulation::new(SimParams::ribe_2006(), NozzlePose::at_height(h)).unwrap();
            s.advance([0.0; 5], 2.0).unwrap();
            s
        })
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(20261214);
    let (mut completed, mut failed) = (0, 0);
    for run in 0..1000 {
        let mut sim = bases[run % bases.len()].clone();
        let steps = rng.random_range(20..60);
        let mut outcome = Ok(());
        for _ in 0..steps {
            // Bounded actions: |v_xy| ≤ 5 cm/s, |v_z| ≤ 2 cm/s, |ω| ≤ 2 rad/s, 0.01 s each.
            let v = [
                rng.random_range(-0.05..0.05),
                rng.random_range(-0.05..0.05),
                rng.random_range(-0.02..0.02),
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
            ];
            // Every tenth run also drives the nozzle down into the plate: a typed error.
            let v = if run % 10 == 9 {
                [v[0], v[1], -0.5, v[3], v[4]]
            } else {
                v
            };
            outcome = sim.advance(v, 0.01);
            if outcome.is_err() {
                break;
            }
        }
        let finite = sim
            .deposited()
            .iter()
            .all(|p| p.x_m.is_finite() && p.y_m.is_finite() && p.radius_m.is_finite())
            && sim
                .vertices()
                .iter()
                .all(|v| v.x_m.iter().chain(&v.v_m_s).all(|c| c.is_finite()))
            && sim
                .contact()
                .is_none_or(|c| c.x_m.is_finite() && c.y_m.is_finite());
        assert!(finite, "run {run}: non-finite output");
        match outcome {
            Ok(()) => completed += 1,
            Err(
                SimError::InvalidPose { .. }
                | SimError::NoConvergence { .. }
                | SimError::Breakup { .. }
                | SimError::TooManyVertices { .. }
                | SimError::UnderResolved { .. }
                | SimError::NotSlender { .. }
                | SimError::NonFinite { .. },
            ) => failed += 1,
            Err(e) => panic!("run {run}: unexpected error {e}"),
        }
    }
    println!("random controls: {completed} completed, {failed} typed errors");
    assert_eq!(completed + failed, 1000);
    assert!(failed >= 100, "the nozzle crashes must end in typed errors");
}

#[test]
fn deposited_curve_only_grows_and_never_moves() {
    // On a still plate each read of the deposit extends the previous one unchanged.
    let mut sim = Simulation::new(SimParams::ribe_2006(), NozzlePose::at_height(0.04)).unwrap();
    let mut previous = bits(&sim);
    let mut changed = 0;
    for k in 0..300 {
        let v = [
            0.008 * (k as f64 * 0.05).cos(),
            0.008 * (k as f64 * 0.05).sin(),
            0.0,
            0.0,
            0.0,
        ];
        sim.advance(v, 0.01).unwrap();
        let now = bits(&sim);
        assert!(now.len() >= previous.len());
        if now[..previous.len()] != previous[..] {
            changed += 1;
        }
        previous = now;
    }
    assert_eq!(changed, 0, "{changed} reads rewrote earlier points");
    // The running printed length equals the polyline's arc length.
    let d = sim.deposited();
    let arc: f64 = d
        .windows(2)
        .map(|w| (w[1].x_m - w[0].x_m).hypot(w[1].y_m - w[0].y_m))
        .sum();
    assert!(
        (sim.printed_length_m() - arc).abs() < 1e-12 * arc.max(1.0),
        "{} vs {arc}",
        sim.printed_length_m()
    );
    assert!(arc > 0.0);
}

#[test]
fn exhausted_step_budget_is_a_typed_error_not_a_hang() {
    let mut p = SimParams::ribe_2006();
    p.numerics.max_steps_per_s = 10.0;
    let mut sim = Simulation::new(p, NozzlePose::at_height(0.03)).unwrap();
    match sim.advance([0.0; 5], 5.0) {
        Err(SimError::NoConvergence { cause, .. }) => assert!(cause.contains("budget"), "{cause}"),
        other => panic!("expected a budget error, got {other:?}"),
    }
    // Bad input is refused with the field named.
    match sim.advance([f64::NAN, 0.0, 0.0, 0.0, 0.0], 0.1) {
        Err(SimError::InvalidParameter { field, .. }) => assert_eq!(field, "velocity[0]"),
        other => panic!("{other:?}"),
    }
    match Simulation::new(SimParams::ribe_2006(), NozzlePose::at_height(-1.0)) {
        Err(SimError::InvalidParameter { field, .. }) => assert_eq!(field, "initial_pose"),
        other => panic!("{:?}", other.map(|_| ())),
    }
}
