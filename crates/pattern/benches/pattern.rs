//! Benchmarks of the pattern crate: every metric for two 2000-sample curves, and the import of
//! a 1 MB SVG (many cubic paths, transforms, shapes).
#![allow(missing_docs)] // criterion_group! generates undocumented items

use criterion::{Criterion, criterion_group, criterion_main};
use pattern::metrics::{MetricOptions, evaluate};
use pattern::{Normalisation, Polyline, target_from_file_bytes};
use std::hint::black_box;

/// Two 2000-sample curves: a decaying wave and a shifted, wobbly copy.
pub fn curves() -> (Polyline, Polyline) {
    let n = 2000;
    let t: Vec<[f64; 2]> = (0..n)
        .map(|k| {
            let x = 0.08 * k as f64 / (n - 1) as f64;
            [
                x,
                0.01 * (-x / 0.04).exp() * (std::f64::consts::TAU * x / 0.02).sin(),
            ]
        })
        .collect();
    // The "print": the same wave, phase-shifted, with a deterministic wobble.
    let p: Vec<[f64; 2]> = (0..n)
        .map(|k| {
            let x = 0.082 * k as f64 / (n - 1) as f64;
            let wobble = 3e-4 * (k as f64 * 0.7).sin();
            [
                x,
                0.009 * (-x / 0.04).exp() * (std::f64::consts::TAU * (x - 0.001) / 0.02).sin()
                    + wobble,
            ]
        })
        .collect();
    (Polyline::new(t).unwrap(), Polyline::new(p).unwrap())
}

/// About 1 MB of SVG: groups with transforms holding cubic paths, circles and polylines.
pub fn big_svg() -> String {
    let mut s = String::from(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="150mm" height="150mm" viewBox="0 0 1500 1500">"#,
    );
    let mut k = 0u64;
    while s.len() < 1_000_000 {
        let x = (k % 30) as f64 * 50.0;
        let y = (k / 30 % 30) as f64 * 50.0;
        s.push_str(&format!(
            r#"<g transform="translate({x} {y}) rotate({})"><path d="M0,0 C10,20 30,-20 40,0 S60,20 45,40 Q20,45 5,30 A10 10 0 0 1 0,0"/><circle cx="20" cy="20" r="{}"/><polyline points="0,45 10,48 20,45 30,48"/></g>"#,
            k % 360,
            3 + k % 5
        ));
        k += 1;
    }
    s.push_str("</svg>");
    s
}

fn bench(c: &mut Criterion) {
    let (t, p) = curves();
    let opts = MetricOptions::default();
    c.bench_function("metrics_all_2000x2000", |b| {
        b.iter(|| evaluate(black_box(&t), black_box(&p), &opts).unwrap())
    });
    c.bench_function("point_at_m_1000_queries_on_2000_points", |b| {
        let l = t.length_m();
        b.iter(|| {
            let mut acc = 0.0;
            for k in 0..1000 {
                acc += black_box(&t).point_at_m(l * k as f64 / 1000.0)[1];
            }
            acc
        })
    });
    c.bench_function("deviation_integral_one_control_step", |b| {
        // one 0.01 s step at ~2 cm/s: 0.2 mm of arc length
        b.iter(|| pattern::metrics::deviation_integral(black_box(&t), black_box(&p), 0.04, 0.0402))
    });
    let svg = big_svg();
    // default normalisation: join, translate, drop repeats (no resampling: the joined
    // drawing is over 100 m long)
    // (241 k vertices after flattening: above the default limit of 200 k, so raise it)
    let norm = Normalisation {
        max_vertices: 1_000_000,
        ..Normalisation::default()
    };
    c.bench_function("svg_import_1mb", |b| {
        b.iter(|| target_from_file_bytes(black_box(svg.as_bytes()), "big.svg", &norm).unwrap())
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
