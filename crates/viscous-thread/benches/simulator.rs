//! Simulator benchmark (a bench binary, not criterion: the quantities are whole-run figures).
//! `cargo bench -p viscous-thread --bench simulator` prints a Markdown table of real-time
//! factor, time per step and active vertices with a still nozzle; cost per simulated second
//! early and late in a 60 s run; snapshot/restore time; the laying speed U_c = ΩR; and the
//! linearly implicit step against two linearisations per step.
//!
//! Both wall-clock and on-CPU time are given: the development machine is shared, so wall time
//! includes waiting for a core; CPU time (from /proc/thread-self/schedstat) is what one
//! uncontended core would take.

use std::time::Instant;

use viscous_thread::analysis::measure_coil;
use viscous_thread::{NozzlePose, SimParams, Simulation};

/// On-CPU time of this thread in s (Linux), or NaN elsewhere.
fn cpu_s() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| {
            s.split_whitespace()
                .next()
                .and_then(|v| v.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |ns| ns * 1e-9)
}

struct Measured {
    wall_s: f64,
    cpu_s: f64,
    steps: u64,
    mean_nodes: f64,
    sim_s: f64,
}

/// Advance `sim` by `duration` with a still nozzle and measure.
fn measure(sim: &mut Simulation, duration: f64) -> Result<Measured, viscous_thread::SimError> {
    let steps0 = sim.stats().steps;
    let nodes0 = sim.stats().mean_active_nodes * steps0 as f64;
    let t0 = sim.time_s();
    let (w, c) = (Instant::now(), cpu_s());
    sim.advance([0.0; 5], duration)?;
    let (wall_s, cpu) = (w.elapsed().as_secs_f64(), cpu_s() - c);
    let st = sim.stats();
    let steps = st.steps - steps0;
    Ok(Measured {
        wall_s,
        cpu_s: cpu,
        steps,
        mean_nodes: (st.mean_active_nodes * st.steps as f64 - nodes0) / steps as f64,
        sim_s: sim.time_s() - t0,
    })
}

fn row(name: &str, m: &Measured) {
    println!(
        "| {name} | {:.1} | {:.0} | {:.0} | {:.1} | {:.1} | {:.1} |",
        m.mean_nodes,
        m.steps as f64 / m.sim_s,
        m.cpu_s / m.steps as f64 * 1e6,
        m.sim_s / m.wall_s,
        m.sim_s / m.cpu_s,
        m.wall_s / m.steps as f64 * 1e6,
    );
}

fn main() {
    // `cargo bench` passes --bench; nothing else is configurable.
    println!("### Still nozzle: real-time factor (warm-up 5 s, then 10 s measured)\n");
    println!(
        "| case | mean active vertices | steps per sim-s | CPU µs/step | RTF wall | RTF CPU | wall µs/step |"
    );
    println!("|---|---|---|---|---|---|---|");
    for (name, params, h) in [
        ("ribe-2006, h = 2 cm", SimParams::ribe_2006(), 0.02),
        ("ribe-2006, h = 5 cm", SimParams::ribe_2006(), 0.05),
        ("ribe-2006, h = 10 cm", SimParams::ribe_2006(), 0.10),
    ] {
        let mut sim = Simulation::new(params, NozzlePose::at_height(h)).unwrap();
        sim.advance([0.0; 5], 5.0).unwrap();
        row(name, &measure(&mut sim, 10.0).unwrap());
    }
    // The seed fluid at 5 cm pinches off near 1.4 s (see tests/coiling.rs): measure 0.2–1.2 s.
    {
        let mut sim = Simulation::new(SimParams::seed_5pas(), NozzlePose::at_height(0.05)).unwrap();
        sim.advance([0.0; 5], 0.2).unwrap();
        match measure(&mut sim, 1.0) {
            Ok(m) => row("seed-5pas, h = 5 cm (0.2–1.2 s)", &m),
            Err(e) => println!("| seed-5pas, h = 5 cm | failed: {e} | | | | | |"),
        }
    }

    println!(
        "\n### Trainer-like use: 0.01 s control periods, moving nozzle (after a 5 s still warm-up)\n"
    );
    println!(
        "| case | steps per sim-s | wall µs per control period | real-time factor (wall) | real-time factor (CPU) |"
    );
    println!("|---|---|---|---|---|");
    for (name, h) in [
        ("ribe-2006, h = 2 cm", 0.02),
        ("ribe-2006, h = 5 cm", 0.05),
        ("ribe-2006, h = 7 cm", 0.07),
    ] {
        let mut sim = Simulation::new(SimParams::ribe_2006(), NozzlePose::at_height(h)).unwrap();
        sim.advance([0.0; 5], 5.0).unwrap();
        let steps0 = sim.stats().steps;
        let (w, c) = (Instant::now(), cpu_s());
        for k in 0..1000 {
            let t = k as f64 * 0.01;
            sim.advance(
                [
                    0.02 * (1.3 * t).cos(),
                    0.02 * (0.7 * t).sin(),
                    0.0,
                    0.0,
                    0.0,
                ],
                0.01,
            )
            .unwrap();
        }
        let (wall, cpu) = (w.elapsed().as_secs_f64(), cpu_s() - c);
        let steps = sim.stats().steps - steps0;
        println!(
            "| {name} | {:.0} | {:.0} | {:.1} | {:.1} |",
            steps as f64 / 10.0,
            wall / 1000.0 * 1e6,
            10.0 / wall,
            10.0 / cpu
        );
    }

    println!("\n### Cost per simulated second against printed length (ribe-2006, h = 5 cm)\n");
    println!("| interval | deposited points at end | CPU s per sim-s | wall s per sim-s |");
    println!("|---|---|---|---|");
    let mut sim = Simulation::new(SimParams::ribe_2006(), NozzlePose::at_height(0.05)).unwrap();
    for (from, to) in [(0.0, 10.0), (10.0, 50.0), (50.0, 60.0)] {
        let m = measure(&mut sim, to - from).unwrap();
        println!(
            "| {from:.0}–{to:.0} s | {} | {:.4} | {:.4} |",
            sim.deposited_len(),
            m.cpu_s / m.sim_s,
            m.wall_s / m.sim_s
        );
    }

    println!("\n### Snapshot (Clone) and restore\n");
    println!("| state | deposited points | snapshot µs | restore µs |");
    println!("|---|---|---|---|");
    let mut fresh = Simulation::new(SimParams::ribe_2006(), NozzlePose::at_height(0.05)).unwrap();
    fresh.advance([0.0; 5], 5.0).unwrap();
    for (name, state) in [("after 5 s", &fresh), ("after 60 s", &sim)] {
        let reps = 200;
        let w = Instant::now();
        let mut snaps = Vec::with_capacity(reps);
        for _ in 0..reps {
            snaps.push(state.clone());
        }
        let snap_us = w.elapsed().as_secs_f64() / reps as f64 * 1e6;
        let mut target = fresh.clone();
        let w = Instant::now();
        for s in &snaps {
            target.clone_from(s);
        }
        let restore_us = w.elapsed().as_secs_f64() / reps as f64 * 1e6;
        println!(
            "| {name} | {} | {snap_us:.1} | {restore_us:.1} |",
            state.deposited_len()
        );
    }

    println!(
        "\n### Laying speed U_c = ΩR on a still plate (ribe-2006; 20 s, measured over 12–20 s)\n"
    );
    println!("| h | f (Hz) | R (mm) | a1 (mm) | U_c (cm/s) | ΩRπa1²/Q |");
    println!("|---|---|---|---|---|---|");
    let p = SimParams::ribe_2006();
    for h in [0.02, 0.05, 0.07, 0.10] {
        let mut s = Simulation::new(p, NozzlePose::at_height(h)).unwrap();
        s.advance([0.0; 5], 20.0).unwrap();
        let m = measure_coil(&s.deposited(), 12.0).unwrap();
        println!(
            "| {:.0} cm | {:.3} | {:.3} | {:.4} | {:.3} | {:.4} |",
            h * 100.0,
            m.frequency_hz,
            m.radius_m * 1e3,
            m.thread_radius_m * 1e3,
            m.laying_speed_m_s * 100.0,
            m.omega_rad_s * m.radius_m * std::f64::consts::PI * m.thread_radius_m.powi(2)
                / p.nozzle.flow_rate_m3_s
        );
    }

    println!(
        "\n### Linearly implicit (1 linearisation) vs 2 linearisations per step (ribe-2006, h = 5 cm, 20 s)\n"
    );
    println!(
        "| iterations | dt_max (ms) | deformation/step | f (Hz) | R (mm) | U_c (cm/s) | CPU µs/step | RTF CPU |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for (iterations, dt_max, deformation) in [(1, 1e-2, 0.1), (2, 1e-2, 0.1), (1, 2e-3, 0.05)] {
        let mut p = SimParams::ribe_2006();
        p.numerics.iterations = iterations;
        p.numerics.dt_max_s = dt_max;
        p.numerics.deformation_per_step = deformation;
        let mut s = Simulation::new(p, NozzlePose::at_height(0.05)).unwrap();
        let m = measure(&mut s, 20.0).unwrap();
        let c = measure_coil(&s.deposited(), 12.0).unwrap();
        println!(
            "| {iterations} | {:.0} | {deformation} | {:.3} | {:.3} | {:.3} | {:.0} | {:.1} |",
            dt_max * 1e3,
            c.frequency_hz,
            c.radius_m * 1e3,
            c.laying_speed_m_s * 100.0,
            m.cpu_s / m.steps as f64 * 1e6,
            m.sim_s / m.cpu_s
        );
    }
}
