//! The pretrained generalist on curves it never saw (BENCHMARKS.md "The pretrained writer"):
//! `cargo bench -p trainer --bench generalist -- [--weights DIR (default: the shipped writers, each at its heights)] [--curves N] [--heights 2,5,8]
//! [--curve-seed 1000] [--deadbands D,..] [--smoothings S,..] [--lag-turns A,..] [--composite-only 1] [--no-mirror 1] [--no-steady-lag 1]
//! [--finetune-episodes N] [--finetune-cases K] [--finetune-held-out 1] [--finetune-std S] [--finetune-critic-first 0|1] [--job-seed S] [--scratch-base refine] [--base-lag-turns A,..] [--no-finetune 1] [--no-scratch 1]
//! [--out DIR]`. Cargo runs a bench in its package's directory, so a relative `--weights` or
//! `--out` is relative to `crates/trainer/`.
//!
//! Held out: `--curves` curves (default 20) of distribution seed `--curve-seed` (default 1000;
//! training uses seed 0 and its validation seed 1, `ropetrick pretrain`'s defaults) at each
//! height, plus the paper's presets. For each: the writer zero-shot as a job prints it (of its
//! dead bands and smoothings, the best composite among the prints that beat follow-lagged on
//! all three measures and score no worse than follow-tangent, else the best of all,
//! `trainer::choose_zero_shot_filter`; `--deadbands` and `--smoothings` replace the job's
//! lists, `--composite-only` drops the preference for beating follow-lagged, `--no-mirror`
//! the writer averaged with its mirror image, `--no-steady-lag` its base on the steady lag),
//! follow-lagged
//! and follow-tangent (mean deviation, Hausdorff, ε, composite; where it does not beat
//! follow-lagged on all three, the ones it lost); with `--finetune-episodes N > 0`, for
//! `--finetune-cases` cases of each height spread evenly over its list (at k·n/K; with
//! `--finetune-held-out 1` over its held-out curves alone, so `--finetune-cases 20` is every
//! held-out curve), a job
//! fine-tuned from the writer (on the base of its best print) and one from scratch (on the best
//! base print of `--base-lag-turns`, default a job's 0.25, 0.5, 0.75, and follow-tangent; `1`
//! keeps follow-tangent; `--scratch-base refine`: refine first and V-RACER on its plan, as a
//! default job trains; `follow-tangent`, the default, as above), N episodes each, the same seed (`--job-seed`, default 0) (`--finetune-std` replaces the σ the
//! fine-tune explores with, a fresh run's √0.2, scratch keeps it; `--finetune-critic-first 1` holds the
//! fine-tune's policy still through the value burn-in and `0` does not, where a job does as
//! its writer's manifest says, `trainer::TrainConfig::fine_tune_critic_first`); and, for the presets, the time from the start of a job's set-up
//! (the stabilisation included) to its first result (the first look's zero-shot print,
//! `trainer::ZERO_SHOT_FIRST_PAIRS`) and to its whole zero-shot choice. Writes `generalist.csv` and one PNG
//! per case (target grey; zero-shot red, follow-tangent green, follow-lagged orange), and for
//! each fine-tuned case `*-trained.png` (the fine-tuned job's kept policy red, scratch's blue), under
//! `--out` (default `target/generalist/`).

mod pictures;

use printing::baselines::{self, Baseline};
use printing::curves::sample_curve;
use printing::reference::Plan;
use printing::residual::ResidualEnv;
use std::collections::HashMap;
use std::time::Instant;
use trainer::generalist::{max_steps_for, min_turn_radius_m, stabilise_heights};
use trainer::pretrained::{Pretrained, Writers};
use trainer::{
    BaseKind, EnvConfig, InitKind, PrintingEnv, TrainConfig, Trainer, ZERO_SHOT_DEADBANDS,
    ZERO_SHOT_SMOOTHINGS, choose_zero_shot_filter,
};

/// The distribution seed of the held-out curves.
const HELD_OUT_SEED: u64 = 1000;

fn arg<T: std::str::FromStr>(args: &HashMap<String, String>, key: &str, default: T) -> T {
    args.get(key)
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// A default job's environment (the worker's conversion of a default spec: default fluid,
/// 5 cm/s bound, heights 1–12.5 cm, 0.01 s control) for `target` at `height_m`.
fn job_env(target: pattern::Polyline, height_m: f64) -> EnvConfig {
    let mut env = EnvConfig::straight_line(0.05, 0.05).unwrap();
    env.max_steps = max_steps_for(target.length_m(), env.control_period_s);
    env.target = target;
    env.height_m = height_m;
    env.min_height_m = 0.01;
    env.max_height_m = 0.125;
    env.observation = trainer::Observation::Contact;
    env
}

fn presets() -> Vec<(&'static str, pattern::Polyline)> {
    use serde_json::json;
    let load = |v: serde_json::Value| {
        let spec: pattern::TargetSpec = serde_json::from_value(v).unwrap();
        pattern::load_target(&spec, &pattern::Normalisation::default())
            .unwrap()
            .curve
    };
    vec![
        ("line", load(json!({"preset": "line"}))),
        ("sine", load(json!({"preset": "sine"}))),
        ("cambridge", load(json!({"preset": "cursive"}))),
        ("peano", load(json!({"preset": "peano"}))),
        ("spiral", load(json!({"preset": "spiral"}))),
        ("zigzag", load(json!({"preset": "zigzag"}))),
        ("circle", load(json!({"preset": "circle"}))),
    ]
}

struct Scored {
    name: &'static str,
    deposit: Vec<[f64; 2]>,
    metrics: pattern::metrics::Metrics,
}

fn scored(env: &PrintingEnv, name: &'static str) -> Scored {
    Scored {
        name,
        deposit: env
            .deposited_since_snapshot()
            .iter()
            .map(|p| [p[0], p[1]])
            .collect(),
        metrics: env.metrics().expect("scored print"),
    }
}

const COLOURS: [&str; 3] = ["#d62728", "#2ca02c", "#ff7f0e"];

/// The scratch job's print beside the fine-tuned one (red) in `*-trained.png`.
const TRAINED_FROM_SCRATCH_COLOUR: &str = "#1f77b4";

/// Target and each run's deposit, one panel each, to scale, as PNG.
fn png(target: &pattern::Polyline, runs: &[Scored], path: &std::path::Path) {
    let panels: Vec<(&str, Vec<[f64; 2]>)> = runs
        .iter()
        .enumerate()
        .map(|(i, run)| (COLOURS[i % COLOURS.len()], run.deposit.clone()))
        .collect();
    pictures::panels_png(target, &panels, path);
}

/// A default job (residual on follow-tangent, or on the best blend of `base_lag_turns` and
/// follow-tangent) for `target` at `height_m`, `episodes` long.
fn job_config(
    target: &pattern::Polyline,
    height_m: f64,
    episodes: usize,
    init: InitKind,
    base_lag_turns: &[f64],
) -> TrainConfig {
    let mut cfg = TrainConfig::job_default(job_env(target.clone(), height_m), 0);
    cfg.base_lag_turns = base_lag_turns.to_vec();
    cfg.base = BaseKind::FollowTangent;
    cfg.learner.grad_steps_per_env_step = 1.0;
    cfg.episodes = episodes;
    cfg.init = init;
    cfg
}

/// What a trained job delivered as its `policy` path.
struct Trained {
    composite_m: f64,
    seconds: f64,
    deposit: Vec<[f64; 2]>,
}

/// The kept policy's print after a job of `cfg`: its composite score, the job's time and the
/// deposit.
fn trained(cfg: TrainConfig, weights: Option<&Pretrained>) -> Trained {
    let started = Instant::now();
    let mut trainer = Trainer::with_pretrained(cfg, weights).expect("trainer");
    while !trainer.is_done() {
        trainer.run_episode().expect("episode");
    }
    // the job's evaluations, to see how its kept policy was found (stderr)
    let evaluations: Vec<String> = trainer
        .reward_curve()
        .iter()
        .filter_map(|r| r.eval_composite_score_m)
        .map(|c| format!("{:.1}", c * 1e3))
        .collect();
    eprintln!(
        "  {:?} job on the base turning {:?} of the lag: evaluations (mm) {}",
        trainer.init().policy_init,
        trainer.init().base_lag_turn,
        evaluations.join(" ")
    );
    let outcome = trainer.finish().expect("finish");
    Trained {
        composite_m: outcome.policy.metrics.composite_score_m,
        seconds: started.elapsed().as_secs_f64(),
        deposit: outcome
            .policy
            .deposited
            .iter()
            .map(|p| [p[0], p[1]])
            .collect(),
    }
}

fn main() {
    let raw: Vec<String> = std::env::args().skip(1).collect();
    let mut args = HashMap::new();
    let mut i = 0;
    while i < raw.len() {
        if let Some(key) = raw[i].strip_prefix("--") {
            let value = raw.get(i + 1).cloned().unwrap_or_default();
            args.insert(key.to_string(), value);
            i += 2;
        } else {
            i += 1;
        }
    }
    let writers = match args.get("weights") {
        Some(dir) => Writers::one(
            Pretrained::load_dir(std::path::Path::new(dir)).unwrap_or_else(|e| {
                panic!("--weights {dir} (relative paths start at crates/trainer/): {e}")
            }),
        ),
        None => Writers::shipped().expect("the shipped weights"),
    };
    let curves: u64 = arg(&args, "curves", 20);
    let curve_seed: u64 = arg(&args, "curve-seed", HELD_OUT_SEED);
    let mut filters_chosen: Vec<(f64, f64)> = Vec::new();
    let mut lag_turns_chosen: Vec<f64> = Vec::new();
    let mut mirror_averaged_chosen = 0usize;
    let mut steady_lag_chosen = 0usize;
    let mut writer_against_base: Vec<std::cmp::Ordering> = Vec::new();
    let list = |key: &str, default: &[f64]| -> Vec<f64> {
        args.get(key).map_or(default.to_vec(), |v| {
            v.split(',').map(|x| x.parse().expect("a number")).collect()
        })
    };
    let deadbands = list("deadbands", &ZERO_SHOT_DEADBANDS);
    let smoothings = list("smoothings", &ZERO_SHOT_SMOOTHINGS);
    let lag_turns = list("lag-turns", &trainer::ZERO_SHOT_LAG_TURNS);
    let base_lag_turns = list("base-lag-turns", &trainer::ZERO_SHOT_LAG_TURNS);
    let heights: Vec<f64> = arg(&args, "heights", "2,5,8".to_string())
        .split(',')
        .map(|h| h.parse::<f64>().expect("a height in cm") / 100.0)
        .collect();
    let finetune_episodes: usize = arg(&args, "finetune-episodes", 0);
    // the fine-tune and scratch jobs' seed (their training windows and exploration)
    let job_seed: u64 = arg(&args, "job-seed", 0);
    // the scratch job as a default job trains it: refine first, then V-RACER on its plan
    let scratch_on_refine = match args.get("scratch-base").map(String::as_str) {
        None | Some("follow-tangent") => false,
        Some("refine") => true,
        Some(other) => {
            eprintln!("--scratch-base {other:?}: expected refine or follow-tangent");
            std::process::exit(2);
        }
    };
    let finetune_cases: usize = arg(&args, "finetune-cases", 3);
    let finetune_held_out_only = args.contains_key("finetune-held-out");
    // σ a fine-tune explores with from its first episode (a job's: a fresh run's, √0.2)
    let finetune_std: Option<f64> = args
        .get("finetune-std")
        .map(|v| v.parse().expect("a standard deviation"));
    let default_out =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/generalist");
    let out = std::path::PathBuf::from(arg(&args, "out", default_out.display().to_string()));
    std::fs::create_dir_all(&out).unwrap();
    for weights in writers.all() {
        let m = weights.manifest();
        println!(
            "weights sha256 {} ({:.1}–{:.1} cm, base turning {} of the lag, {} episodes, validation {:.4} of its base)",
            m.weights_sha256,
            m.height_range_m[0] * 100.0,
            m.height_range_m[1] * 100.0,
            m.residual.lag_turn,
            m.training.episodes,
            m.training.validation_ratio
        );
    }
    let template = job_env(
        pattern::Polyline::new(vec![[0.0, 0.0], [0.05, 0.0]]).unwrap(),
        0.05,
    );
    let threads = stabilise_heights(&template, &heights).expect("stabilised");
    let mut csv = String::from(
        "case,height_m,controller,mean_deviation_m,hausdorff_m,curvature_error,composite_m\n",
    );
    println!(
        "| case | h (cm) | zero-shot dev / H / ε / comp. | follow-tangent | follow-lagged | beats lagged on all three (else the ones lost) | ≤ tangent comp. |"
    );
    println!("|---|---|---|---|---|---|---|");
    // (is a preset, beats follow-lagged on all three, matches-or-beats follow-tangent)
    let mut tally: Vec<(bool, bool, bool)> = Vec::new();
    let mut finetune_rows = Vec::new();
    // (height, fine-tuned composite below scratch's)
    let mut finetune_better: Vec<(f64, bool)> = Vec::new();
    for (t, thread) in threads.iter().enumerate() {
        let h = heights[t];
        // the writer a job at this height starts from
        let weights = writers.for_height(h).expect("a writer");
        let r = min_turn_radius_m(thread);
        let mut cases: Vec<(String, bool, pattern::Polyline)> = (0..curves)
            .map(|k| {
                let c = sample_curve(curve_seed, k, r);
                (c.name, false, c.curve)
            })
            .collect();
        cases.extend(presets().into_iter().map(|(n, c)| (n.to_string(), true, c)));
        for (case_index, (name, is_preset, curve)) in cases.iter().enumerate() {
            let env = thread.with_target(
                curve.clone(),
                max_steps_for(curve.length_m(), thread.config().control_period_s),
            );
            let probe = job_config(curve, h, 0, InitKind::Pretrained, &base_lag_turns);
            // The writer is evaluated at every asked height, also outside the range its
            // manifest lets jobs use it at: everything else must fit.
            let mut inside = probe.clone();
            inside.env.height_m = weights.manifest().height_range_m[0];
            if let Err(reason) = weights.fits(&inside) {
                println!("| {name} | {} | refused: {reason} | | | | |", cm(h));
                continue;
            }
            let mut residual =
                ResidualEnv::new(env.clone(), probe.residual.clone(), Plan::default(), 0)
                    .expect("residual task");
            let policy = weights
                .learner(
                    probe.learner.clone(),
                    &trainer::env::Environment::action_bounds(&residual),
                    0,
                )
                .expect("policy");
            let mut base = env.clone();
            baselines::run(&mut base, Baseline::FollowTangent, 0.005);
            let tangent = scored(&base, "follow-tangent");
            baselines::run(&mut base, Baseline::FollowLagged, 0.005);
            let lagged = scored(&base, "follow-lagged");
            let rivals = trainer::ZeroShotRivals {
                follow_lagged: lagged.metrics.clone(),
                follow_tangent_composite_m: tangent.metrics.composite_score_m,
            };
            // as a job does it: of the dead bands and smoothings, the best composite among
            // the prints beating follow-lagged on all three and no worse than follow-tangent
            // (with `--composite-only`, the best composite of all, as jobs did before), then
            // that print
            let choice = choose_zero_shot_filter(
                &mut residual,
                &policy,
                &weights.manifest().residual,
                &deadbands,
                &smoothings,
                if args.contains_key("no-mirror") {
                    &[false]
                } else {
                    &trainer::ZERO_SHOT_MIRRORINGS
                },
                if args.contains_key("no-steady-lag") {
                    &[false]
                } else {
                    &trainer::ZERO_SHOT_STEADY_LAGS
                },
                &trainer::print_bases(&env, &lag_turns),
                (!args.contains_key("composite-only")).then_some(&rivals),
            )
            .expect("zero-shot filters");
            let filter = choice.print;
            filters_chosen.push((filter.deadband, filter.smoothing));
            lag_turns_chosen.push(filter.lag_turn);
            mirror_averaged_chosen += usize::from(filter.mirror_averaged);
            steady_lag_chosen += usize::from(filter.steady_lag);
            trainer::print_zero_shot(&mut residual, &policy, filter).expect("zero-shot");
            let zero = scored(residual.inner(), "zero-shot");
            // the zero-shot print's base alone (the writer silenced), to say what the writer
            // adds to the base it chose
            let mut alone = env.clone();
            printing::reference::run_plan(
                &mut alone,
                &printing::reference::TangentReference::new(&env)
                    .with_lag_turn(filter.lag_turn)
                    .with_steady_lag(filter.steady_lag),
                &Plan::default(),
            );
            let base_composite = alone.metrics().expect("scored base").composite_score_m;
            writer_against_base.push(zero.metrics.composite_score_m.total_cmp(&base_composite));
            let (z, ft, fl) = (
                zero.metrics.clone(),
                tangent.metrics.clone(),
                lagged.metrics.clone(),
            );
            let (z, ft, fl) = (&z, &ft, &fl);
            // the measures on which the writer does not beat follow-lagged (a tie loses)
            let lost_to_lagged: Vec<&str> = [
                ("mean dev.", z.mean_deviation_m < fl.mean_deviation_m),
                ("Hausdorff", z.hausdorff_m < fl.hausdorff_m),
                ("ε", z.curvature_error < fl.curvature_error),
            ]
            .into_iter()
            .filter(|(_, won)| !won)
            .map(|(measure, _)| measure)
            .collect();
            let beats_lagged = trainer::beats_on_all_three(z, fl);
            assert_eq!(beats_lagged, lost_to_lagged.is_empty());
            // "matches": within 1 % of follow-tangent's composite
            let matches_tangent = z.composite_score_m <= 1.01 * ft.composite_score_m;
            tally.push((*is_preset, beats_lagged, matches_tangent));
            let cell = |m: &pattern::metrics::Metrics| {
                format!(
                    "{:.2} / {:.2} / {:.3} / {:.2}",
                    m.mean_deviation_m * 1e3,
                    m.hausdorff_m * 1e3,
                    m.curvature_error,
                    m.composite_score_m * 1e3
                )
            };
            println!(
                "| {name} | {} | {} | {} | {} | {} | {} ({:.3}×) |",
                cm(h),
                cell(z),
                cell(ft),
                cell(fl),
                if beats_lagged {
                    "yes".to_string()
                } else {
                    format!("no ({})", lost_to_lagged.join(", "))
                },
                if matches_tangent { "yes" } else { "no" },
                z.composite_score_m / ft.composite_score_m
            );
            for s in [&zero, &tangent, &lagged] {
                let m = &s.metrics;
                csv.push_str(&format!(
                    "{name},{h},{},{:.6e},{:.6e},{:.6e},{:.6e}\n",
                    s.name,
                    m.mean_deviation_m,
                    m.hausdorff_m,
                    m.curvature_error,
                    m.composite_score_m
                ));
            }
            png(
                residual.inner().target(),
                &[zero, tangent, lagged],
                &out.join(format!("{name}-{}cm.png", cm(h))),
            );
            // exactly `finetune_cases` cases, at k·n/K: a stride of n/K would alias with the
            // six families' cycle (every sixth case is the same family)
            let pool = if finetune_held_out_only {
                curves as usize
            } else {
                cases.len()
            };
            let picked =
                (0..finetune_cases.min(pool)).any(|k| k * pool / finetune_cases == case_index);
            if finetune_episodes > 0 && picked {
                // one job of the case from `init`, unless `skip` names a flag that was given
                let job = |skip: &str, init: InitKind, weights: Option<&Pretrained>| {
                    if args.contains_key(skip) {
                        Trained {
                            composite_m: f64::NAN,
                            seconds: 0.0,
                            deposit: Vec::new(),
                        }
                    } else {
                        let mut cfg =
                            job_config(curve, h, finetune_episodes, init, &base_lag_turns);
                        cfg.seed = job_seed;
                        if init == InitKind::Scratch && scratch_on_refine {
                            cfg.base = BaseKind::Refine;
                        }
                        if init == InitKind::Pretrained {
                            cfg.learner.initial_std =
                                finetune_std.unwrap_or(cfg.learner.initial_std);
                            if let Some(v) = args.get("finetune-critic-first") {
                                cfg.fine_tune_critic_first = Some(v != "0");
                            }
                        }
                        trained(cfg, weights)
                    }
                };
                let fine_tuned = job("no-finetune", InitKind::Pretrained, Some(weights));
                let from_scratch = job("no-scratch", InitKind::Scratch, None);
                // the two kept policies' prints to scale: fine-tuned red, scratch blue
                // (a side skipped by `--no-finetune` or `--no-scratch` has no panel)
                let panels: Vec<(&str, Vec<[f64; 2]>)> = [
                    (COLOURS[0], fine_tuned.deposit),
                    (TRAINED_FROM_SCRATCH_COLOUR, from_scratch.deposit),
                ]
                .into_iter()
                .filter(|(_, deposit)| !deposit.is_empty())
                .collect();
                pictures::panels_png(
                    residual.inner().target(),
                    &panels,
                    &out.join(format!("{name}-{}cm-trained.png", cm(h))),
                );
                let (fine, fine_s) = (fine_tuned.composite_m, fine_tuned.seconds);
                let (scratch, scratch_s) = (from_scratch.composite_m, from_scratch.seconds);
                finetune_better.push((h, fine < scratch));
                finetune_rows.push(format!(
                    "| {name} | {} | {:.3} | {:.3} ({fine_s:.0} s) | {:.3} ({scratch_s:.0} s) | {} |",
                    cm(h),
                    z.composite_score_m * 1e3,
                    fine * 1e3,
                    scratch * 1e3,
                    if fine < scratch { "yes" } else { "no" }
                ));
            }
            std::fs::write(out.join("generalist.csv"), &csv).unwrap();
        }
    }
    let count = |preset: bool, pick: fn(&(bool, bool, bool)) -> bool| {
        let rows: Vec<_> = tally.iter().filter(|r| r.0 == preset).collect();
        (rows.iter().filter(|r| pick(r)).count(), rows.len())
    };
    let (a, n) = count(false, |r| r.1);
    let (b, _) = count(false, |r| r.2);
    let (c, m) = count(true, |r| r.1);
    let (d, _) = count(true, |r| r.2);
    println!(
        "\nheld-out curves: zero-shot beats follow-lagged on mean deviation, Hausdorff and ε on {a} of {n}; composite within 1 % of follow-tangent or better on {b} of {n}"
    );
    println!(
        "presets: beats follow-lagged on all three on {c} of {m}; composite within 1 % of follow-tangent or better on {d} of {m}"
    );
    let mut distinct = filters_chosen.clone();
    distinct.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    distinct.dedup();
    println!(
        "zero-shot (dead band, smoothing) chosen: {}",
        distinct
            .iter()
            .map(|f| format!(
                "({}, {}) on {}",
                f.0,
                f.1,
                filters_chosen.iter().filter(|c| *c == f).count()
            ))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let mut turns = lag_turns_chosen.clone();
    turns.sort_by(f64::total_cmp);
    turns.dedup();
    println!(
        "zero-shot share of the lag turned chosen: {}",
        turns
            .iter()
            .map(|a| format!(
                "{a} on {}",
                lag_turns_chosen.iter().filter(|c| *c == a).count()
            ))
            .collect::<Vec<_>>()
            .join(", ")
    );
    println!(
        "zero-shot print by the writer averaged with its mirror image: {mirror_averaged_chosen} of {}",
        lag_turns_chosen.len()
    );
    println!(
        "zero-shot print on the steady lag (no lateral part): {steady_lag_chosen} of {}",
        lag_turns_chosen.len()
    );
    let tally_of = |o: std::cmp::Ordering| writer_against_base.iter().filter(|c| **c == o).count();
    println!(
        "zero-shot composite against its base's alone: lower on {}, equal on {}, higher on {}",
        tally_of(std::cmp::Ordering::Less),
        tally_of(std::cmp::Ordering::Equal),
        tally_of(std::cmp::Ordering::Greater)
    );
    if !finetune_rows.is_empty() {
        println!(
            "\n| case | h (cm) | zero-shot comp. (mm) | fine-tuned, {finetune_episodes} episodes | scratch, same | fine-tuned better |"
        );
        println!("|---|---|---|---|---|---|");
        for row in &finetune_rows {
            println!("{row}");
        }
        // a skipped job's composite is NaN, and a count against it would say nothing
        let both_ran = !args.contains_key("no-finetune") && !args.contains_key("no-scratch");
        for &h in heights.iter().filter(|_| both_ran) {
            let at: Vec<bool> = finetune_better
                .iter()
                .filter(|(height, _)| *height == h)
                .map(|(_, better)| *better)
                .collect();
            println!(
                "fine-tuned beats scratch at {} cm on {} of {}",
                cm(h),
                at.iter().filter(|b| **b).count(),
                at.len()
            );
        }
    }
    // Time to the first result: what a job does before its first event (set-up with the
    // stabilisation, the rivals' and bases' prints, the first look's prints and its zero-shot
    // print), and to the whole zero-shot choice, on the presets at each height.
    let mut times = Vec::new();
    let mut complete_times = Vec::new();
    for &h in &heights {
        let weights = writers.for_height(h).expect("a writer");
        let [lo, hi] = weights.manifest().height_range_m;
        if !(lo..=hi).contains(&h) {
            continue;
        }
        for (name, curve) in presets() {
            let started = Instant::now();
            let mut first_s = None;
            let trainer = Trainer::with_pretrained_and_first_look(
                job_config(&curve, h, 0, InitKind::Pretrained, &base_lag_turns),
                Some(weights),
                &mut |_| first_s = Some(started.elapsed().as_secs_f64()),
            )
            .expect("trainer");
            let took = started.elapsed().as_secs_f64();
            assert!(
                trainer.zero_shot().is_some(),
                "{name} at {h} m had no zero-shot path"
            );
            // without a first look (its pairs were all of them) the first result is the whole
            times.push((first_s.unwrap_or(took), format!("{name} at {} cm", cm(h))));
            complete_times.push((took, format!("{name} at {} cm", cm(h))));
        }
    }
    if times.is_empty() {
        println!("\nno asked height is inside the weights' range: no job timed");
        return;
    }
    for (what, mut times) in [
        ("its first result (the first look's zero-shot print)", times),
        ("its whole zero-shot choice", complete_times),
    ] {
        times.sort_by(|a, b| a.0.total_cmp(&b.0));
        let median = times[times.len() / 2].0;
        let worst = times.last().unwrap();
        println!(
            "\ntime from a job's set-up to {what}: median {median:.2} s, worst {:.2} s ({}), over {} jobs",
            worst.0,
            worst.1,
            times.len()
        );
    }
    println!("pictures and generalist.csv in {}", out.display());
}

/// A height in cm as written in tables and file names: 6.5, 8 (to the millimetre).
fn cm(height_m: f64) -> f64 {
    (height_m * 1000.0).round() / 10.0
}
