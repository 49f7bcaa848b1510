//! What printability advice costs and measures: `cargo bench -p viscous-thread --bench steady`
//! runs `resolution::steady_deposit` (a still nozzle, 16 s simulated, the last 6 s measured) at
//! each height the advice looks at, for both named configurations, and prints a Markdown table
//! of coil radius R(h), laying speed U_c(h), frequency and whether it coils, with the wall and
//! on-CPU time of each measurement (a bench binary: whole-run figures, not criterion samples).

use std::time::Instant;

use viscous_thread::SimParams;
use viscous_thread::resolution::steady_deposit;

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

fn main() {
    let heights_m = [
        0.005, 0.01, 0.015, 0.02, 0.03, 0.04, 0.05, 0.07, 0.10, 0.125,
    ];
    println!(
        "| configuration | h (cm) | R (mm) | U_c (cm/s) | f (Hz) | coils | wall (s) | CPU (s) |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for name in ["ribe-2006", "seed-5pas"] {
        let params = SimParams::named(name).expect("a named configuration");
        for h in heights_m {
            let (wall, cpu) = (Instant::now(), cpu_s());
            let measured = steady_deposit(params, h);
            let (wall_s, cpu_s) = (wall.elapsed().as_secs_f64(), cpu_s() - cpu);
            match measured {
                Ok(d) => println!(
                    "| {name} | {:.1} | {:.2} | {:.2} | {:.2} | {} | {wall_s:.2} | {cpu_s:.2} |",
                    h * 100.0,
                    d.coil_radius_m * 1e3,
                    d.laying_speed_m_s * 100.0,
                    d.frequency_hz,
                    if d.coiling {
                        "yes"
                    } else {
                        "no (fold/meander)"
                    },
                ),
                Err(e) => println!(
                    "| {name} | {:.1} | — | — | — | {} | {wall_s:.2} | {cpu_s:.2} |",
                    h * 100.0,
                    viscous_thread::resolution::summary_of(&e)
                ),
            }
        }
    }
}
