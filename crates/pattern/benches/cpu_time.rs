//! The same workloads as `benches/pattern.rs`, timed in on-CPU time of this thread (from
//! /proc/thread-self/schedstat), which the other processes sharing the 2 cores do not inflate
//! the way they inflate wall-clock time. Linux only.
#![allow(missing_docs)]

#[path = "pattern.rs"]
#[allow(dead_code)]
mod workloads;

use pattern::metrics::{MetricOptions, evaluate};
use pattern::{Normalisation, target_from_file_bytes};
use std::hint::black_box;
use std::time::Instant;

fn on_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(0)
}

fn time(name: &str, iters: u32, mut f: impl FnMut()) {
    f();
    f();
    let (c0, w0) = (on_cpu_ns(), Instant::now());
    for _ in 0..iters {
        f();
    }
    let cpu_ms = (on_cpu_ns() - c0) as f64 / 1e6 / iters as f64;
    let wall_ms = w0.elapsed().as_secs_f64() * 1e3 / iters as f64;
    println!(
        "{name}: {cpu_ms:.2} ms on-CPU per iteration ({wall_ms:.2} ms wall), {iters} iterations"
    );
}

fn main() {
    let (t, p) = workloads::curves();
    let opts = MetricOptions::default();
    time("metrics_all_2000x2000", 20, || {
        black_box(evaluate(&t, &p, &opts).unwrap());
    });
    let svg = workloads::big_svg();
    let norm = Normalisation {
        max_vertices: 1_000_000,
        ..Normalisation::default()
    };
    time("svg_import_1mb", 10, || {
        black_box(target_from_file_bytes(svg.as_bytes(), "big.svg", &norm).unwrap());
    });
    let limits = pattern::svg_in::SvgLimits::default();
    let st = pattern::svg_in::svg_strokes(svg.as_bytes(), &limits).unwrap();
    time("svg_import_1mb_parse_and_flatten", 10, || {
        black_box(pattern::svg_in::svg_strokes(svg.as_bytes(), &limits).unwrap());
    });
    time("svg_import_1mb_join_only", 10, || {
        black_box(
            pattern::join::join_strokes(st.strokes.clone(), &pattern::join::JoinOptions::default())
                .unwrap(),
        );
    });
    let opts = usvg::Options::default();
    time("svg_import_1mb_usvg_parse_only", 10, || {
        black_box(usvg::Tree::from_str(&svg, &opts).unwrap());
    });
}
