//! Learning benchmarks (BENCHMARKS.md "## Learning"): a bench binary, run with
//! `cargo bench -p trainer --bench learning -- <case> [options]`.
//!
//! Cases: `suite` (the learning suite with the job defaults: every controller on twelve tasks,
//! `--seeds N`, `--tasks a,b`, `--episodes N`, `--generations N`, `--out DIR`; a table, a CSV
//! and one PNG per task and seed), `ablate` (V-RACER's choices one at a time on `--task`),
//! `line` (paper Fig. 2A straight line, h = 7 cm, vx/vy bounded by `--bound`), `sine`
//! (the decaying sine with vx, vy, vz), `cursive` (the word at `--height`), `throughput`, `utd`
//! (update-to-data ratios with and without the collector thread), `equal-cpu` (V-RACER on the ILC
//! plan against refine at the same process CPU).
//! Options: `--episodes N`, `--bound M_S`, `--height M`, `--network mlp|lstm`,
//! `--observation paper|rich`, `--eval-every N`, `--seed N`, `--threads N`, `--length M`,
//! `--batch N`, `--min-steps N`, `--lr X`, `--grad-ratio X` (gradient steps per environment
//! step, default 1), `--csv PATH`.

mod pictures;

use std::collections::HashMap;
use std::time::Instant;
use trainer::{Dof, EnvConfig, NetworkKind, Observation, TrainConfig, Trainer, VracerConfig};

fn arg<T: std::str::FromStr>(args: &HashMap<String, String>, key: &str, default: T) -> T {
    args.get(key)
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn target(name: &str, length_m: f64) -> pattern::Polyline {
    let spec: pattern::TargetSpec = match name {
        "sine" => {
            serde_json::from_value(serde_json::json!({"preset": "sine", "length_m": length_m}))
                .unwrap()
        }
        "cursive" => {
            serde_json::from_value(serde_json::json!({"preset": "cursive", "width_m": length_m}))
                .unwrap()
        }
        _ => serde_json::from_value(serde_json::json!({"preset": "line", "length_m": length_m}))
            .unwrap(),
    };
    let norm = pattern::Normalisation::default();
    pattern::load_target(&spec, &norm)
        .expect("preset target")
        .curve
}

fn main() {
    let raw: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--bench")
        .collect();
    let case = raw.first().cloned().unwrap_or_else(|| "line".into());
    let mut args = HashMap::new();
    let mut it = raw.iter().skip(1);
    while let Some(k) = it.next() {
        if let Some(v) = it.next() {
            args.insert(k.trim_start_matches("--").to_string(), v.clone());
        }
    }
    let threads: usize = arg(&args, "threads", 1);
    tch::set_num_threads(threads as i32);
    if case == "suite" {
        suite(&args);
        return;
    }
    if case == "ablate" {
        ablate(&args);
        return;
    }
    if case == "utd" {
        update_to_data(&args);
        return;
    }
    if case == "equal-cpu" {
        equal_cpu(&args);
        return;
    }
    let network = match arg(&args, "network", "mlp".to_string()).as_str() {
        "lstm" => NetworkKind::Lstm,
        _ => NetworkKind::Mlp,
    };
    let observation = match arg(&args, "observation", "paper".to_string()).as_str() {
        "rich" => Observation::Rich,
        _ => Observation::Paper,
    };
    let bound: f64 = arg(&args, "bound", 0.05);
    let height: f64 = arg(&args, "height", 0.07);
    let (name, default_len) = match case.as_str() {
        "sine" => ("sine", 0.08),
        "cursive" => ("cursive", 0.10),
        _ => ("line", 0.05),
    };
    let length: f64 = arg(&args, "length", default_len);
    let mut env = EnvConfig::straight_line(length, bound).unwrap();
    env.target = target(name, length);
    env.height_m = height;
    env.min_height_m = arg(&args, "min-height", 0.02f64.min(height));
    env.max_height_m = arg(&args, "max-height", 0.10f64.max(height));
    env.observation = observation;
    env.max_steps = arg(&args, "max-steps", 3000);
    if case == "sine" {
        env.dof = vec![Dof::Vx, Dof::Vy, Dof::Vz];
    }
    let learner = VracerConfig {
        batch_size: arg(&args, "batch", 256),
        buffer_min_steps: arg(&args, "min-steps", 4096),
        learning_rate: arg(&args, "lr", 1e-4),
        grad_steps_per_env_step: arg(&args, "grad-ratio", 1.0),
        ..VracerConfig::default()
    };
    let cfg = TrainConfig {
        env,
        learner,
        network,
        episodes: arg(&args, "episodes", 100),
        seed: arg(&args, "seed", 1),
        eval_every: arg(&args, "eval-every", 5),
        torch_threads: Some(threads),
        follow_speed_m_s: 0.005,
        algorithm: trainer::Algorithm::Vracer,
        action: trainer::ActionKind::Absolute,
        base: trainer::BaseKind::FollowTangent,
        refine: trainer::RefineConfig::default(),
        residual: trainer::ResidualConfig::default(),
        init: trainer::InitKind::Scratch,
        base_lag_turns: Vec::new(),
        mirror_averaged_policy: false,
        fine_tune_critic_first: None,
    };
    if case == "throughput" {
        throughput(cfg);
        return;
    }
    let started = Instant::now();
    let mut trainer = Trainer::new(cfg.clone()).expect("trainer");
    let lead = *trainer.env().lead_in();
    println!(
        "case {case} network {network:?} observation {observation:?} bound {bound} m/s height {height} m"
    );
    println!(
        "lead-in: {lead:?} (stabilised in {:.2} s wall)",
        started.elapsed().as_secs_f64()
    );
    println!(
        "target length {:.4} m, observation dimension {}",
        trainer.env().target().length_m(),
        trainer.env().observation_dim()
    );
    // follow's mean deviation, for the 5x criterion
    let mut probe = Trainer::new(TrainConfig {
        episodes: 0,
        ..cfg.clone()
    })
    .unwrap();
    let base = probe.finish().unwrap();
    let follow_dev = base.baselines[0].metrics.mean_deviation_m;
    println!(
        "follow mean deviation {follow_dev:.3e} m, follow-lagged {:.3e} m",
        base.baselines[1].metrics.mean_deviation_m
    );
    let csv_path: String = arg(&args, "csv", String::new());
    let mut csv = String::from(
        "episode,return,length_steps,printed_length_m,beta,far_fraction,sigma,wall_time_s,eval_return,eval_mean_deviation_m\n",
    );
    let mut reached: Option<(usize, f64)> = None;
    let train_start = Instant::now();
    for _ in 0..cfg.episodes {
        let r = trainer.run_episode().unwrap();
        csv.push_str(&format!(
            "{},{:.6e},{},{:.5},{:.4},{:.4},{:.4},{:.3},{},{}\n",
            r.episode,
            r.episode_return,
            r.length_steps,
            r.printed_length_m,
            r.beta,
            r.far_policy_fraction,
            r.sigma,
            r.wall_time_s,
            r.eval_return
                .map(|v| format!("{v:.6e}"))
                .unwrap_or_default(),
            r.eval_mean_deviation_m
                .map(|v| format!("{v:.4e}"))
                .unwrap_or_default()
        ));
        if let Some(dev) = r.eval_mean_deviation_m {
            println!(
                "ep {:4} ret {:.3e} eval {:.3e} dev {:.3e} m steps {} beta {:.3} far {:.3} sigma {:.3} t {:.1}s",
                r.episode,
                r.episode_return,
                r.eval_return.unwrap(),
                dev,
                r.length_steps,
                r.beta,
                r.far_policy_fraction,
                r.sigma,
                train_start.elapsed().as_secs_f64()
            );
            // an evaluation that ended on an invalid height (return ≤ −L²) does not count
            let length = trainer.env().target().length_m();
            if reached.is_none()
                && dev * 5.0 <= follow_dev
                && r.eval_return.unwrap() > -length * length
            {
                reached = Some((r.episode + 1, train_start.elapsed().as_secs_f64()));
            }
        }
    }
    let outcome = trainer.finish().unwrap();
    let total = train_start.elapsed().as_secs_f64();
    if !csv_path.is_empty() {
        std::fs::write(&csv_path, csv).unwrap();
    }
    println!(
        "training wall time {total:.1} s for {} episodes, {} gradient steps",
        cfg.episodes,
        trainer.learner().grad_steps()
    );
    match reached {
        Some((ep, t)) => println!("5x below follow's mean deviation after {ep} episodes, {t:.1} s"),
        None => println!("5x below follow's mean deviation: not reached"),
    }
    println!(
        "{:<14} {:>12} {:>12} {:>12} {:>10} {:>10} {:>8}",
        "run", "mean_dev_m", "frechet_m", "reward_m2", "print_s", "printed_m", "v*"
    );
    for r in std::iter::once(&outcome.policy).chain(&outcome.baselines) {
        let m = &r.metrics;
        println!(
            "{:<14} {:>12.3e} {:>12.3e} {:>12.3e} {:>10.2} {:>10.4} {:>8.4}",
            r.name,
            m.mean_deviation_m,
            m.frechet_m,
            m.reward,
            r.print_time_s,
            m.printed_length_m,
            m.v_star.unwrap_or(f64::NAN)
        );
    }
    println!("best policy from episode {:?}", outcome.best_episode);
}

/// On-CPU time of this thread, s (`/proc/thread-self/schedstat`; libtorch with one intra-op
/// thread computes in the calling thread), so figures survive a loaded machine.
fn cpu_s() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| {
            s.split_whitespace()
                .next()
                .and_then(|v| v.parse::<f64>().ok())
        })
        .map(|ns| ns * 1e-9)
        .unwrap_or(f64::NAN)
}

/// CPU time of the whole process so far (every thread, joined ones included), s.
fn process_cpu_s() -> f64 {
    // /proc/self/stat fields 14 and 15 (utime, stime) in clock ticks; the name field (2) may
    // hold spaces, so count from the closing parenthesis.
    let ticks_per_s = 100.0; // USER_HZ on Linux
    std::fs::read_to_string("/proc/self/stat")
        .ok()
        .and_then(|s| {
            let rest = s.rsplit_once(')')?.1.split_whitespace().collect::<Vec<_>>();
            let utime: f64 = rest.get(11)?.parse().ok()?;
            let stime: f64 = rest.get(12)?.parse().ok()?;
            Some((utime + stime) / ticks_per_s)
        })
        .unwrap_or(f64::NAN)
}

fn throughput(cfg: TrainConfig) {
    use trainer::env::Environment;
    let mut env = trainer::PrintingEnv::new(cfg.env.clone()).unwrap();
    let bounds = env.action_bounds();
    let t = Instant::now();
    let c = cpu_s();
    let mut steps = 0usize;
    while t.elapsed().as_secs_f64() < 5.0 {
        env.reset().unwrap();
        loop {
            steps += 1;
            let a: Vec<f64> = bounds.iter().map(|(_, hi)| 0.8 * hi).collect();
            if env.step(&[a[0], 0.0]).unwrap().end.is_some() {
                break;
            }
        }
    }
    println!(
        "environment: {:.0} steps/s wall, {:.0} steps/s CPU (straight line, vx = 0.8 bound)",
        steps as f64 / t.elapsed().as_secs_f64(),
        steps as f64 / (cpu_s() - c)
    );
    for kind in [NetworkKind::Mlp, NetworkKind::Lstm] {
        let mut learner_cfg = cfg.learner.clone();
        learner_cfg.buffer_min_steps = 2 * learner_cfg.batch_size;
        let mut learner =
            trainer::Vracer::new(learner_cfg, kind, env.obs_dim(), &env.action_bounds(), 1)
                .unwrap();
        // fill the buffer from the printing environment with the untrained policy
        while learner.buffer().stored_steps() < 2 * cfg.learner.batch_size {
            let obs = env.reset().unwrap();
            learner.begin_episode(&obs).unwrap();
            loop {
                let act = learner.act();
                let step = env.step(&act.action).unwrap();
                learner
                    .record(&act, step.reward, &step.obs, step.end)
                    .unwrap();
                if step.end.is_some() {
                    break;
                }
            }
        }
        let t = Instant::now();
        let c = cpu_s();
        let mut n = 0;
        while t.elapsed().as_secs_f64() < 5.0 {
            learner.train_step().unwrap();
            n += 1;
        }
        let grad = n as f64 / t.elapsed().as_secs_f64();
        let grad_cpu = n as f64 / (cpu_s() - c);
        let batch: Vec<(usize, usize)> = (0..cfg.learner.batch_size)
            .map(|t| (0, t % learner.buffer().episodes()[0].len()))
            .collect();
        let t = Instant::now();
        let c = cpu_s();
        let mut f = 0;
        while t.elapsed().as_secs_f64() < 2.0 {
            std::hint::black_box(learner.importance_weights(&batch));
            f += 1;
        }
        println!(
            "{kind:?}: forward-only minibatch {:.2} ms wall, {:.2} ms CPU",
            1e3 * t.elapsed().as_secs_f64() / f as f64,
            1e3 * (cpu_s() - c) / f as f64
        );
        let history: Vec<f64> = learner.buffer().episodes()[0].states.clone();
        let t = Instant::now();
        let c = cpu_s();
        let mut k = 0;
        while t.elapsed().as_secs_f64() < 2.0 {
            std::hint::black_box(learner.act_deterministic(&history));
            k += 1;
        }
        println!(
            "{kind:?}: {grad:.0} gradient steps/s wall, {grad_cpu:.0} CPU (batch {}); {:.0} actions/s wall, {:.0} CPU",
            cfg.learner.batch_size,
            k as f64 / t.elapsed().as_secs_f64(),
            k as f64 / (cpu_s() - c)
        );
    }
}

/// One task of the learning suite (issue "Learning that writes", BENCHMARKS.md).
struct SuiteTask {
    name: &'static str,
    target: serde_json::Value,
    height_m: f64,
    dof: Vec<Dof>,
}

fn figure_eight() -> serde_json::Value {
    // Lemniscate of Bernoulli 3 cm wide, from its crossing point.
    let a = 0.015;
    let points: Vec<[f64; 2]> = (0..=400)
        .map(|i| {
            let t = std::f64::consts::FRAC_PI_2 + std::f64::consts::TAU * i as f64 / 400.0;
            let d = 1.0 + t.sin().powi(2);
            [a * t.cos() / d, a * t.sin() * t.cos() / d]
        })
        .collect();
    serde_json::json!({ "points_m": points })
}

fn staircase() -> serde_json::Value {
    // Three 1 cm steps: 70 mm of right angles.
    let mm = |x: f64, y: f64| [x * 1e-3, y * 1e-3];
    serde_json::json!({ "points_m": [
        mm(0.0, 0.0), mm(10.0, 0.0), mm(10.0, 10.0), mm(20.0, 10.0), mm(20.0, 20.0),
        mm(30.0, 20.0), mm(30.0, 30.0), mm(40.0, 30.0)
    ] })
}

fn suite_tasks() -> Vec<SuiteTask> {
    use serde_json::json;
    let xy = vec![Dof::Vx, Dof::Vy];
    let task = |name, target, height_m, dof: &Vec<Dof>| SuiteTask {
        name,
        target,
        height_m,
        dof: dof.clone(),
    };
    let cambridge = json!({"preset": "cursive", "text": "Cambridge", "width_m": 0.10});
    vec![
        task(
            "line-7cm",
            json!({"preset": "line", "length_m": 0.05}),
            0.07,
            &xy,
        ),
        task(
            "sine-vz-5cm",
            json!({"preset": "sine"}),
            0.05,
            &vec![Dof::Vx, Dof::Vy, Dof::Vz],
        ),
        task("cambridge-2cm", cambridge.clone(), 0.02, &xy),
        task("cambridge-4cm", cambridge.clone(), 0.04, &xy),
        task("cambridge-7cm", cambridge.clone(), 0.07, &xy),
        task("cambridge-10cm", cambridge, 0.10, &xy),
        task("peano-5cm", json!({"preset": "peano"}), 0.05, &xy),
        task("eight-5cm", figure_eight(), 0.05, &xy),
        task("staircase-5cm", staircase(), 0.05, &xy),
        task("spiral-5cm", json!({"preset": "spiral"}), 0.05, &xy),
        task("zigzag-5cm", json!({"preset": "zigzag"}), 0.05, &xy),
        task("circle-5cm", json!({"preset": "circle"}), 0.05, &xy),
    ]
}

/// The environment a default job builds for `task` (the worker's conversion: default fluid,
/// 5 cm/s bound, heights 1–12.5 cm, 0.01 s control, episodes capped at 3 × L / 2 mm/s).
fn suite_env(task: &SuiteTask) -> EnvConfig {
    let spec: pattern::TargetSpec = serde_json::from_value(task.target.clone()).unwrap();
    let target = pattern::load_target(&spec, &pattern::Normalisation::default()).unwrap();
    let mut env = EnvConfig::straight_line(target.length_m, 0.05).unwrap();
    env.target = target.curve;
    env.height_m = task.height_m;
    env.min_height_m = 0.01;
    env.max_height_m = 0.125;
    env.dof = task.dof.clone();
    env.max_steps = (3.0 * target.length_m / 0.002 / env.control_period_s).ceil() as usize;
    env
}

const SUITE_COLOURS: [&str; 6] = [
    "#d62728", "#1f77b4", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b",
];

/// Target (grey) and each named rollout's deposit, one panel per rollout side by side at the
/// same scale, as a PNG.
fn suite_png(outcome: &trainer::TrainOutcome, names: &[&str], path: &std::path::Path) {
    let panels: Vec<(&str, Vec<[f64; 2]>)> = names
        .iter()
        .enumerate()
        .filter_map(|(i, name)| {
            let r = outcome.rollouts().find(|r| r.name == *name)?;
            let deposit = r.deposited.iter().map(|p| [p[0], p[1]]).collect();
            Some((SUITE_COLOURS[i % SUITE_COLOURS.len()], deposit))
        })
        .collect();
    pictures::panels_png(&outcome.target, &panels, path);
}

/// `suite [--seeds N] [--first-seed S] [--tasks a,b] [--episodes N] [--generations N] [--base B]
/// [--utd X] [--out DIR]`:
/// every task
/// with the job defaults (refine, then V-RACER residual on the refine plan), one row per
/// controller; medians over seeds in the summary.
fn suite(args: &HashMap<String, String>) {
    let seeds: u64 = arg(args, "seeds", 3);
    let first_seed: u64 = arg(args, "first-seed", 0);
    let only: String = arg(args, "tasks", String::new());
    // the workspace's target/ (a bench runs in its package's directory)
    let default_out =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/learning-suite");
    let out: String = arg(args, "out", default_out.display().to_string());
    let out = std::path::PathBuf::from(out);
    std::fs::create_dir_all(&out).unwrap();
    let names = [
        "policy",
        "refine",
        "follow-tangent",
        "follow-lagged",
        "follow",
    ];
    let mut csv = String::from(
        "task,seed,controller,mean_deviation_m,hausdorff_m,curvature_error,srvf_amplitude,composite_m,v_star,print_time_s,wall_s,delivered\n",
    );
    println!(
        "| task | seed | controller | mean dev (mm) | Hausdorff (mm) | ε | SRVF amp. | composite (mm) | v* | print (s) | wall (s) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for task in suite_tasks() {
        if !only.is_empty() && !only.split(',').any(|t| t == task.name) {
            continue;
        }
        for seed in first_seed..first_seed + seeds {
            let mut cfg = TrainConfig::job_default(suite_env(&task), seed);
            cfg.episodes = arg(args, "episodes", cfg.episodes);
            cfg.refine.cma_generations = arg(args, "generations", cfg.refine.cma_generations);
            cfg.learner.grad_steps_per_env_step =
                arg(args, "utd", cfg.learner.grad_steps_per_env_step);
            if arg(args, "base", "refine".to_string()) == "follow-tangent" {
                // V-RACER alone on follow-tangent (no refine row: compare with a default run's),
                // at the job spec's ratio for that base unless --utd says otherwise
                cfg.base = trainer::BaseKind::FollowTangent;
                cfg.learner.grad_steps_per_env_step = arg(args, "utd", 1.0);
            }
            let started = Instant::now();
            let mut trainer = Trainer::new(cfg).expect("trainer");
            let mut refine_wall = 0.0;
            while !trainer.is_done() {
                let r = trainer.run_episode().expect("step");
                if r.phase != "vracer" {
                    refine_wall += r.wall_time_s;
                }
            }
            let outcome = trainer.finish().expect("finish");
            let wall = started.elapsed().as_secs_f64();
            for name in names {
                let Some(r) = outcome.rollouts().find(|r| r.name == name) else {
                    continue;
                };
                let m = &r.metrics;
                let label = if name == "policy" { "vracer" } else { name };
                let own_wall = match name {
                    "policy" => wall,
                    "refine" => refine_wall,
                    _ => 0.0,
                };
                let delivered = outcome.delivered.controller == name;
                println!(
                    "| {} | {seed} | {label}{} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.4} | {:.2} | {:.0} |",
                    task.name,
                    if delivered { " (delivered)" } else { "" },
                    m.mean_deviation_m * 1e3,
                    m.hausdorff_m * 1e3,
                    m.curvature_error,
                    m.srvf.amplitude_distance,
                    m.composite_score_m * 1e3,
                    m.v_star.unwrap_or(f64::NAN),
                    r.print_time_s,
                    own_wall
                );
                csv.push_str(&format!(
                    "{},{seed},{label},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.6e},{:.4},{:.2},{}\n",
                    task.name,
                    m.mean_deviation_m,
                    m.hausdorff_m,
                    m.curvature_error,
                    m.srvf.amplitude_distance,
                    m.composite_score_m,
                    m.v_star.unwrap_or(f64::NAN),
                    r.print_time_s,
                    own_wall,
                    delivered
                ));
            }
            suite_png(
                &outcome,
                &names,
                &out.join(format!("{}-seed{seed}.png", task.name)),
            );
            std::fs::write(out.join("suite.csv"), &csv).unwrap();
        }
    }
    println!(
        "panels left to right: vracer (red), refine (blue), follow-tangent (green), follow-lagged (orange), follow (purple); target grey"
    );
}

/// `utd [--tasks a,b] [--ratios 0.5,1,2] [--episodes N] [--seed N]`: V-RACER alone (the residual
/// on follow-tangent, as in `ablate`) at each update-to-data ratio, in one thread and with the
/// collector on its own thread: the kept composite score, wall time and the process's CPU time,
/// beside refine's (the default 20 + 40 steps) on the same task.
fn update_to_data(args: &HashMap<String, String>) {
    let tasks: String = arg(args, "tasks", "eight-5cm".to_string());
    let ratios: String = arg(args, "ratios", "0.5,1,2".to_string());
    let episodes: usize = arg(args, "episodes", 300);
    let seed: u64 = arg(args, "seed", 0);
    println!(
        "| task | controller | update-to-data | collector thread | kept composite (mm) | wall (s) | CPU (s) | episodes/s wall |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for name in tasks.split(',') {
        let task = suite_tasks()
            .into_iter()
            .find(|t| t.name == name)
            .expect("a suite task");
        let mut refine_cfg = TrainConfig::job_default(suite_env(&task), seed);
        refine_cfg.algorithm = trainer::Algorithm::Refine;
        let (wall0, cpu0) = (Instant::now(), process_cpu_s());
        let mut trainer = Trainer::new(refine_cfg).expect("trainer");
        while !trainer.is_done() {
            trainer.run_episode().expect("refine step");
        }
        let outcome = trainer.finish().expect("finish");
        println!(
            "| {name} | refine | | | {:.3} | {:.1} | {:.1} | |",
            outcome.policy.metrics.composite_score_m * 1e3,
            wall0.elapsed().as_secs_f64(),
            process_cpu_s() - cpu0
        );
        for ratio in ratios
            .split(',')
            .map(|r| r.parse::<f64>().expect("a ratio"))
        {
            for collector_thread in [false, true] {
                let mut cfg = TrainConfig::job_default(suite_env(&task), seed);
                cfg.base = trainer::BaseKind::FollowTangent;
                cfg.episodes = episodes;
                cfg.learner.grad_steps_per_env_step = ratio;
                cfg.learner.collector_thread = collector_thread;
                let (wall0, cpu0) = (Instant::now(), process_cpu_s());
                let mut trainer = Trainer::new(cfg).expect("trainer");
                while !trainer.is_done() {
                    trainer.run_episode().expect("episode");
                }
                let outcome = trainer.finish().expect("finish");
                let wall = wall0.elapsed().as_secs_f64();
                println!(
                    "| {name} | V-RACER on follow-tangent | {ratio} | {} | {:.3} | {wall:.1} | {:.1} | {:.1} |",
                    if collector_thread { "yes" } else { "no" },
                    outcome.policy.metrics.composite_score_m * 1e3,
                    process_cpu_s() - cpu0,
                    episodes as f64 / wall
                );
            }
        }
    }
}

/// `equal-cpu [--tasks a,b] [--seeds N] [--first-seed K] [--ratio X] [--ilc-iterations N]
/// [--base-generations N]`:
/// V-RACER against refine with the same process CPU. Refine (the default ILC + CMA-ES) runs
/// first and sets the budget; then V-RACER runs as a residual on a cheaper refine plan (ILC
/// alone, or with `--base-generations` CMA-ES generations), training episodes until the run's
/// CPU reaches refine's, and is scored like refine. ILC alone is reported too, so that V-RACER's
/// own share shows. Writes `<task>-seed<S>-{refine,ilc,vracer-on-ilc}.png` under `--out`
/// (default `target/learning-equal-cpu`): the run's controller red, its base plan blue (for
/// V-RACER, the ILC plan), follow-tangent green, target grey, 8 px per mm.
fn equal_cpu(args: &HashMap<String, String>) {
    let tasks: String = arg(
        args,
        "tasks",
        "line-7cm,sine-vz-5cm,eight-5cm,staircase-5cm,zigzag-5cm,circle-5cm,spiral-5cm".to_string(),
    );
    let first_seed: u64 = arg(args, "first-seed", 0);
    let seeds: u64 = arg(args, "seeds", 1);
    let ratio: f64 = arg(args, "ratio", 1.0);
    let ilc_iterations: usize = arg(args, "ilc-iterations", 20);
    let base_generations: usize = arg(args, "base-generations", 0);
    println!(
        "| task | seed | follow-tangent (mm) | refine (mm) | refine CPU (s) | ILC alone (mm) | ILC CPU (s) | V-RACER on ILC (mm) | V-RACER CPU (s) | episodes | V-RACER / refine | V-RACER vs follow-tangent |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    for name in tasks.split(',') {
        let task = suite_tasks()
            .into_iter()
            .find(|t| t.name == name)
            .expect("a suite task");
        for seed in first_seed..first_seed + seeds {
            let default_out = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../../target/learning-equal-cpu");
            let out = std::path::PathBuf::from(arg(args, "out", default_out.display().to_string()));
            std::fs::create_dir_all(&out).unwrap();
            let run = |cfg: TrainConfig, cpu_budget_s: f64, png: &str| {
                let cpu0 = process_cpu_s();
                let mut trainer = Trainer::new(cfg).expect("trainer");
                while !trainer.is_done() && process_cpu_s() - cpu0 < cpu_budget_s {
                    trainer.run_episode().expect("step");
                }
                let episodes = trainer.episodes_done();
                let outcome = trainer.finish().expect("finish");
                // Panels: the run's own controller (red), its base plan when it has one (blue),
                // follow-tangent (green).
                suite_png(
                    &outcome,
                    &["policy", "refine", "follow-tangent"],
                    &out.join(format!("{name}-seed{seed}-{png}.png")),
                );
                let tangent_mm = outcome
                    .baselines
                    .iter()
                    .find(|b| b.name == "follow-tangent")
                    .map_or(f64::NAN, |b| b.metrics.composite_score_m * 1e3);
                (
                    outcome.policy.metrics.composite_score_m * 1e3,
                    process_cpu_s() - cpu0,
                    episodes,
                    tangent_mm,
                )
            };
            let mut refine_cfg = TrainConfig::job_default(suite_env(&task), seed);
            refine_cfg.algorithm = trainer::Algorithm::Refine;
            let (refine_mm, refine_cpu, _, tangent_mm) =
                run(refine_cfg.clone(), f64::INFINITY, "refine");
            let mut ilc_cfg = refine_cfg.clone();
            ilc_cfg.refine.cma_generations = 0;
            ilc_cfg.refine.ilc_iterations = ilc_iterations;
            let (ilc_mm, ilc_cpu, _, _) = run(ilc_cfg, f64::INFINITY, "ilc");
            let mut cfg = TrainConfig::job_default(suite_env(&task), seed);
            cfg.refine.cma_generations = base_generations;
            cfg.refine.ilc_iterations = ilc_iterations;
            cfg.episodes = 100_000;
            cfg.learner.grad_steps_per_env_step = ratio;
            let (vracer_mm, vracer_cpu, episodes, _) = run(cfg, refine_cpu, "vracer-on-ilc");
            println!(
                "| {name} | {seed} | {tangent_mm:.3} | {refine_mm:.3} | {refine_cpu:.1} | {ilc_mm:.3} | {ilc_cpu:.1} | {vracer_mm:.3} | {vracer_cpu:.1} | {episodes} | {:.2} | {:.0} % |",
                vracer_mm / refine_mm,
                100.0 * (1.0 - vracer_mm / tangent_mm)
            );
        }
    }
}

/// `ablate [--task NAME] [--episodes N] [--seed N]`: V-RACER's choices switched off one at a time
/// on one suite task (default the figure eight), each against follow-tangent as the base (so
/// that learning, not refine, is measured): the kept policy's composite score, the episode it
/// came from, and the best evaluation seen.
fn ablate(args: &HashMap<String, String>) {
    let name: String = arg(args, "task", "eight-5cm".to_string());
    let task = suite_tasks()
        .into_iter()
        .find(|t| t.name == name)
        .expect("a suite task");
    let episodes: usize = arg(args, "episodes", 300);
    let seed: u64 = arg(args, "seed", 0);
    let base = {
        let mut cfg = TrainConfig::job_default(suite_env(&task), seed);
        cfg.base = trainer::BaseKind::FollowTangent;
        cfg.episodes = episodes;
        cfg
    };
    let variants: Vec<(&str, TrainConfig)> = vec![
        (
            "residual on follow-tangent, contact frame, windows, contouring (default)",
            base.clone(),
        ),
        ("absolute velocities, paper observation (the seed paper)", {
            let mut c = base.clone();
            c.action = trainer::ActionKind::Absolute;
            c.env.observation = Observation::Paper;
            c.learner = VracerConfig {
                buffer_min_steps: 1024,
                buffer_max_steps: 65_536,
                ..VracerConfig::default()
            };
            c
        }),
        ("paper observation instead of the contact frame", {
            let mut c = base.clone();
            c.env.observation = Observation::Paper;
            c
        }),
        ("whole prints only, no windows", {
            let mut c = base.clone();
            c.residual.full_print_every = 1;
            c
        }),
        ("no contouring term in the reward", {
            let mut c = base.clone();
            c.residual.contouring_weight = 0.0;
            c
        }),
        ("decision every control step (no decision period)", {
            let mut c = base.clone();
            c.residual.decision_steps = 1;
            c.learner.gamma = 0.995;
            c
        }),
        ("0.25 gradient steps a decision (default 0.5)", {
            let mut c = base.clone();
            c.learner.grad_steps_per_env_step = 0.25;
            c
        }),
        ("1 gradient step a decision", {
            let mut c = base.clone();
            c.learner.grad_steps_per_env_step = 1.0;
            c
        }),
        ("2 gradient steps a decision", {
            let mut c = base.clone();
            c.learner.grad_steps_per_env_step = 2.0;
            c
        }),
        ("random initial mean head, no value burn-in", {
            let mut c = base.clone();
            c.learner.zero_mean_head = false;
            c.learner.value_burn_in_steps = 0;
            c
        }),
    ];
    println!(
        "| variant | kept composite (mm) | best evaluation (mm) | kept from episode | wall (s) |"
    );
    println!("|---|---|---|---|---|");
    for (label, cfg) in variants {
        let started = Instant::now();
        let mut trainer = Trainer::new(cfg).expect("trainer");
        let mut best_eval = f64::INFINITY;
        while !trainer.is_done() {
            let r = trainer.run_episode().expect("episode");
            if let Some(s) = r.eval_composite_score_m {
                best_eval = best_eval.min(s);
            }
        }
        let outcome = trainer.finish().expect("finish");
        println!(
            "| {label} | {:.3} | {:.3} | {} | {:.0} |",
            outcome.policy.metrics.composite_score_m * 1e3,
            best_eval * 1e3,
            outcome
                .best_episode
                .map_or("untrained".to_string(), |e| (e + 1).to_string()),
            started.elapsed().as_secs_f64()
        );
    }
}
