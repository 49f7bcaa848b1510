//! Learning benchmarks (BENCHMARKS.md "## Learning"): a bench binary, run with
//! `cargo bench -p trainer --bench learning -- <case> [options]`.
//!
//! Cases: `line` (paper Fig. 2A straight line, h = 7 cm, vx/vy bounded by `--bound`), `sine`
//! (the decaying sine with vx, vy, vz), `cursive` (the word at `--height`), `throughput`.
//! Options: `--episodes N`, `--bound M_S`, `--height M`, `--network mlp|lstm`,
//! `--observation paper|rich`, `--eval-every N`, `--seed N`, `--threads N`, `--length M`,
//! `--batch N`, `--min-steps N`, `--lr X`, `--grad-ratio X` (gradient steps per environment
//! step, default 1), `--csv PATH`.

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
