//! The metrics against reference values computed by `tests/golden/make_golden.py` with scipy
//! (`scipy.signal.coherence`) and fdasrsf (`pairwise_align_functions`, `elastic_distance`).

use pattern::metrics::{coherence, pairwise_align};
use serde::Deserialize;

#[derive(Deserialize)]
struct Golden {
    coherence: Vec<CoherenceCase>,
    srvf: Vec<SrvfCase>,
}

#[derive(Deserialize)]
struct CoherenceCase {
    name: String,
    fs_per_m: f64,
    nperseg: usize,
    x: Vec<f64>,
    y: Vec<f64>,
    frequency_per_m: Vec<f64>,
    value: Vec<f64>,
}

#[derive(Deserialize)]
struct SrvfCase {
    name: String,
    time: Vec<f64>,
    f1: Vec<f64>,
    f2: Vec<f64>,
    gamma: Vec<f64>,
    aligned: Vec<f64>,
    amplitude_distance: f64,
    phase_distance: f64,
}

fn golden() -> Golden {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/golden/metrics_golden.json"
    );
    serde_json::from_str(&std::fs::read_to_string(path).expect("golden file")).expect("golden JSON")
}

#[test]
fn coherence_matches_scipy_within_1e_6() {
    let g = golden();
    assert!(g.coherence.len() >= 5);
    for case in &g.coherence {
        let c = coherence(&case.x, &case.y, case.fs_per_m, case.nperseg);
        assert_eq!(c.value.len(), case.value.len(), "{}: bin count", case.name);
        let mut worst = 0.0_f64;
        for (k, (a, b)) in c.value.iter().zip(&case.value).enumerate() {
            worst = worst.max((a - b).abs());
            assert!(
                (a - b).abs() < 1e-6,
                "{} bin {k}: {a} vs scipy {b}",
                case.name
            );
            let fa = c.frequency_per_m[k];
            let fb = case.frequency_per_m[k];
            assert!(
                (fa - fb).abs() <= 1e-9 * fb.abs().max(1.0),
                "{} freq {k}",
                case.name
            );
        }
        println!("coherence {}: max |diff| = {worst:.3e}", case.name);
    }
}

#[test]
fn srvf_distances_match_fdasrsf_within_2_percent() {
    let g = golden();
    assert!(g.srvf.len() >= 5);
    for case in &g.srvf {
        let a = pairwise_align(&case.f1, &case.f2, &case.time, 7);
        let rel = |x: f64, r: f64, floor: f64| (x - r).abs() / r.abs().max(floor);
        let dy = rel(a.amplitude_distance, case.amplitude_distance, 1e-6);
        let dx = rel(a.phase_distance, case.phase_distance, 1e-3);
        let gam_err = a
            .gamma
            .iter()
            .zip(&case.gamma)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0, f64::max);
        let scale = case.f2.iter().map(|v| v.abs()).fold(0.0, f64::max);
        let al_err = a
            .aligned
            .iter()
            .zip(&case.aligned)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0, f64::max)
            / scale;
        println!(
            "srvf {}: Dy {:.6} vs {:.6} (rel {dy:.2e}), Dx {:.6} vs {:.6} (rel {dx:.2e}), max|dgamma| {gam_err:.2e}, max|dfw|/max|f2| {al_err:.2e}",
            case.name,
            a.amplitude_distance,
            case.amplitude_distance,
            a.phase_distance,
            case.phase_distance
        );
        assert!(
            dy < 0.02,
            "{}: amplitude distance {} vs {}",
            case.name,
            a.amplitude_distance,
            case.amplitude_distance
        );
        assert!(
            dx < 0.02,
            "{}: phase distance {} vs {}",
            case.name,
            a.phase_distance,
            case.phase_distance
        );
        assert!(
            gam_err < 0.02,
            "{}: warping differs by {gam_err}",
            case.name
        );
    }
}
