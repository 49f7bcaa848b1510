//! Reading a study (BENCHMARKS.md "Studies"): `GET /api/studies/{id}` of a study whose children
//! have all succeeded, each with a `result.json` of a realistic size, the first time (every
//! child's result read from disk and summarised) and then warm (the summaries cached per result
//! file), one client, over real HTTP. Also the size of the answer.
//!
//! The results are synthetic but shaped and sized like a cursive job's: 5 rollouts of
//! `DEPOSIT_POINTS` deposited points and nozzle rows, 360 step reports, 20 noisy replays of 600
//! points. `STUDY_RESULT=path/to/result.json` uses a real one for every child instead.
//!
//! Run: `cargo bench -p server --bench study_read` (env CHILDREN, default 24 — the most a study
//! takes; WARM_READS, default 200).

use std::time::{Duration, Instant};

use jobs::{ArtifactKind, NewStudy, StudyRequest};
use serde_json::{Value, json};
use server::{Server, ServerConfig};

const DEPOSIT_POINTS: usize = 6_000;

fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn synthetic_result() -> Value {
    let target: Vec<[f64; 2]> = (0..2_000)
        .map(|i| {
            let s = i as f64 * 5e-5;
            [s, 0.01 * (s * 200.0).sin()]
        })
        .collect();
    let rollout = |name: &str| {
        let deposited: Vec<[f64; 4]> = (0..DEPOSIT_POINTS)
            .map(|i| {
                let s = i as f64 * 1.6e-5;
                [s, 0.01 * (s * 200.0).sin() + 1e-4, i as f64 * 1e-3, 2e-4]
            })
            .collect();
        let nozzle: Vec<[f64; 6]> = (0..DEPOSIT_POINTS / 2)
            .map(|i| [i as f64 * 0.01, i as f64 * 3e-5, 0.0, 0.05, 0.0, 0.0])
            .collect();
        let srvf: Vec<f64> = (0..201).map(|i| (i as f64 * 0.1).sin() * 100.0).collect();
        json!({
            "name": name, "deposited": deposited, "nozzle": nozzle, "print_time_s": 12.5,
            "episode_return": -1e-4,
            "metrics": {"composite_score_m": 0.01, "mean_deviation_m": 0.003, "hausdorff_m": 0.004,
                        "curvature_error": 0.3, "v_star": 0.05, "printed_length_m": 0.1,
                        "srvf": {"arc_length_m": srvf, "target_curvature_per_m": srvf,
                                 "printed_curvature_per_m": srvf, "aligned_curvature_per_m": srvf}}
        })
    };
    let reports: Vec<Value> = (0..360)
        .map(|i| json!({"episode": i, "phase": "vracer", "episode_return": -1e-4, "wall_time_s": 0.5}))
        .collect();
    let noisy: Vec<Vec<[f64; 2]>> = (0..20).map(|_| target[..600].to_vec()).collect();
    json!({
        "policy": rollout("policy"),
        "baselines": [rollout("follow"), rollout("follow-lagged"), rollout("follow-tangent"), rollout("refine")],
        "delivered": {"controller": "refine", "composite_score_m": 0.01},
        "target": {"points_m": target, "bridge": vec![false; 1_999]},
        "reward_curve": reports,
        "noise_robustness": {"deposits": noisy, "composite_score_m": {"mean": 0.012}},
    })
}

fn main() {
    let children: usize = env_or("CHILDREN", 24);
    let warm_reads: usize = env_or("WARM_READS", 200);
    let result_text = match std::env::var("STUDY_RESULT") {
        Ok(path) => std::fs::read_to_string(&path).expect("reading STUDY_RESULT"),
        Err(_) => synthetic_result().to_string(),
    };
    let runtime = tokio::runtime::Runtime::new().unwrap();
    runtime.block_on(async move {
        let dir = tempfile::tempdir().unwrap();
        let config = ServerConfig::new("127.0.0.1:0".parse().unwrap(), dir.path().into());
        let server = Server::bind(config).await.unwrap();
        let addr = server.local_addr().unwrap();
        let queue = server.state().queue.clone();
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(server.run(async {
            let _ = stopped.await;
        }));

        let values: Vec<Value> = (0..children).map(|i| json!(0.02 + 0.004 * i as f64)).collect();
        let plan = StudyRequest {
            name: Some("bench".into()),
            spec: json!({"target": {"preset": "line"}}),
            vary: json!({"nozzle.height_m": values}).as_object().cloned().unwrap(),
        }
        .plan()
        .unwrap();
        let created = queue
            .create_study(NewStudy {
                name: plan.name,
                field: plan.field,
                base: plan.base,
                children: plan.values.into_iter().zip(plan.children).collect(),
                idempotency_key: None,
            })
            .await
            .unwrap();
        for _ in 0..children {
            let job = queue.claim("bench").await.unwrap().unwrap();
            let rel = jobs::artifact_rel_dir(job.id, job.attempt);
            std::fs::create_dir_all(dir.path().join(&rel)).unwrap();
            std::fs::write(dir.path().join(&rel).join("result.json"), &result_text).unwrap();
            queue
                .add_artifact(&job.lease(), ArtifactKind::Result, rel.join("result.json"))
                .await
                .unwrap();
            queue.finish_succeeded(&job.lease()).await.unwrap();
        }

        let http = reqwest::Client::new();
        let url = format!("http://{addr}/api/studies/{}", created.id);
        let get = || async {
            let t = Instant::now();
            let body = http.get(&url).send().await.unwrap().bytes().await.unwrap();
            (t.elapsed(), body.len())
        };
        let (cold, bytes) = get().await;
        let mut warm: Vec<Duration> = Vec::with_capacity(warm_reads);
        for _ in 0..warm_reads {
            warm.push(get().await.0);
        }
        warm.sort();
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        println!(
            "study of {children} succeeded children, result.json {:.2} MB each",
            result_text.len() as f64 / 1e6
        );
        println!(
            "GET /api/studies/{{id}}: answer {:.1} kB; cold (every result read and summarised) {:.1} ms; \
             warm ({warm_reads} reads, summaries cached) p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
            bytes as f64 / 1e3,
            ms(cold),
            ms(warm[warm.len() / 2]),
            ms(warm[(warm.len() * 99 / 100).min(warm.len() - 1)]),
            ms(*warm.last().unwrap()),
        );
        let _ = stop.send(());
        let _ = task.await;
    });
}
