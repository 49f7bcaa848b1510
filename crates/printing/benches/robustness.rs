//! What the noise study in every result costs: `cargo bench -p printing --bench robustness`
//! prints follow-tangent on the paper's decaying sine at 5 cm and on a 3 cm circle at 5 cm,
//! then 20 open-loop replays of its path with 5% multiplicative velocity noise (as a job's
//! result does), with wall and process CPU time and the spread of the prints (a bench binary:
//! whole-run figures).

use std::time::Instant;

use pattern::{Normalisation, TargetSpec};
use printing::baselines::{self, Baseline};
use printing::robustness::{commands_of, noise_study};
use printing::{EnvConfig, PrintingEnv};

/// CPU time of this process in s (Linux /proc/self/stat utime + stime), or NaN elsewhere.
fn cpu_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = stat.rsplit(')').next().unwrap_or("");
    let fields: Vec<&str> = after.split_whitespace().collect();
    match (fields.get(11), fields.get(12)) {
        (Some(u), Some(s)) => {
            (u.parse::<f64>().unwrap_or(f64::NAN) + s.parse::<f64>().unwrap_or(f64::NAN)) / 100.0
        }
        _ => f64::NAN,
    }
}

fn main() {
    println!(
        "| task | base print (s wall) | 20 noisy replays (s wall / s CPU) | mean deviation base → noisy (mm) | Hausdorff base → noisy (mm) |"
    );
    println!("|---|---|---|---|---|");
    for (name, spec) in [
        ("sine, 5 cm", r#"{"preset": "sine"}"#),
        ("circle, 5 cm", r#"{"preset": "circle", "radius_m": 0.015}"#),
    ] {
        let spec: TargetSpec = serde_json::from_str(spec).expect("a preset");
        let target = pattern::load_target(&spec, &Normalisation::default()).expect("a target");
        let mut cfg = EnvConfig::straight_line(target.length_m, 0.05).expect("a config");
        cfg.target = target.curve;
        cfg.height_m = 0.05;
        let mut env = PrintingEnv::new(cfg).expect("the thread stabilises");
        let t = Instant::now();
        baselines::run(&mut env, Baseline::FollowTangent, 0.005);
        let base_s = t.elapsed().as_secs_f64();
        let m = env.metrics().expect("scored");
        let commands = commands_of(&env.recording().expect("recorded").nozzle);
        let (w, c) = (Instant::now(), cpu_s());
        let study = noise_study(&mut env, &commands, 20, 0.05, 0);
        let (wall, cpu) = (w.elapsed().as_secs_f64(), cpu_s() - c);
        let dev = study.mean_deviation_m.expect("scored runs");
        let haus = study.hausdorff_m.expect("scored runs");
        println!(
            "| {name} | {base_s:.2} | {wall:.1} / {cpu:.1} | {:.2} → {:.2} ± {:.2} | {:.2} → {:.2} ± {:.2} |",
            m.mean_deviation_m * 1e3,
            dev.mean * 1e3,
            dev.sd * 1e3,
            m.hausdorff_m * 1e3,
            haus.mean * 1e3,
            haus.sd * 1e3
        );
    }
}
