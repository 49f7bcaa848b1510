//! Validation against exact laws of viscous threads (physics.md §2.1): Trouton stretching,
//! viscous cantilever, twist torque, objectivity (rigid motion dissipates nothing) and the
//! volume balance of a running simulation.

use std::f64::consts::PI;
use viscous_thread::{NozzlePose, SimParams, Simulation, ThreadSpec};

/// A slow, quasi-static fluid without surface tension (the laws below ignore it).
fn quasi_static_params(viscosity_pa_s: f64) -> SimParams {
    let mut p = SimParams::ribe_2006();
    p.fluid.viscosity_pa_s = viscosity_pa_s;
    p.surface_tension = false;
    p
}

#[test]
fn hanging_thread_tip_speed_is_trouton() {
    // Vertical cylinder, clamped at the top, free bottom: v_tip = ρ g L² / (6μ).
    let (mu, l, a, n) = (1000.0, 0.05, 1e-3, 50);
    let p = quasi_static_params(mu);
    let dl = l / n as f64;
    // Two clamped vertices at z = L + dl and z = L, then n free edges down to z = 0.
    let points: Vec<[f64; 3]> = (0..=n + 1)
        .map(|i| [0.0, 0.0, l + dl - i as f64 * dl])
        .collect();
    let spec = ThreadSpec {
        radii_m: vec![a; n + 1],
        points_m: points,
        fixed_vertices: vec![0, 1],
        fixed_spins: vec![0],
        ..Default::default()
    };
    let mut sim = Simulation::from_thread(p, &spec).unwrap();
    // Relaxation time ρL²/(3μ) ≈ 8e-4 s: 25 of them.
    for _ in 0..200 {
        sim.step_dt(1e-4).unwrap();
    }
    let tip = sim.vertices().last().unwrap().v_m_s[2];
    let expected = p.fluid.density_kg_m3 * p.gravity_m_s2 * l * l / (6.0 * mu);
    let err = (-tip - expected).abs() / expected;
    println!(
        "Trouton tip speed {:.6e} m/s, expected {expected:.6e}, error {:.3}%",
        -tip,
        err * 100.0
    );
    assert!(
        err < 0.02,
        "tip speed {} vs {expected} ({:.2}%)",
        -tip,
        err * 100.0
    );
}

#[test]
fn viscous_cantilever_tip_velocity() {
    // Horizontal, clamped at x = 0, uniform weight: v_tip = ρ g L⁴ / (6 μ a²).
    let (mu, l, a, n) = (1e4, 0.01, 1e-3, 100);
    let p = quasi_static_params(mu);
    let dl = l / n as f64;
    let points: Vec<[f64; 3]> = (0..=n + 1)
        .map(|i| [(i as f64 - 1.0) * dl, 0.0, 0.0])
        .collect();
    let spec = ThreadSpec {
        radii_m: vec![a; n + 1],
        points_m: points,
        fixed_vertices: vec![0, 1],
        fixed_spins: vec![0],
        ..Default::default()
    };
    let mut sim = Simulation::from_thread(p, &spec).unwrap();
    // Bending relaxation time ≈ 1e-4 s; the tip moves ~1.6 µm in this time.
    for _ in 0..100 {
        sim.step_dt(1e-5).unwrap();
    }
    let tip = sim.vertices().last().unwrap().v_m_s[2];
    let expected = p.fluid.density_kg_m3 * p.gravity_m_s2 * l.powi(4) / (6.0 * mu * a * a);
    let err = (-tip - expected).abs() / expected;
    println!(
        "cantilever tip velocity {:.6e} m/s, expected {expected:.6e}, error {:.3}%",
        -tip,
        err * 100.0
    );
    assert!(
        err < 0.05,
        "tip velocity {} vs {expected} ({:.2}%)",
        -tip,
        err * 100.0
    );
}

#[test]
fn twist_torque_is_mu_j_omega_over_l() {
    // Straight rod, one end clamped, the other spun at ω: torque μ J ω / L, J = π a⁴ / 2.
    let (mu, l, a, n, omega) = (10.0, 0.01, 1e-3, 100, 2.0);
    let p = quasi_static_params(mu);
    let dl = l / n as f64;
    let points: Vec<[f64; 3]> = (0..=n).map(|i| [i as f64 * dl, 0.0, 0.0]).collect();
    let mut spins = vec![0.0; n];
    spins[n - 1] = omega;
    let spec = ThreadSpec {
        radii_m: vec![a; n],
        points_m: points,
        spins_rad_s: spins,
        fixed_vertices: (0..=n).collect(),
        fixed_spins: vec![0, n - 1],
        ..Default::default()
    };
    let mut p_no_gravity = p;
    p_no_gravity.gravity_m_s2 = 0.0;
    let mut sim = Simulation::from_thread(p_no_gravity, &spec).unwrap();
    for _ in 0..5 {
        sim.step_dt(1e-2).unwrap();
    }
    let forces = sim.viscous_forces();
    let torque = -forces[4 * (n - 1) + 3];
    let expected = mu * PI * a.powi(4) / 2.0 * omega / l;
    let err = (torque - expected).abs() / expected;
    println!(
        "twist torque {torque:.6e} N·m, expected {expected:.6e}, error {:.3}%",
        err * 100.0
    );
    assert!(
        err < 0.02,
        "torque {torque} vs {expected} ({:.2}%)",
        err * 100.0
    );
    // The interior spins are the linear (quasi-static) profile.
    let spins = sim.edge_spins();
    assert!(
        (spins[n / 2] - omega * 0.5).abs() < 0.02 * omega,
        "{}",
        spins[n / 2]
    );
}

#[test]
fn rigid_motion_produces_no_viscous_force() {
    // A helix translated and rotated rigidly: every viscous rate vanishes.
    let n = 40;
    let points: Vec<[f64; 3]> = (0..n)
        .map(|i| {
            let s = i as f64 * 0.25;
            [5e-3 * s.cos(), 5e-3 * s.sin(), 1e-3 * s]
        })
        .collect();
    let omega = [0.3, -0.7, 1.1];
    let v0 = [0.01, 0.02, -0.03];
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let velocities: Vec<[f64; 3]> = points
        .iter()
        .map(|&x| {
            let w = cross(omega, x);
            [v0[0] + w[0], v0[1] + w[1], v0[2] + w[2]]
        })
        .collect();
    let spins: Vec<f64> = (0..n - 1)
        .map(|e| {
            let d: Vec<f64> = (0..3).map(|k| points[e + 1][k] - points[e][k]).collect();
            let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            (omega[0] * d[0] + omega[1] * d[1] + omega[2] * d[2]) / len
        })
        .collect();
    let p = quasi_static_params(97.0);
    let rigid = ThreadSpec {
        points_m: points.clone(),
        velocities_m_s: velocities.clone(),
        radii_m: vec![2e-4; n - 1],
        spins_rad_s: spins.clone(),
        ..Default::default()
    };
    let f_rigid = Simulation::from_thread(p, &rigid).unwrap().viscous_forces();
    // Reference: the same motion without the spin (the frame no longer co-rotates) and with
    // a shear added, which must dissipate.
    let deforming = ThreadSpec {
        velocities_m_s: velocities
            .iter()
            .zip(&points)
            .map(|(v, x)| [v[0] + 2.0 * x[2], v[1], v[2]])
            .collect(),
        spins_rad_s: vec![0.0; n - 1],
        ..rigid.clone()
    };
    let f_def = Simulation::from_thread(p, &deforming)
        .unwrap()
        .viscous_forces();
    let max = |f: &[f64]| f.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let ratio = max(&f_rigid) / max(&f_def);
    println!("rigid-motion viscous force / deforming-motion force = {ratio:.3e}");
    assert!(max(&f_def) > 0.0);
    assert!(ratio < 1e-9, "rigid motion dissipates: ratio {ratio:e}");
}

#[test]
fn volume_balance_holds_while_coiling() {
    let p = SimParams::ribe_2006();
    let mut sim = Simulation::new(p, NozzlePose::at_height(0.03)).unwrap();
    let initial = sim.stats().emitted_volume_m3;
    sim.advance([0.0; 5], 4.0).unwrap();
    sim.advance([0.01, 0.0, 0.0, 0.0, 0.0], 2.0).unwrap();
    let st = sim.stats();
    println!(
        "volume error {:.3e}, deposited {:.3e} m³",
        st.volume_error_rel, st.deposited_volume_m3
    );
    assert!(st.volume_error_rel < 1e-6, "{}", st.volume_error_rel);
    assert!(st.deposited_volume_m3 > 0.0);
    // Emission runs at Q to within one emitted edge.
    let emitted = st.emitted_volume_m3 - initial;
    let one_edge = PI * p.nozzle.radius_m.powi(2) * p.emit_edge_m();
    let q_t = p.nozzle.flow_rate_m3_s * sim.time_s();
    assert!(
        (emitted - q_t).abs() <= one_edge * 1.001,
        "emitted {emitted:e} vs Q·t {q_t:e}"
    );
}

#[test]
fn free_thread_shortens_at_the_capillary_rate() {
    // No gravity, uniform radius, free ends: the capillary tension πγa compresses the thread
    // at ε̇ = −γ / (3 μ a) (physics.md §2.1; end caps ignored).
    let (mu, gamma, a, l, n) = (5.0, 0.0215, 5e-4, 2e-3, 40);
    let mut p = SimParams::ribe_2006();
    p.fluid.viscosity_pa_s = mu;
    p.fluid.surface_tension_n_m = gamma;
    p.gravity_m_s2 = 0.0;
    let dl = l / n as f64;
    let spec = ThreadSpec {
        points_m: (0..=n).map(|i| [i as f64 * dl, 0.0, 0.05]).collect(),
        radii_m: vec![a; n],
        ..Default::default()
    };
    let mut sim = Simulation::from_thread(p, &spec).unwrap();
    // Inertial relaxation ρ L² / (3μ) ≈ 2.6e-4 s: three implicit steps of 8 relaxation times
    // reach the quasi-static rate (strain ≈ 2%; compared with the current radius below).
    for _ in 0..3 {
        sim.step_dt(2e-3).unwrap();
    }
    let vs = sim.vertices();
    let (first, last) = (vs[0], vs[n]);
    let length = last.x_m[0] - first.x_m[0];
    let rate = (last.v_m_s[0] - first.v_m_s[0]) / length;
    let a_now = vs[n / 2].radius_m;
    assert!(a_now > a, "the thread thickens as it shortens");
    let expected = -gamma / (3.0 * mu * a_now);
    let err = (rate - expected).abs() / expected.abs();
    println!(
        "capillary shortening rate {rate:.4} 1/s, expected {expected:.4}, error {:.3}%",
        err * 100.0
    );
    assert!(err < 0.02, "rate {rate} vs {expected}");
}
