//! Hausdorff and Fréchet on the polylines as given, against an independent dense computation:
//! both curves sampled every δ along their own segments (vertices included), then the
//! Hausdorff distance of the samples to the exact polylines (point-to-segment, brute force) and
//! the discrete Fréchet distance of the two sample sequences (the textbook O(n·m) recursion).
//! Dense sampling bounds the truth within δ, and δ is chosen ≤ 0.1 % (Hausdorff) or 0.2 %
//! (Fréchet) of the value, so agreement within 0.5 % is a real check. The pairs are noisy (seeded noise on every vertex) and sparse
//! (a few long segments, where vertex-based distances are wrong).

use pattern::metrics::distance::{
    directed_hausdorff_polyline, frechet_polyline, hausdorff_polyline,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn densify(points: &[[f64; 2]], step: f64) -> Vec<[f64; 2]> {
    let mut out = vec![points[0]];
    for w in points.windows(2) {
        let len = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
        let n = (len / step).ceil().max(1.0) as usize;
        for k in 1..=n {
            let t = k as f64 / n as f64;
            out.push([
                w[0][0] + (w[1][0] - w[0][0]) * t,
                w[0][1] + (w[1][1] - w[0][1]) * t,
            ]);
        }
    }
    out
}

fn point_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let ab = [b[0] - a[0], b[1] - a[1]];
    let l2 = ab[0] * ab[0] + ab[1] * ab[1];
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - a[0] - t * ab[0]).hypot(p[1] - a[1] - t * ab[1])
}

fn dense_directed_hausdorff(from: &[[f64; 2]], to: &[[f64; 2]], step: f64) -> f64 {
    densify(from, step)
        .iter()
        .map(|&p| {
            to.windows(2)
                .map(|w| point_segment(p, w[0], w[1]))
                .fold(f64::INFINITY, f64::min)
        })
        .fold(0.0, f64::max)
}

fn dense_hausdorff(a: &[[f64; 2]], b: &[[f64; 2]], step: f64) -> f64 {
    dense_directed_hausdorff(a, b, step).max(dense_directed_hausdorff(b, a, step))
}

fn dense_discrete_frechet(a: &[[f64; 2]], b: &[[f64; 2]], step: f64) -> f64 {
    let (a, b) = (densify(a, step), densify(b, step));
    let d = |p: [f64; 2], q: [f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]);
    let mut prev = vec![0.0_f64; b.len()];
    let mut cur = vec![0.0_f64; b.len()];
    for (i, &p) in a.iter().enumerate() {
        for j in 0..b.len() {
            let here = d(p, b[j]);
            cur[j] = match (i, j) {
                (0, 0) => here,
                (0, _) => cur[j - 1].max(here),
                (_, 0) => prev[0].max(here),
                _ => prev[j].min(prev[j - 1]).min(cur[j - 1]).max(here),
            };
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[b.len() - 1]
}

fn spiral(turns: f64, vertices: usize, r0: f64, r1: f64) -> Vec<[f64; 2]> {
    (0..vertices)
        .map(|k| {
            let u = k as f64 / (vertices - 1) as f64;
            let (r, phi) = (r0 + (r1 - r0) * u, std::f64::consts::TAU * turns * u);
            [r * phi.cos(), r * phi.sin()]
        })
        .collect()
}

fn noisy(points: &[[f64; 2]], amplitude: f64, seed: u64) -> Vec<[f64; 2]> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    points
        .iter()
        .map(|p| {
            [
                p[0] + rng.random_range(-amplitude..amplitude),
                p[1] + rng.random_range(-amplitude..amplitude),
            ]
        })
        .collect()
}

fn assert_close(name: &str, ours: f64, dense: f64, step: f64) {
    assert!(
        step <= 1e-3 * dense,
        "{name}: sampling step {step} too coarse for {dense}"
    );
    let rel = (ours - dense).abs() / dense;
    println!("{name}: Hausdorff {ours:.6e} m, dense {dense:.6e} m, relative {rel:.1e}");
    assert!(
        rel <= 5e-3,
        "{name}: ours {ours}, dense {dense} (relative {rel:.2e})"
    );
}

#[test]
fn hausdorff_of_a_noisy_spiral_matches_dense_sampling() {
    // The case of the issue: a 3-turn spiral against a copy with 0.3 mm vertex noise.
    let target = spiral(3.0, 300, 0.002, 0.012);
    for seed in 0..3 {
        let printed = noisy(&target, 3e-4, seed);
        let ours = hausdorff_polyline(&target, &printed);
        let step = 2e-7;
        assert_close(
            &format!("spiral seed {seed}"),
            ours,
            dense_hausdorff(&target, &printed, step),
            step,
        );
    }
}

#[test]
fn hausdorff_of_sparse_curves_sees_between_their_vertices() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for case in 0..5 {
        // 4-6 long segments each: the maximum distance lies inside segments.
        let random_curve = |rng: &mut ChaCha8Rng, n: usize| -> Vec<[f64; 2]> {
            (0..n)
                .map(|k| [k as f64 * 0.01, rng.random_range(-0.004..0.004)])
                .collect()
        };
        let a = random_curve(&mut rng, 4 + case % 3);
        let b = random_curve(&mut rng, 5);
        let ours = hausdorff_polyline(&a, &b);
        let step = 5e-7;
        assert_close(
            &format!("sparse {case}"),
            ours,
            dense_hausdorff(&a, &b, step),
            step,
        );
    }
}

#[test]
fn directed_hausdorff_finds_maxima_inside_segments() {
    // From a 2-vertex chord to a zigzag about it: the farthest points of the chord lie between
    // its vertices (where two zigzag segments are equally near), which vertex-based distances
    // miss entirely (the chord's vertices are on the zigzag's first and last segments).
    let chord = [[0.0, 0.0], [0.01, 0.0]];
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for case in 0..4 {
        let zigzag: Vec<[f64; 2]> = (0..=8)
            .map(|k| {
                let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
                [
                    k as f64 * 0.00125,
                    sign * 0.001 + rng.random_range(-2e-4..2e-4),
                ]
            })
            .collect();
        let ours = directed_hausdorff_polyline(&chord, &zigzag, 0.0);
        let step = 1e-8;
        let dense = dense_directed_hausdorff(&chord, &zigzag, step);
        assert_close(&format!("chord to zigzag {case}"), ours, dense, step);
    }
}

#[test]
fn frechet_of_noisy_and_sparse_pairs_matches_dense_discrete_frechet() {
    // Noisy: a 1-turn spiral (≈ 2 cm) against a copy with 0.3 mm noise; sparse: random
    // 5-vertex curves; and a sparse curve against a dense noisy copy of itself.
    let base = spiral(1.0, 60, 0.002, 0.004);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let sparse_a: Vec<[f64; 2]> = (0..5)
        .map(|k| [k as f64 * 0.004, rng.random_range(-0.002..0.002)])
        .collect();
    let sparse_b: Vec<[f64; 2]> = (0..5)
        .map(|k| [k as f64 * 0.004, rng.random_range(-0.002..0.002)])
        .collect();
    // A copy that backs up over three vertices and goes on: Fréchet exceeds Hausdorff.
    let mut backtrack = base[..30].to_vec();
    backtrack.extend_from_slice(&[base[26], base[27]]);
    backtrack.extend_from_slice(&base[28..]);
    let backtrack = noisy(&backtrack, 1e-4, 3);
    let pairs = [
        ("backtracking copy", base.clone(), backtrack),
        ("noisy spiral", base.clone(), noisy(&base, 3e-4, 1)),
        ("sparse pair", sparse_a.clone(), sparse_b),
        (
            "sparse against dense noisy",
            sparse_a.clone(),
            noisy(&densify(&sparse_a, 5e-4), 2e-4, 2),
        ),
    ];
    for (name, a, b) in pairs {
        let ours = frechet_polyline(&a, &b, hausdorff_polyline(&a, &b));
        // The discrete Fréchet distance of samples δ apart is within δ of the continuous one.
        let step = ours * 2e-3;
        let dense = dense_discrete_frechet(&a, &b, step);
        let rel = (ours - dense).abs() / dense;
        println!("{name}: Fréchet {ours:.6e} m, dense {dense:.6e} m, relative {rel:.1e}");
        assert!(
            rel <= 5e-3,
            "{name}: ours {ours}, dense {dense} (relative {rel:.2e})"
        );
        // and Fréchet is never below Hausdorff
        assert!(ours >= hausdorff_polyline(&a, &b) * (1.0 - 1e-4), "{name}");
    }
}
