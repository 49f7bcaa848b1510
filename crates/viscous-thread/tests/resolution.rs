//! Resolution: the default numerics converge (a run against its own 2× finer numerics), a
//! deposit laid too coarsely is refused with a typed error that names what to set, the
//! deposit measures are exact on a known curve, and the nozzle jitter is seeded.

use std::f64::consts::PI;

use viscous_thread::resolution::{CONVERGENCE_TOLERANCE, convergence_study, measure_deposit};
use viscous_thread::{DepositedPoint, NozzlePose, SimError, SimParams, Simulation};

#[test]
fn default_numerics_converge_at_2_cm_for_the_reference_oil() {
    // Laying speed, radius of gyration and turning frequency over 8–12 s, default against 2×
    // finer numerics (BENCHMARKS.md "Convergence" has the whole table).
    let study = convergence_study(&SimParams::ribe_2006(), 0.02, 12.0, 8.0);
    let diffs = study
        .relative_differences
        .unwrap_or_else(|| panic!("both runs measure a deposit: {study:?}"));
    for (name, d) in ["laying speed", "radius of gyration", "turning frequency"]
        .iter()
        .zip(diffs)
    {
        assert!(
            d <= CONVERGENCE_TOLERANCE,
            "{name} differs by {:.1}% from the 2x finer run",
            d * 100.0
        );
    }
    assert!(study.converged());
    // The finer run really is finer: more vertices in the solve.
    assert!(study.finer.mean_vertices > 1.5 * study.given.mean_vertices);
}

#[test]
fn a_deposit_laid_too_coarsely_is_refused_naming_the_numerics_to_refine() {
    // Edges up to 4 mm long (however thin the thread), near the plate up to 3 rad of bend or
    // 20 radii: the 2 mm coil on the plate is laid a few points a turn, aliased.
    let mut p = SimParams::ribe_2006();
    p.numerics.max_edge_m = Some(4e-3);
    p.numerics.far_edge_radii = 1e3;
    p.numerics.max_turn_rad = 3.0;
    p.numerics.near_edge_radii = 20.0;
    let mut sim = Simulation::new(p, NozzlePose::at_height(0.05)).unwrap();
    let err = sim.advance([0.0; 5], 8.0).unwrap_err();
    assert!(
        matches!(err, SimError::UnderResolved { .. }),
        "expected UnderResolved, got {err}"
    );
    let message = err.to_string();
    for field in [
        "numerics.max_deposit_turn_rad = 1",
        "numerics.max_edge_m (now 4e-3 m)",
        "numerics.max_turn_rad (now 3)",
        "numerics.near_edge_radii (now 20)",
        "numerics.resolve_deposit_bend true",
        "numerics.min_edge_m",
    ] {
        assert!(message.contains(field), "{message}");
    }
    // The same run with the defaults is not refused.
    let mut sim = Simulation::new(SimParams::ribe_2006(), NozzlePose::at_height(0.05)).unwrap();
    sim.advance([0.0; 5], 8.0).unwrap();
}

#[test]
fn a_numerical_neck_without_surface_tension_is_refused_as_under_resolved() {
    // The seed fluid falling 10 cm without surface tension: with the default numerics a neck
    // thins below 2% of the nozzle radius in the start-up transient. Without capillarity a
    // viscous thread cannot pinch off in finite time, so this is the numerics, and the run
    // says so (the 2x finer run goes on: BENCHMARKS.md "Convergence"). The deposit is resolved
    // (`resolve_deposit_bend`): without it the run is refused earlier, as aliased.
    // 10 cm is 7 gravitational-viscous lengths of this fluid: the height check is turned off
    // here so that the run reaches the neck.
    let mut p = SimParams::seed_5pas();
    p.numerics.resolve_deposit_bend = true;
    p.numerics.inertial_height_lengths = 1e9;
    p.surface_tension = false;
    let mut sim = Simulation::new(p, NozzlePose::at_height(0.10)).unwrap();
    let err = sim.advance([0.0; 5], 2.0).unwrap_err();
    assert!(
        matches!(err, SimError::UnderResolved { .. }),
        "expected UnderResolved, got {err}"
    );
    let message = err.to_string();
    for needle in [
        "without surface tension",
        "numerics.deformation_per_step (now 0.1)",
        "numerics.max_edge_m",
        "numerics.emit_edge_m",
    ] {
        assert!(message.contains(needle), "{message}");
    }
    // With surface tension the same neck is a capillary pinch-off.
    p.surface_tension = true;
    let mut sim = Simulation::new(p, NozzlePose::at_height(0.10)).unwrap();
    let err = sim.advance([0.0; 5], 2.0).unwrap_err();
    assert!(matches!(err, SimError::Breakup { .. }), "got {err}");
}

#[test]
fn above_one_gravitational_viscous_length_coarse_numerics_are_refused_and_4x_finer_ones_run() {
    // The reference oil 12.5 cm up is 1.24 (ν²/g)^(1/3): the default numerics lay another
    // coiling state than finer ones there (BENCHMARKS.md "Convergence"), so they are refused
    // before the first step, naming every field to set and its bound.
    let p = SimParams::ribe_2006();
    assert!((p.viscous_gravity_length_m() - 0.1006).abs() < 5e-4);
    let err = Simulation::new(p, NozzlePose::at_height(0.125)).unwrap_err();
    let SimError::UnderResolved { t_s, .. } = err else {
        panic!("expected UnderResolved, got {err}");
    };
    assert_eq!(t_s, 0.0);
    let message = err.to_string();
    for needle in [
        "1.24 gravitational-viscous lengths",
        "numerics.deformation_per_step <= 2.5e-2 (now 1e-1)",
        "numerics.max_edge_m <= 5.1e-4",
        "numerics.emit_edge_m <=",
        "numerics.far_edge_radii <= 3",
        "numerics.near_edge_radii <= 0.175",
        "numerics.max_turn_rad <= 0.0375",
        "numerics.dt_max_s <= 2.5e-3",
        "SimParams::refined(4.0)",
        "about 16x as long",
        "numerics.inertial_height_lengths",
    ] {
        assert!(message.contains(needle), "{needle} not in: {message}");
    }
    // 2x finer is still refused; 4x finer runs, and so do the defaults one length up.
    assert!(Simulation::new(p.refined(2.0), NozzlePose::at_height(0.125)).is_err());
    assert!((p.refined(4.0).fineness() - 4.0).abs() < 1e-9);
    let mut sim = Simulation::new(p.refined(4.0), NozzlePose::at_height(0.125)).unwrap();
    sim.advance([0.0; 5], 0.2).unwrap();
    Simulation::new(p, NozzlePose::at_height(0.10)).unwrap();
    // The check can be turned off, for a run that is knowingly not converged.
    let mut unchecked = p;
    unchecked.numerics.inertial_height_lengths = 2.0;
    Simulation::new(unchecked, NozzlePose::at_height(0.125)).unwrap();
}

#[test]
fn a_nozzle_rising_above_one_gravitational_viscous_length_is_refused_there() {
    let p = SimParams::ribe_2006();
    let mut sim = Simulation::new(p, NozzlePose::at_height(0.099)).unwrap();
    // Up at 1 cm/s for 0.2 s: 10.1 cm, just above the 10.06 cm length.
    sim.advance([0.0, 0.0, 0.01, 0.0, 0.0], 0.2).unwrap();
    let err = sim.advance([0.0; 5], 0.01).unwrap_err();
    let SimError::UnderResolved { t_s, .. } = err else {
        panic!("expected UnderResolved, got {err}");
    };
    assert!((t_s - 0.2).abs() < 1e-9, "refused at {t_s} s");
}

#[test]
fn a_heap_that_is_not_a_thread_is_refused() {
    // The seed fluid 5 mm up with surface tension: capillarity holds the fluid in a heap
    // thicker than a quarter of the height, outside the thin-thread model.
    let mut sim = Simulation::new(SimParams::seed_5pas(), NozzlePose::at_height(0.005)).unwrap();
    let err = sim.advance([0.0; 5], 3.0).unwrap_err();
    let SimError::NotSlender {
        radius_m, height_m, ..
    } = err
    else {
        panic!("expected NotSlender, got {err}");
    };
    assert_eq!(height_m, 0.005);
    assert!(radius_m > 0.25 * height_m);
    assert!(err.to_string().contains("raise the nozzle"), "{err}");
}

#[test]
fn refined_divides_every_length_and_step_by_the_factor() {
    let p = SimParams::seed_5pas();
    let f = p.refined(2.0);
    assert_eq!(f.emit_edge_m(), p.emit_edge_m() / 2.0);
    assert_eq!(f.max_edge_m(), p.max_edge_m() / 2.0);
    assert_eq!(f.min_edge_m(), p.min_edge_m() / 2.0);
    assert_eq!(f.numerics.near_edge_radii, p.numerics.near_edge_radii / 2.0);
    assert_eq!(f.numerics.far_edge_radii, p.numerics.far_edge_radii / 2.0);
    assert_eq!(f.fineness(), 2.0);
    assert_eq!(f.numerics.max_turn_rad, p.numerics.max_turn_rad / 2.0);
    assert_eq!(
        f.numerics.deformation_per_step,
        p.numerics.deformation_per_step / 2.0
    );
    assert_eq!(f.numerics.dt_max_s, p.numerics.dt_max_s / 2.0);
    assert_eq!(f.fluid, p.fluid);
    assert_eq!(f.nozzle, p.nozzle);
    f.validate().unwrap();
}

#[test]
fn deposit_measures_are_exact_on_a_uniform_circle() {
    // R = 2 mm at 1.5 turns/s, 2000 points over 4 s (six whole turns).
    let (r, omega) = (2e-3, 3.0 * PI);
    let pts: Vec<DepositedPoint> = (0..=2000)
        .map(|k| {
            let t = 4.0 * k as f64 / 2000.0;
            DepositedPoint {
                x_m: r * (omega * t).cos(),
                y_m: r * (omega * t).sin(),
                t_s: t,
                radius_m: 1e-4,
            }
        })
        .collect();
    let m = measure_deposit(&pts, 0.0).unwrap();
    // Chords and turning angles of a polygon: exact up to O((Ω dt)²) ≈ 4e-4.
    assert!(((m.laying_speed_m_s - omega * r) / (omega * r)).abs() < 1e-3);
    assert!(((m.radius_of_gyration_m - r) / r).abs() < 1e-3);
    let f = omega / (2.0 * PI);
    assert!(((m.turning_frequency_hz - f) / f).abs() < 1e-3);
    assert!((m.median_turn_rad - omega * 4.0 / 2000.0).abs() < 1e-9);
    assert!(measure_deposit(&pts[..5], 0.0).is_none());
}

fn deposit_after(p: SimParams, seconds: f64) -> Vec<DepositedPoint> {
    let mut sim = Simulation::new(p, NozzlePose::at_height(0.03)).unwrap();
    sim.advance([0.0; 5], seconds).unwrap();
    sim.deposited()
}

#[test]
fn the_nozzle_jitter_is_seeded() {
    let p = SimParams::ribe_2006();
    assert!(p.numerics.nozzle_jitter_rel > 0.0, "on by default");
    let a = deposit_after(p, 3.0);
    assert_eq!(a, deposit_after(p, 3.0), "same seed, same run");
    let mut other_seed = p;
    other_seed.numerics.jitter_seed = 7;
    assert_ne!(a, deposit_after(other_seed, 3.0), "the seed matters");
    // Without jitter the seed plays no part.
    let mut still = p;
    still.numerics.nozzle_jitter_rel = 0.0;
    let mut still_other_seed = still;
    still_other_seed.numerics.jitter_seed = 7;
    assert_eq!(
        deposit_after(still, 3.0),
        deposit_after(still_other_seed, 3.0)
    );
}

#[test]
fn the_steady_deposit_of_a_still_nozzle_is_a_coil_laid_at_omega_r() {
    // The reference oil at 2 and 5 cm coils (Ribe 2006); a steady coil lays thread at
    // U_c = Omega R (kinematics) and, steady, lays the volume it is fed: U_c pi a1^2 = Q
    // (both within the 5% the measures agree to); the higher nozzle lays faster (the thread
    // falls further: BENCHMARKS.md's U_c column rises with height).
    let low = viscous_thread::resolution::steady_deposit(SimParams::ribe_2006(), 0.02)
        .expect("the oil coils at 2 cm");
    let high = viscous_thread::resolution::steady_deposit(SimParams::ribe_2006(), 0.05)
        .expect("the oil coils at 5 cm");
    for d in [&low, &high] {
        assert!(d.coiling, "a clean coil: {d:?}");
        let omega_r = 2.0 * PI * d.frequency_hz * d.coil_radius_m;
        assert!(
            (omega_r - d.laying_speed_m_s).abs() <= 0.05 * d.laying_speed_m_s,
            "U_c {} m/s against Omega R {omega_r} m/s",
            d.laying_speed_m_s
        );
        let q = SimParams::ribe_2006().nozzle.flow_rate_m3_s;
        let laid = d.laying_speed_m_s * PI * d.thread_radius_m.powi(2);
        assert!(
            (laid - q).abs() <= 0.05 * q,
            "laid {laid} m^3/s against the flow rate {q} m^3/s"
        );
    }
    assert!(high.laying_speed_m_s > low.laying_speed_m_s);
}
