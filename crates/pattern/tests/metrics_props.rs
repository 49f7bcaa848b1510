//! Metric properties: zero against itself, rigid-motion invariance where claimed, stability
//! under resampling, and exact values on curves where they are known by hand.

use pattern::Polyline;
use pattern::metrics::{MetricOptions, deviation_integral, evaluate};
use proptest::prelude::*;

fn wave(n: usize, amp: f64, lambda: f64, decay: f64, length: f64) -> Polyline {
    let pts = (0..n)
        .map(|k| {
            let x = length * k as f64 / (n - 1) as f64;
            [
                x,
                amp * (-x / decay).exp() * (std::f64::consts::TAU * x / lambda).sin(),
            ]
        })
        .collect();
    Polyline::new(pts).unwrap()
}

fn wobbly(base: &Polyline, amp: f64, seed: u64) -> Polyline {
    // deterministic pseudo-random normal offsets
    let mut state = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut next = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    };
    let pts = base
        .points_m
        .iter()
        .map(|p| [p[0] + amp * next(), p[1] + amp * next()])
        .collect();
    Polyline::new(pts).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]

    #[test]
    fn metric_of_a_curve_against_itself_is_zero(
        amp in 0.002f64..0.015, lambda in 0.01f64..0.04, decay in 0.02f64..0.2, n in 200usize..1500
    ) {
        let t = wave(n, amp, lambda, decay, 0.08);
        let m = evaluate(&t, &t, &MetricOptions::default()).unwrap();
        prop_assert_eq!(m.reward, 0.0);
        prop_assert_eq!(m.mean_deviation_m, 0.0);
        prop_assert_eq!(m.frechet_m, 0.0);
        prop_assert_eq!(m.hausdorff_m, 0.0);
        prop_assert_eq!(m.rms_deviation_m, 0.0);
        prop_assert!(m.srvf.amplitude_distance < 1e-9);
        prop_assert!(m.srvf.phase_distance < 1e-6);
        prop_assert!(m.curvature_error < 1e-9);
        prop_assert!(m.curvature_error_rel < 1e-9);
        // coherence of a signal with itself is 1 wherever it has power
        prop_assert!(m.coherence.value.iter().all(|v| *v == 0.0 || (v - 1.0).abs() < 1e-9));
    }

    #[test]
    fn curvature_metrics_are_invariant_under_rigid_motion_of_the_print(
        angle in -3.1f64..3.1, dx in -0.05f64..0.05, dy in -0.05f64..0.05, seed in 0u64..1000
    ) {
        let t = wave(1200, 0.01, 0.02, 0.05, 0.08);
        let p = wobbly(&wave(1100, 0.008, 0.021, 0.05, 0.082), 1e-4, seed);
        let moved = p.rotated(angle).translated([dx, dy]);
        let o = MetricOptions::default();
        let a = evaluate(&t, &p, &o).unwrap();
        let b = evaluate(&t, &moved, &o).unwrap();
        let close = |x: f64, y: f64| (x - y).abs() <= 1e-6 * x.abs().max(y.abs()).max(1e-9);
        prop_assert!(close(a.srvf.amplitude_distance, b.srvf.amplitude_distance), "{} {}", a.srvf.amplitude_distance, b.srvf.amplitude_distance);
        prop_assert!(close(a.srvf.phase_distance, b.srvf.phase_distance));
        prop_assert!(close(a.curvature_error, b.curvature_error));
        prop_assert!(close(a.curvature_error_rel, b.curvature_error_rel));
        prop_assert!(close(a.printed_length_m, b.printed_length_m));
        for (x, y) in a.coherence.value.iter().zip(&b.coherence.value) {
            prop_assert!((x - y).abs() < 1e-6);
        }
    }

    #[test]
    fn positional_metrics_are_invariant_when_both_curves_move(
        angle in -3.1f64..3.1, dx in -0.05f64..0.05, dy in -0.05f64..0.05
    ) {
        let t = wave(800, 0.01, 0.02, 0.05, 0.08);
        let p = wobbly(&wave(900, 0.009, 0.02, 0.05, 0.081), 2e-4, 7);
        let o = MetricOptions::default();
        let a = evaluate(&t, &p, &o).unwrap();
        let b = evaluate(&t.rotated(angle).translated([dx, dy]), &p.rotated(angle).translated([dx, dy]), &o).unwrap();
        let close = |x: f64, y: f64| (x - y).abs() <= 1e-6 * x.abs().max(y.abs());
        prop_assert!(close(a.reward, b.reward), "{} {}", a.reward, b.reward);
        prop_assert!(close(a.rms_deviation_m, b.rms_deviation_m));
        prop_assert!(close(a.frechet_m, b.frechet_m));
        prop_assert!(close(a.hausdorff_m, b.hausdorff_m));
    }
}

#[test]
fn metrics_are_stable_under_resampling_density() {
    let t = wave(4000, 0.01, 0.02, 0.05, 0.08);
    let p = wave(4000, 0.008, 0.021, 0.05, 0.082).translated([0.0, 5e-4]);
    let o = MetricOptions::default();
    let base = evaluate(&t, &p, &o).unwrap();
    // The wave's tightest crest has a radius of about 1 mm; resampling must resolve it (spacing
    // at most a tenth of it), as any polyline must to carry that curvature at all.
    for spacing in [2.5e-5, 5e-5, 1e-4] {
        let m = evaluate(&t.resampled(spacing), &p.resampled(spacing * 1.3), &o).unwrap();
        let rel = |x: f64, y: f64| (x - y).abs() / y.abs();
        println!(
            "spacing {spacing}: step {} Dy {} vs {} Dx {} vs {} rel {} vs {} coh0 {}",
            m.curvature_step_m,
            m.srvf.amplitude_distance,
            base.srvf.amplitude_distance,
            m.srvf.phase_distance,
            base.srvf.phase_distance,
            m.curvature_error_rel,
            base.curvature_error_rel,
            m.coherence.value[1]
        );
        assert!(
            rel(m.reward, base.reward) < 0.01,
            "reward {} vs {} at {spacing}",
            m.reward,
            base.reward
        );
        assert!(rel(m.rms_deviation_m, base.rms_deviation_m) < 0.01);
        assert!(
            rel(m.frechet_m, base.frechet_m) < 0.02,
            "frechet {} vs {}",
            m.frechet_m,
            base.frechet_m
        );
        assert!(rel(m.hausdorff_m, base.hausdorff_m) < 0.02);
        assert!(
            rel(m.srvf.amplitude_distance, base.srvf.amplitude_distance) < 0.05,
            "Dy {} vs {}",
            m.srvf.amplitude_distance,
            base.srvf.amplitude_distance
        );
        assert!(rel(m.curvature_error_rel, base.curvature_error_rel) < 0.05);
    }
}

#[test]
fn offset_line_has_known_reward_and_distances() {
    let t = Polyline::new(vec![[0.0, 0.0], [0.08, 0.0]]).unwrap();
    let p = Polyline::new(vec![[0.0, 0.003], [0.1, 0.003]]).unwrap();
    let m = evaluate(
        &t,
        &p,
        &MetricOptions {
            print_time_s: Some(5.0),
            height_m: Some(0.05),
            ..MetricOptions::default()
        },
    )
    .unwrap();
    // common length 0.08 m at a constant 3 mm offset
    assert!((m.reward + 0.003 * 0.08).abs() < 1e-15, "{}", m.reward);
    assert!((m.mean_deviation_m - 0.003).abs() < 1e-15);
    assert!((m.rms_deviation_m - 0.003).abs() < 1e-12);
    assert!((m.common_length_m - 0.08).abs() < 1e-15);
    // the print runs 2 cm further: Hausdorff is its end's distance to the target's end
    assert!(
        (m.hausdorff_m - (0.02f64.hypot(0.003))).abs() < 1e-9,
        "{}",
        m.hausdorff_m
    );
    assert!(m.frechet_m >= m.hausdorff_m - 1e-12);
    // v* = (S/t)/sqrt(g h)
    let v = (0.1 / 5.0) / (9.81f64 * 0.05).sqrt();
    assert!((m.v_star.unwrap() - v).abs() < 1e-12);
}

#[test]
fn deviation_integral_pieces_add_up_to_the_whole() {
    let t = wave(500, 0.01, 0.02, 0.05, 0.08);
    let p = wobbly(&wave(700, 0.009, 0.02, 0.05, 0.08), 3e-4, 3);
    let whole = deviation_integral(&t, &p, 0.0, 0.08);
    let parts: f64 = (0..80)
        .map(|k| deviation_integral(&t, &p, k as f64 * 1e-3, (k + 1) as f64 * 1e-3))
        .sum();
    assert!(
        (whole - parts).abs() < 1e-12 * whole.max(1e-12),
        "{whole} vs {parts}"
    );
    assert!(whole > 0.0);
}

#[test]
fn curvature_error_grows_with_curvature_mismatch() {
    let t = wave(2000, 0.01, 0.02, 0.05, 0.08);
    let o = MetricOptions::default();
    let near = evaluate(&t, &wave(2000, 0.009, 0.02, 0.05, 0.08), &o).unwrap();
    let far = evaluate(&t, &wave(2000, 0.005, 0.02, 0.05, 0.08), &o).unwrap();
    assert!(near.curvature_error_rel < far.curvature_error_rel);
    assert!(near.curvature_error < far.curvature_error);
    // scaling the amplitude by a scales curvature by about a where the wave is gentle, so the
    // relative curvature error of the 0.9 copy is near 0.1
    assert!(
        near.curvature_error_rel > 0.03 && near.curvature_error_rel < 0.3,
        "{}",
        near.curvature_error_rel
    );
}
