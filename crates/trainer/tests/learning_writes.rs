//! The controllers that write: follow-tangent, the residual task (zero action = the base
//! exactly, bounds), refine (it improves on follow-tangent, deterministically), the default job
//! (same seed, same result) and best-of delivery.

mod common;

use trainer::env::Environment;
use trainer::reference::{Plan, TangentReference, run_plan};
use trainer::refine::{Refine, RefineConfig, score_plans};
use trainer::residual::{ResidualConfig, ResidualEnv};
use trainer::{EnvConfig, Observation, PrintingEnv, TrainConfig, Trainer};

/// The quarter bend at 5 cm.
fn bend(observation: Observation) -> EnvConfig {
    common::quarter_bend(0.05, observation)
}

fn nozzle_path(env: &PrintingEnv) -> Vec<[f64; 6]> {
    env.recording().unwrap().nozzle.clone()
}

#[test]
fn a_zero_residual_reproduces_its_base_bit_for_bit() {
    let env = PrintingEnv::new(bend(Observation::Contact)).unwrap();
    let reference = TangentReference::new(&env);
    // base 1: follow-tangent; base 2: a plan with step and knot offsets
    let plan = Plan {
        step_offsets_m: (0..300)
            .map(|k| [1e-6 * k as f64, -2e-6 * k as f64])
            .collect(),
        knot_spacing_m: 4e-3,
        knot_offsets_m: vec![[3e-4, -2e-4], [1e-4, 5e-4], [0.0, 1e-4]],
    };
    for base in [Plan::default(), plan] {
        let mut base_env = env.clone();
        base_env.set_recording(true);
        let base_return = run_plan(&mut base_env, &reference, &base).episode_return;
        let mut residual =
            ResidualEnv::new(env.clone(), ResidualConfig::default(), base.clone(), 1).unwrap();
        residual.inner_mut().set_recording(true);
        residual.begin_evaluation();
        residual.reset().unwrap();
        let zero = vec![0.0; residual.action_bounds().len()];
        let mut total = 0.0;
        loop {
            let step = residual.step(&zero).unwrap();
            total += step.reward;
            if step.end.is_some() {
                break;
            }
        }
        assert_eq!(
            nozzle_path(residual.inner()),
            nozzle_path(&base_env),
            "the nozzle path differs from the base's"
        );
        assert_eq!(residual.inner().printed(), base_env.printed());
        // the residual task's reward adds the (non-positive) contouring term to the paper's
        assert!(total.is_finite() && total <= base_return + 1e-15);
    }
}

#[test]
fn follow_tangent_is_the_empty_plan_and_beats_follow_lagged_on_a_bend() {
    let mut env = PrintingEnv::new(bend(Observation::Paper)).unwrap();
    trainer::baselines::run(&mut env, trainer::baselines::Baseline::FollowTangent, 0.005);
    let tangent = env.metrics().unwrap();
    let tangent_path = nozzle_path(&env);
    let reference = TangentReference::new(&env);
    let mut again = env.clone();
    again.set_recording(true);
    run_plan(&mut again, &reference, &Plan::default());
    assert_eq!(nozzle_path(&again), tangent_path);
    trainer::baselines::run(&mut env, trainer::baselines::Baseline::FollowLagged, 0.005);
    let lagged = env.metrics().unwrap();
    assert!(
        tangent.hausdorff_m < lagged.hausdorff_m
            && tangent.mean_deviation_m < lagged.mean_deviation_m,
        "follow-tangent {tangent:?}\nfollow-lagged {lagged:?}"
    );
}

#[test]
fn residual_actions_and_the_normal_offset_stay_within_their_bounds() {
    let env = PrintingEnv::new(bend(Observation::Contact)).unwrap();
    let cap = env.config().max_speed_m_s;
    let dt = env.config().control_period_s;
    let lag = TangentReference::new(&env).lag_length_m();
    let cfg = ResidualConfig::default();
    let limit = cfg.normal_limit_lags * lag;
    let mut residual = ResidualEnv::new(env, cfg, Plan::default(), 2).unwrap();
    residual.inner_mut().set_recording(true);
    residual.begin_evaluation();
    let obs = residual.reset().unwrap();
    assert_eq!(obs.len(), residual.obs_dim());
    // far outside the bounds: clamped, never an error
    let wild = vec![1e3; residual.action_bounds().len()];
    loop {
        let step = residual.step(&wild).unwrap();
        assert_eq!(step.obs.len(), residual.obs_dim());
        assert!(step.obs.iter().all(|v| v.is_finite()));
        assert!(step.reward <= 0.0 && step.reward.is_finite());
        // the normal offset is observed (divided by the lag) right after the last action
        let n = step.obs[2 * 8 + 2 + 2 + 2 + 2] * lag;
        assert!(n.abs() <= limit * (1.0 + 1e-12), "n = {n}, limit {limit}");
        if step.end.is_some() {
            break;
        }
    }
    for w in nozzle_path(residual.inner()).windows(2) {
        let (vx, vy) = ((w[1][1] - w[0][1]) / dt, (w[1][2] - w[0][2]) / dt);
        assert!(vx.abs() <= cap * (1.0 + 1e-9) && vy.abs() <= cap * (1.0 + 1e-9));
    }
}

#[test]
fn refine_improves_on_follow_tangent_and_is_the_same_on_one_or_two_threads() {
    let mut env = PrintingEnv::new(bend(Observation::Paper)).unwrap();
    let reference = TangentReference::new(&env);
    let cfg = RefineConfig {
        ilc_iterations: 6,
        cma_generations: 4,
        threads: 2,
        ..RefineConfig::default()
    };
    let mut refine = Refine::new(cfg.clone(), 7);
    let first = refine.step(&mut env, &reference).unwrap();
    let follow_tangent = first.score_m;
    while refine.step(&mut env, &reference).is_some() {}
    assert!(refine.is_done());
    assert!(
        refine.best_score_m() < 0.9 * follow_tangent,
        "refine {} vs follow-tangent {follow_tangent}",
        refine.best_score_m()
    );
    let mut single = Refine::new(RefineConfig { threads: 1, ..cfg }, 7);
    while single.step(&mut env, &reference).is_some() {}
    assert_eq!(single.best_plan(), refine.best_plan());
    assert_eq!(single.best_score_m(), refine.best_score_m());
    // the kept plan scores what it was kept for
    let again = score_plans(&env, &reference, &[refine.best_plan().clone()], 1);
    assert_eq!(again[0].0, refine.best_score_m());
}

fn short_default_job(seed: u64) -> TrainConfig {
    let mut cfg = TrainConfig::job_default(bend(Observation::Paper), seed);
    cfg.episodes = 12;
    cfg.eval_every = 4;
    cfg.refine.ilc_iterations = 4;
    cfg.refine.cma_generations = 2;
    cfg.learner.buffer_min_steps = 256;
    cfg.learner.batch_size = 64;
    cfg.learner.value_burn_in_steps = 20;
    cfg.torch_threads = Some(1);
    cfg
}

#[test]
fn eval_every_zero_still_evaluates_the_final_policy() {
    let mut cfg = short_default_job(0);
    cfg.eval_every = 0;
    cfg.episodes = 3;
    let mut trainer = Trainer::new(cfg).unwrap();
    let mut reports = Vec::new();
    while !trainer.is_done() {
        reports.push(trainer.run_episode().unwrap());
    }
    let evaluated: Vec<_> = reports
        .iter()
        .filter(|r| r.eval_composite_score_m.is_some())
        .map(|r| r.phase.as_str())
        .collect();
    assert_eq!(evaluated.last(), Some(&"vracer"), "{reports:?}");
    assert_eq!(
        reports
            .iter()
            .filter(|r| r.phase == "vracer" && r.eval_composite_score_m.is_some())
            .count(),
        1
    );
}

#[test]
fn the_default_job_delivers_its_best_controller_and_the_same_seed_gives_the_same_result() {
    let run = |seed| {
        let mut trainer = Trainer::new(short_default_job(seed)).unwrap();
        while !trainer.is_done() {
            trainer.run_episode().unwrap();
        }
        assert_eq!(trainer.steps_done(), trainer.config().total_steps());
        trainer.finish().unwrap()
    };
    // wall times aside, everything is the same
    let without_clock = |mut o: trainer::TrainOutcome| {
        for r in &mut o.reward_curve {
            r.wall_time_s = 0.0;
        }
        serde_json::to_string(&o).unwrap()
    };
    let a = run(3);
    let b = run(3);
    assert_eq!(a.reward_curve.len(), 4 + 2 + 12);
    assert!(
        without_clock(a.clone()) == without_clock(b),
        "same seed, different outcome"
    );
    // the kept policy rolls out as it scored when it was kept (its normalisation kept with it)
    assert_eq!(
        Some(a.policy.metrics.composite_score_m),
        a.reward_curve.last().unwrap().best_composite_score_m
    );
    let names: Vec<&str> = a.rollouts().map(|r| r.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "policy",
            "follow",
            "follow-lagged",
            "follow-tangent",
            "refine"
        ]
    );
    let best = a
        .rollouts()
        .map(|r| r.metrics.composite_score_m)
        .fold(f64::INFINITY, f64::min);
    assert_eq!(a.delivered.composite_score_m, best);
    assert_eq!(a.delivered_rollout().metrics.composite_score_m, best);
    // the kept policy starts as its base (the refine plan), so it is never worse than it
    let refine = a.rollouts().find(|r| r.name == "refine").unwrap();
    let tangent = a.rollouts().find(|r| r.name == "follow-tangent").unwrap();
    assert!(a.policy.metrics.composite_score_m <= refine.metrics.composite_score_m);
    assert!(refine.metrics.composite_score_m <= tangent.metrics.composite_score_m);
    assert_eq!(
        a.policy.metrics.composite_score_m,
        pattern::metrics::composite_score_m(
            a.policy.metrics.mean_deviation_m,
            a.policy.metrics.hausdorff_m,
            a.policy.metrics.curvature_error
        )
    );
    // The delivered path is replayed 20 times with 5% speed noise: the prints spread around
    // the delivered one (same seed, same study: the outcomes above are equal).
    let noise = a.noise_robustness.as_ref().expect("a noise study");
    assert_eq!(
        noise.runs + noise.failed.len(),
        trainer::trainer::NOISE_RUNS
    );
    assert_eq!(noise.relative_noise, trainer::trainer::NOISE_RELATIVE);
    assert_eq!(noise.deposits.len(), noise.runs);
    // The action density samples V-RACER episodes evenly, the last included, and counts one
    // velocity per control step (a residual decision spans `decision_steps` of them).
    let density = a.action_density.as_ref().expect("V-RACER episodes ran");
    let sampled: Vec<usize> = density.episodes.iter().map(|e| e.episode).collect();
    assert_eq!(sampled.first(), Some(&0));
    assert_eq!(sampled.last(), Some(&(a.episodes_done - 1)), "{sampled:?}");
    assert!(sampled.windows(2).all(|w| w[0] < w[1]));
    let per_decision = short_default_job(3).residual.decision_steps;
    for e in &density.episodes {
        assert_eq!(e.counts.len(), density.bins * density.bins);
        let decisions =
            a.reward_curve[a.reward_curve.len() - a.episodes_done + e.episode].length_steps;
        let counted = e.counts.iter().sum::<u32>() as usize;
        assert!(
            counted + 1 >= decisions && counted <= decisions * per_decision,
            "{counted} velocities for {decisions} decisions of {per_decision} steps"
        );
    }
    let spread = noise.mean_deviation_m.expect("scored runs");
    assert!(spread.sd > 0.0, "{spread:?}");
    assert!(
        spread.min <= spread.mean && spread.mean <= spread.max,
        "{spread:?}"
    );
}

#[test]
fn a_job_on_the_collector_thread_trains_and_the_same_seed_gives_the_same_result() {
    let run = |collector_thread| {
        let mut cfg = short_default_job(3);
        cfg.base = trainer::BaseKind::FollowTangent;
        cfg.learner.collector_thread = collector_thread;
        cfg.learner.buffer_min_steps = 64;
        let mut trainer = Trainer::new(cfg).unwrap();
        while !trainer.is_done() {
            trainer.run_episode().unwrap();
        }
        let curve: Vec<(u64, u64)> = trainer
            .reward_curve()
            .iter()
            .map(|r| (r.episode_return.to_bits(), r.grad_steps))
            .collect();
        let outcome = trainer.finish().unwrap();
        (
            curve,
            trainer.learner().grad_steps(),
            outcome.policy.metrics,
        )
    };
    let (threaded, steps, metrics) = run(true);
    let (again, _, metrics_again) = run(true);
    assert_eq!(
        threaded, again,
        "same seed, same result on the collector thread"
    );
    assert_eq!(metrics, metrics_again);
    assert!(
        steps > 0,
        "the learner trained beside the collector: {threaded:?}"
    );
    let (single, _, _) = run(false);
    assert_ne!(threaded, single, "the collector acts with its own stream");
}

#[test]
fn delivery_picks_the_lowest_composite_score_and_never_an_unscored_run() {
    let mut env = PrintingEnv::new(bend(Observation::Paper)).unwrap();
    let mut rollouts = Vec::new();
    for b in trainer::baselines::Baseline::ALL {
        trainer::baselines::run(&mut env, b, 0.005);
        rollouts.push(trainer::Rollout {
            name: b.name().into(),
            deposited: Vec::new(),
            nozzle: Vec::new(),
            metrics: env.metrics().unwrap(),
            print_time_s: env.episode_time_s(),
            episode_return: 0.0,
        });
    }
    let mut unscored = rollouts[0].clone();
    unscored.name = "policy".into();
    unscored.metrics.composite_score_m = f64::INFINITY;
    let all: Vec<_> = std::iter::once(&unscored).chain(&rollouts).collect();
    let delivered = trainer::trainer::deliver(all.iter().copied());
    let best = rollouts
        .iter()
        .min_by(|a, b| {
            a.metrics
                .composite_score_m
                .total_cmp(&b.metrics.composite_score_m)
        })
        .unwrap();
    assert_eq!(delivered.controller, best.name);
    assert_eq!(delivered.controller, "follow-tangent");
}

#[test]
fn the_absolute_action_refuses_the_contact_observation() {
    let mut cfg = TrainConfig::job_default(bend(Observation::Paper), 0);
    cfg.action = trainer::ActionKind::Absolute;
    match Trainer::new(cfg) {
        Err(e) => assert!(e.to_string().contains("env.observation"), "{e}"),
        Ok(_) => panic!("accepted"),
    }
}

#[test]
fn a_default_job_resumed_from_a_checkpoint_in_refine_or_in_v_racer_ends_as_the_straight_run() {
    let without_clock = |mut o: trainer::TrainOutcome| {
        for r in &mut o.reward_curve {
            r.wall_time_s = 0.0;
        }
        serde_json::to_string(&o).unwrap()
    };
    let mut straight = Trainer::new(short_default_job(5)).unwrap();
    while !straight.is_done() {
        straight.run_episode().unwrap();
    }
    let expected = without_clock(straight.finish().unwrap());
    // step 3 is inside ILC, step 9 inside V-RACER
    for stop in [3, 9] {
        let dir = tempfile::tempdir().unwrap();
        let mut first = Trainer::new(short_default_job(5)).unwrap();
        for _ in 0..stop {
            first.run_episode().unwrap();
        }
        first.save_checkpoint(dir.path()).unwrap();
        drop(first);
        let mut resumed = Trainer::load_checkpoint(short_default_job(5), dir.path()).unwrap();
        assert_eq!(resumed.steps_done(), stop);
        while !resumed.is_done() {
            resumed.run_episode().unwrap();
        }
        assert!(
            without_clock(resumed.finish().unwrap()) == expected,
            "resumed after step {stop}: a different outcome"
        );
    }
}
