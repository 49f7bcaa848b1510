//! The rigid fit recovers a known rotation and translation of a curve, traced from either end,
//! and leaves a noisy tracing at its noise level.

use pattern::Polyline;
use pattern::align::rigid_fit;

fn wave() -> Polyline {
    Polyline::new(
        (0..=300)
            .map(|i| {
                let x = i as f64 * 1e-4;
                [x, 0.004 * (x * 400.0).sin()]
            })
            .collect(),
    )
    .unwrap()
}

fn moved(line: &Polyline, angle: f64, t: [f64; 2]) -> Polyline {
    let (s, c) = angle.sin_cos();
    Polyline::new(
        line.points_m
            .iter()
            .map(|p| [c * p[0] - s * p[1] + t[0], s * p[0] + c * p[1] + t[1]])
            .collect(),
    )
    .unwrap()
}

#[test]
fn a_moved_copy_is_moved_back_exactly_from_either_end() {
    let target = wave();
    let trace = moved(&target, 0.7, [0.05, -0.02]);
    for (trace, reversed) in [(trace.clone(), false), (trace.reversed(), true)] {
        let fit = rigid_fit(&trace, &target).unwrap();
        assert_eq!(fit.reversed, reversed);
        assert!((fit.rotation_rad + 0.7).abs() < 1e-9, "{fit:?}");
        assert!(fit.rms_m < 1e-9, "{fit:?}");
        let back = fit.apply_to(&trace).unwrap();
        let worst = back
            .resampled_count(50)
            .unwrap()
            .points_m
            .iter()
            .zip(target.resampled_count(50).unwrap().points_m)
            .map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1]))
            .fold(0.0, f64::max);
        assert!(worst < 1e-9, "{worst}");
    }
}

#[test]
fn a_noisy_tracing_fits_to_its_noise() {
    let target = wave();
    // ±0.2 mm of deterministic wobble across the curve.
    let wobbly = Polyline::new(
        target
            .points_m
            .iter()
            .enumerate()
            .map(|(i, p)| [p[0], p[1] + 2e-4 * ((i * 7919) % 13) as f64 / 6.0 - 2e-4])
            .collect(),
    )
    .unwrap();
    let trace = moved(&wobbly, -1.2, [0.1, 0.1]);
    let fit = rigid_fit(&trace, &target).unwrap();
    assert!((fit.rotation_rad - 1.2).abs() < 0.02, "{fit:?}");
    assert!(fit.rms_m < 2.5e-4, "{fit:?}");
}
