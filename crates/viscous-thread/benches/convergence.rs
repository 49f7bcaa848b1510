//! Convergence table (a bench binary): for each named configuration, with and without surface
//! tension, at nozzle heights 0.5–12.5 cm, the default numerics against 2× finer ones
//! ([`SimParams::refined`]): laying speed, radius of gyration and turning frequency of the
//! deposit over 8–12 s with a still nozzle, and whether they agree within 5%. Then the seed
//! fluid without surface tension at 2, 5 and 10 cm with the nozzle jitter off, default and ×10:
//! does it coil or fold? `cargo bench -p viscous-thread --bench convergence` prints Markdown;
//! `-- --quick` runs 6 s (window 3–6 s) instead of 12 s.

use viscous_thread::SimParams;
use viscous_thread::analysis::trace_spread_m;
use viscous_thread::resolution::{StudyRun, convergence_study};
use viscous_thread::{NozzlePose, Simulation};

const HEIGHTS_M: [f64; 5] = [0.005, 0.02, 0.05, 0.10, 0.125];

fn cell(run: &StudyRun) -> String {
    match &run.measure {
        Ok(m) => format!(
            "{:.2} / {:.2} / {:.2} ({:.2} rad)",
            m.laying_speed_m_s * 100.0,
            m.radius_of_gyration_m * 1e3,
            m.turning_frequency_hz,
            m.median_turn_rad
        ),
        Err(why) => why.clone(),
    }
}

/// Coil, fold or neither, from the deposit laid at t ≥ `from`.
fn shape(params: SimParams, h: f64, duration: f64, from: f64) -> String {
    let mut sim = match Simulation::new(params, NozzlePose::at_height(h)) {
        Ok(s) => s,
        Err(e) => return e.to_string(),
    };
    if let Err(e) = sim.advance([0.0; 5], duration) {
        return format!("stopped: {e}");
    }
    let dep = sim.deposited();
    let coil = viscous_thread::analysis::measure_coil(&dep, from);
    let measure = viscous_thread::resolution::measure_deposit(&dep, from);
    let spread = trace_spread_m(&dep, from);
    match (coil, measure, spread) {
        (Some(c), _, _) if c.residual_rel < 0.15 => format!(
            "coils: f = {:.1} Hz, R = {:.2} mm (circle residual {:.2})",
            c.frequency_hz,
            c.radius_m * 1e3,
            c.residual_rel
        ),
        (_, Some(m), Some(s)) if s < 0.1 * m.radius_of_gyration_m => format!(
            "folds in a plane: {:.1} turn-arounds/s, half-width {:.2} mm, off-line {:.3} mm",
            2.0 * m.turning_frequency_hz,
            m.radius_of_gyration_m * 3f64.sqrt() * 1e3,
            s * 1e3
        ),
        (_, Some(m), _) => format!(
            "irregular: {:.1} Hz turning, size {:.2} mm",
            m.turning_frequency_hz,
            m.radius_of_gyration_m * 1e3
        ),
        _ => "no deposit".into(),
    }
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let (duration, from) = if quick { (6.0, 3.0) } else { (12.0, 8.0) };
    println!(
        "Still nozzle, {duration} s, deposit measured over {from}–{duration} s. Cells: laying speed (cm/s) / radius of gyration (mm) / turning frequency (Hz) (median turn per deposited point)."
    );
    println!();
    println!(
        "| configuration | surface tension | h (cm) | default numerics | 2× finer | max rel. difference | converged (≤ 5%) |"
    );
    println!("|---|---|---|---|---|---|---|");
    for name in ["ribe-2006", "seed-5pas"] {
        for surface_tension in [true, false] {
            for h in HEIGHTS_M {
                let mut p = SimParams::named(name).expect("a named configuration");
                p.surface_tension = surface_tension;
                let study = convergence_study(&p, h, duration, from);
                let diff = study.relative_differences.map_or("–".to_string(), |d| {
                    let labels = ["U", "R_g", "f"];
                    let (k, worst) = d
                        .iter()
                        .enumerate()
                        .max_by(|a, b| a.1.total_cmp(b.1))
                        .expect("three");
                    format!("{:.1}% ({})", worst * 100.0, labels[k])
                });
                println!(
                    "| {name} | {} | {:.1} | {} | {} | {diff} | {} |",
                    if surface_tension { "on" } else { "off" },
                    h * 100.0,
                    cell(&study.given),
                    cell(&study.finer),
                    if study.converged() { "yes" } else { "no" }
                );
            }
        }
    }
    println!();
    println!("seed-5pas without surface tension: coil or fold (default numerics, jitter seed 0):");
    println!();
    println!("| h (cm) | jitter 0 | jitter 0.01 (default) | jitter 0.1 |");
    println!("|---|---|---|---|");
    for h in [0.02, 0.05, 0.10] {
        let cells: Vec<String> = [0.0, 0.01, 0.1]
            .iter()
            .map(|&j| {
                let mut p = SimParams::seed_5pas();
                p.surface_tension = false;
                p.numerics.nozzle_jitter_rel = j;
                shape(p, h, duration, from)
            })
            .collect();
        println!("| {:.0} | {} |", h * 100.0, cells.join(" | "));
    }
}
