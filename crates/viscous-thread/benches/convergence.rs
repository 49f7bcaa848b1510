//! Convergence table (a bench binary): for each named configuration, with and without surface
//! tension, at nozzle heights 0.5–12.5 cm, the default numerics against 2× finer ones
//! ([`SimParams::refined`]): laying speed, radius of gyration and turning frequency of the
//! deposit over 12–20 s with a still nozzle, for three jitter seeds, and whether the means
//! agree within 5% (or within the seed-to-seed spread: above a few cm the coiling is chaotic or
//! multistable, so one run against one finer run is not the comparison). Then, above one
//! gravitational-viscous length, where the defaults are refused, 4× against 8× finer numerics.
//! Then the seed fluid without surface tension at 2, 5 and 10 cm with 4× finer numerics,
//! without jitter, with the default jitter and with the deposit's bend resolved: does it coil
//! or fold (each deposit also as an SVG, to scale, in
//! target/convergence/)? `cargo bench -p viscous-thread --bench convergence` prints Markdown;
//! `-- --quick` runs 8 s (window 4–8 s) instead of 20 s; `-- --coil-or-fold-only` prints only
//! the last table; `-- --between-only` prints only a table of heights between the main
//! table's (not part of the full run).

use viscous_thread::analysis::trace_spread_m;
use viscous_thread::resolution::{
    CONVERGENCE_TOLERANCE, DepositMeasure, StudyRun, convergence_study,
};
use viscous_thread::{INERTIAL_FINENESS, SimParams};
use viscous_thread::{NozzlePose, Simulation};

const HEIGHTS_M: [f64; 5] = [0.005, 0.02, 0.05, 0.10, 0.125];

/// The rows of the main table above one gravitational-viscous length that are affordable at
/// 4× and 8× the default resolution: (configuration, surface tension, height in m).
const INERTIAL_ROWS: [(&str, bool, f64); 7] = [
    ("ribe-2006", true, 0.125),
    ("ribe-2006", false, 0.125),
    ("seed-5pas", true, 0.02),
    ("seed-5pas", false, 0.02),
    ("seed-5pas", true, 0.05),
    ("seed-5pas", true, 0.10),
    ("seed-5pas", true, 0.125),
];

/// Jitter seeds of every study: the dynamics above a few cm are chaotic or multistable, so a
/// default run is compared with its 2× finer self in distribution, over these seeds.
const SEEDS: [u64; 3] = [0, 1, 2];

/// Mean and sample standard deviation.
fn mean_sd(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (mean, var.sqrt())
}

/// Per measure (laying speed, radius of gyration, turning frequency): the runs' values, or
/// `None` when any run measured nothing.
fn measures(runs: &[StudyRun]) -> Option<[Vec<f64>; 3]> {
    let ok: Vec<&DepositMeasure> = runs
        .iter()
        .filter_map(|r| r.measure.as_ref().ok())
        .collect();
    if ok.len() < runs.len() {
        return None;
    }
    Some([
        ok.iter().map(|m| m.laying_speed_m_s * 100.0).collect(),
        ok.iter().map(|m| m.radius_of_gyration_m * 1e3).collect(),
        ok.iter().map(|m| m.turning_frequency_hz).collect(),
    ])
}

/// "U / R_g / f" as mean ± sd over the seeds, or what each run did.
fn cell(runs: &[StudyRun]) -> String {
    match measures(runs) {
        Some(ms) => ms
            .iter()
            .map(|xs| {
                let (m, sd) = mean_sd(xs);
                format!("{m:.2} ± {sd:.2}")
            })
            .collect::<Vec<_>>()
            .join(" / "),
        None => runs
            .iter()
            .map(|r| match &r.measure {
                Ok(_) => "ran".to_string(),
                Err(why) => why.clone(),
            })
            .collect::<Vec<_>>()
            .join("; "),
    }
}

/// The deposit laid at t ≥ `from` as an SVG polyline, to scale (1 px = 10 µm), centred.
fn deposit_svg(dep: &[viscous_thread::DepositedPoint], from: f64) -> String {
    let pts: Vec<[f64; 2]> = dep
        .iter()
        .filter(|p| p.t_s >= from)
        .map(|p| [p.x_m * 1e5, -p.y_m * 1e5])
        .collect();
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in &pts {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let d: Vec<String> = pts
        .iter()
        .map(|p| format!("{:.2},{:.2}", p[0], p[1]))
        .collect();
    format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" viewBox=\"{} {} {} {}\"><polyline fill=\"none\" stroke=\"#c00\" stroke-width=\"2\" points=\"{}\"/></svg>\n",
        lo[0] - 20.0,
        lo[1] - 20.0,
        hi[0] - lo[0] + 40.0,
        hi[1] - lo[1] + 40.0,
        d.join(" ")
    )
}

/// Coil, fold or neither, from the deposit laid at t ≥ `from`; the deposit goes to `svg_path`.
fn shape(params: SimParams, h: f64, duration: f64, from: f64, svg_path: &str) -> String {
    let mut sim = match Simulation::new(params, NozzlePose::at_height(h)) {
        Ok(s) => s,
        Err(e) => return viscous_thread::resolution::summary(&e),
    };
    if let Err(e) = sim.advance([0.0; 5], duration) {
        return viscous_thread::resolution::summary(&e);
    }
    let dep = sim.deposited();
    if let Err(e) = std::fs::write(svg_path, deposit_svg(&dep, from)) {
        eprintln!("{svg_path}: {e}");
    }
    let coil = viscous_thread::analysis::measure_coil(&dep, from);
    let Some(measure) = viscous_thread::resolution::measure_deposit(&dep, from) else {
        return "no deposit".into();
    };
    let spread = trace_spread_m(&dep, from).unwrap_or(f64::NAN);
    // Signed over absolute turning: ±1 for a coil turning one way, 0 for a fold.
    let pts: Vec<[f64; 2]> = dep
        .iter()
        .filter(|p| p.t_s >= from)
        .map(|p| [p.x_m, p.y_m])
        .collect();
    let (mut signed, mut absolute) = (0.0, 0.0);
    for w in pts.windows(3) {
        let e0 = [w[1][0] - w[0][0], w[1][1] - w[0][1]];
        let e1 = [w[2][0] - w[1][0], w[2][1] - w[1][1]];
        let angle = (e0[0] * e1[1] - e0[1] * e1[0]).atan2(e0[0] * e1[0] + e0[1] * e1[1]);
        signed += angle;
        absolute += angle.abs();
    }
    let handedness = if absolute > 0.0 {
        signed / absolute
    } else {
        0.0
    };
    let size = measure.radius_of_gyration_m * 1e3;
    let f = measure.turning_frequency_hz;
    if handedness.abs() >= 0.8 {
        match coil {
            Some(c)
                if c.residual_rel < 0.15 && c.radius_m < 10.0 * measure.radius_of_gyration_m =>
            {
                format!(
                    "coils, steady: f = {:.1} Hz, R = {:.2} mm",
                    c.frequency_hz,
                    c.radius_m * 1e3
                )
            }
            _ => format!("coils, centre precessing: {f:.1} turns/s, size {size:.2} mm"),
        }
    } else if handedness.abs() < 0.3 && spread < 0.1 * measure.radius_of_gyration_m {
        format!(
            "folds in one plane: {:.0} turn-arounds/s, {:.2} mm off the plane, size {size:.2} mm",
            2.0 * f,
            spread * 1e3
        )
    } else if handedness.abs() < 0.3 {
        format!("folds, the plane wandering (loops between): {f:.1} Hz turning, size {size:.2} mm")
    } else {
        format!(
            "mixed coiling and folding: handedness {handedness:.2}, {f:.1} Hz turning, size {size:.2} mm"
        )
    }
}

/// The worst relative difference of the means, and whether the runs converge, agree within
/// their seed-to-seed spread, do not converge, or stop.
fn verdict(given: &[StudyRun], finer: &[StudyRun]) -> (String, &'static str) {
    match (measures(given), measures(finer)) {
        (Some(g), Some(f)) => {
            let labels = ["U", "R_g", "f"];
            let mut worst = (0.0, 0);
            let mut within_spread = true;
            for k in 0..3 {
                let ((mg, sg), (mf, sf)) = (mean_sd(&g[k]), mean_sd(&f[k]));
                let rel = (mg - mf).abs() / mf.abs();
                if rel > worst.0 {
                    worst = (rel, k);
                }
                let n = SEEDS.len() as f64;
                let standard_error = (sg * sg / n + sf * sf / n).sqrt();
                if rel > CONVERGENCE_TOLERANCE && (mg - mf).abs() > 2.0 * standard_error {
                    within_spread = false;
                }
            }
            let verdict = if worst.0 <= CONVERGENCE_TOLERANCE {
                "converged"
            } else if within_spread {
                "within the seed-to-seed spread"
            } else {
                "not converged"
            };
            (
                format!("{:.1}% ({})", worst.0 * 100.0, labels[worst.1]),
                verdict,
            )
        }
        (None, _) => ("–".to_string(), "refused"),
        (Some(_), None) => ("–".to_string(), "the finer runs stop"),
    }
}

/// Heights between the main table's, below one gravitational-viscous length, where the
/// default numerics run: the same comparison against 2× finer numerics.
fn between_heights(duration: f64, from: f64) {
    println!(
        "Between the main table's heights (below one gravitational-viscous length, where the defaults run): default against 2× finer, the same measures and seeds."
    );
    println!();
    println!(
        "| configuration | surface tension | h (cm) | default numerics | 2× finer | max difference of the means | verdict |"
    );
    println!("|---|---|---|---|---|---|---|");
    let rows: [(&str, &[f64]); 2] = [
        (
            "ribe-2006",
            &[0.03, 0.06, 0.07, 0.075, 0.08, 0.085, 0.09, 0.095],
        ),
        ("seed-5pas", &[0.01]),
    ];
    for (name, heights) in rows {
        for surface_tension in [true, false] {
            for &h in heights {
                let (mut given, mut finer) = (Vec::new(), Vec::new());
                for seed in SEEDS {
                    let mut p = SimParams::named(name).expect("a named configuration");
                    p.surface_tension = surface_tension;
                    p.numerics.jitter_seed = seed;
                    let study = convergence_study(&p, h, duration, from);
                    given.push(study.given);
                    finer.push(study.finer);
                }
                let (diff, verdict) = verdict(&given, &finer);
                println!(
                    "| {name} | {} | {:.1} | {} | {} | {diff} | {verdict} |",
                    if surface_tension { "on" } else { "off" },
                    h * 100.0,
                    cell(&given),
                    cell(&finer),
                );
            }
        }
    }
    println!();
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    // Only the last table (coil or fold), for a rerun of it alone.
    let shapes_only = std::env::args().any(|a| a == "--coil-or-fold-only");
    let (duration, from) = if quick { (8.0, 4.0) } else { (20.0, 12.0) };
    // Only the table of heights between the main table's, for a rerun of it alone.
    let between_only = std::env::args().any(|a| a == "--between-only");
    if between_only {
        between_heights(duration, from);
        return;
    }
    if !shapes_only {
        println!(
            "Still nozzle, {duration} s, deposit measured over {from}–{duration} s, jitter seeds {SEEDS:?}. Cells: laying speed (cm/s) / radius of gyration (mm) / turning frequency (Hz), mean ± sd over the seeds. Verdict: converged when the means agree within 5%; within the seed-to-seed spread when a larger difference is under twice its standard error."
        );
        println!();
        println!(
            "| configuration | surface tension | h (cm) | default numerics | 2× finer | max difference of the means | verdict |"
        );
        println!("|---|---|---|---|---|---|---|");
        for (name, deposit_bend) in [
            ("ribe-2006", false),
            ("seed-5pas", false),
            ("seed-5pas", true),
        ] {
            for surface_tension in [true, false] {
                for h in HEIGHTS_M {
                    let (mut given, mut finer) = (Vec::new(), Vec::new());
                    for seed in SEEDS {
                        let mut p = SimParams::named(name).expect("a named configuration");
                        p.surface_tension = surface_tension;
                        p.numerics.jitter_seed = seed;
                        p.numerics.resolve_deposit_bend = deposit_bend;
                        let study = convergence_study(&p, h, duration, from);
                        given.push(study.given);
                        finer.push(study.finer);
                    }
                    let (diff, verdict) = verdict(&given, &finer);
                    let label = if deposit_bend {
                        format!("{name}, resolve_deposit_bend")
                    } else {
                        name.to_string()
                    };
                    println!(
                        "| {label} | {} | {:.1} | {} | {} | {diff} | {verdict} |",
                        if surface_tension { "on" } else { "off" },
                        h * 100.0,
                        cell(&given),
                        cell(&finer),
                    );
                }
            }
        }
        println!();
        println!(
            "Above one gravitational-viscous length (ν²/g)^(1/3) (10.06 cm for ribe-2006, 1.39 cm for seed-5pas) the default numerics are refused (`numerics.inertial_height_lengths`); there {INERTIAL_FINENESS}× finer numerics (`SimParams::refined({INERTIAL_FINENESS:.1})`) run, against 2× finer still:"
        );
        println!();
        println!(
            "| configuration | surface tension | h (cm) | h / (ν²/g)^(1/3) | {INERTIAL_FINENESS}× finer | {}× finer | max difference of the means | verdict |",
            2.0 * INERTIAL_FINENESS
        );
        println!("|---|---|---|---|---|---|---|---|");
        for (name, surface_tension, h) in INERTIAL_ROWS {
            let (mut given, mut finer) = (Vec::new(), Vec::new());
            let mut p = SimParams::named(name).expect("a named configuration");
            p.surface_tension = surface_tension;
            for seed in SEEDS {
                p.numerics.jitter_seed = seed;
                let study = convergence_study(&p.refined(INERTIAL_FINENESS), h, duration, from);
                given.push(study.given);
                finer.push(study.finer);
            }
            let (diff, verdict) = verdict(&given, &finer);
            println!(
                "| {name} | {} | {:.1} | {:.2} | {} | {} | {diff} | {verdict} |",
                if surface_tension { "on" } else { "off" },
                h * 100.0,
                h / p.viscous_gravity_length_m(),
                cell(&given),
                cell(&finer),
            );
        }
        println!();
        println!(
            "Not run: seed-5pas without surface tension at 5, 10 and 12.5 cm at {INERTIAL_FINENESS}× and {}× (one 20 s run at {INERTIAL_FINENESS}× takes 36 s at 5 cm and more than 300 s at 10 cm on one core here).",
            2.0 * INERTIAL_FINENESS
        );
        println!();
    }
    let figures = concat!(env!("CARGO_MANIFEST_DIR"), "/../../target/convergence");
    if let Err(e) = std::fs::create_dir_all(figures) {
        eprintln!("{figures}: {e}");
    }
    println!(
        "seed-5pas without surface tension: coil or fold (jitter seed 0; deposits over the window as SVG in target/convergence/; the default numerics are refused at all three heights, above one gravitational-viscous length, and {INERTIAL_FINENESS}× finer ones run; at 10 cm one {INERTIAL_FINENESS}× run of 8 s, measured over 4–8 s, is all that was afforded):"
    );
    println!();
    println!(
        "| h (cm) | default numerics | {INERTIAL_FINENESS}× finer, no jitter | {INERTIAL_FINENESS}× finer, jitter 0.05 (the default) | {INERTIAL_FINENESS}× finer with resolve_deposit_bend, jitter 0.05 |"
    );
    println!("|---|---|---|---|---|");
    for h in [0.02, 0.05, 0.10] {
        let mut p = SimParams::seed_5pas();
        p.surface_tension = false;
        let cm = h * 100.0;
        let default = shape(
            p,
            h,
            duration,
            from,
            &format!("{figures}/seed-5pas-no-st-{cm:.0}cm.svg"),
        );
        let mut cells = vec![default];
        if h < 0.08 {
            let finer = p.refined(INERTIAL_FINENESS);
            let mut still = finer;
            still.numerics.nozzle_jitter_rel = 0.0;
            let mut bend = finer;
            bend.numerics.resolve_deposit_bend = true;
            for (params, suffix) in [(still, "-no-jitter"), (finer, ""), (bend, "-deposit-bend")] {
                cells.push(shape(
                    params,
                    h,
                    duration,
                    from,
                    &format!("{figures}/seed-5pas-no-st-{cm:.0}cm-4x{suffix}.svg"),
                ));
            }
        } else {
            // A 4x run here costs minutes per simulated second: one run, 8 s (window 4-8 s).
            cells.push("not run".to_string());
            cells.push(format!(
                "8 s run: {}",
                shape(
                    p.refined(INERTIAL_FINENESS),
                    h,
                    8.0,
                    4.0,
                    &format!("{figures}/seed-5pas-no-st-{cm:.0}cm-4x-8s.svg"),
                )
            ));
            cells.push("not run".to_string());
        }
        println!("| {cm:.0} | {} |", cells.join(" | "));
    }
}
