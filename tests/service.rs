//! The service end to end: `ropetrick serve` with a real worker process, a job from JSON and
//! one from a multipart SVG upload, each trained for real (a small budget) to `succeeded`;
//! the result carries the policy's and the baselines' metrics; the G-code downloads and parses;
//! the event stream carries one progress event per episode.

use std::time::Duration;

use ropetrick_e2e::{
    SMALL_SVG, Service, gcode_moves, job_id, progress_episodes, serial, short_spec, state,
    stored_events,
};
use serde_json::Value;

const EPISODES: u32 = 4;
const GCODE_TOLERANCE_MM: f64 = 0.01 + 2e-4;

#[test]
fn json_and_multipart_jobs_train_to_succeeded_with_results_and_gcode() {
    let _serial = serial();
    let service = Service::start(1).expect("service starts");

    let json_job = service
        .create_job(&short_spec(EPISODES, 1))
        .expect("JSON job created");
    let mut multipart_spec = short_spec(EPISODES, 2);
    multipart_spec.as_object_mut().unwrap().remove("target");
    multipart_spec["fit"] = serde_json::json!({"width_m": 0.01});
    let svg_job = service
        .create_job_multipart(SMALL_SVG, &multipart_spec)
        .expect("multipart job created");

    for id in [&json_job, &svg_job] {
        let job = service
            .wait_terminal(id, Duration::from_secs(300))
            .expect("job finishes");
        assert_eq!(
            state(&job),
            "succeeded",
            "job {id}: {job}\n{}",
            service.log_tail()
        );
        assert_eq!(job_id(&job).as_deref(), Some(id.as_str()));
        let progress = &job["progress"];
        assert_eq!(progress["episode"].as_u64(), Some(EPISODES as u64), "{job}");
        assert_eq!(
            progress["episodes"].as_u64(),
            Some(EPISODES as u64),
            "{job}"
        );

        let result = service
            .get_json(&format!("/api/jobs/{id}/result"))
            .expect("result");
        check_result(&result, &["follow", "follow-lagged", "follow-tangent"]);
        assert_eq!(
            result["reward_curve"].as_array().unwrap().len(),
            EPISODES as usize
        );
        check_every_gcode(&service, id, &result);

        let svg = service
            .get_text(&format!("/api/jobs/{id}/pattern.svg"))
            .expect("pattern.svg");
        assert!(svg.contains("<svg"), "pattern.svg");

        // One progress event per episode, in order, all in the one attempt.
        let events = stored_events(&service.database, id.parse().unwrap()).unwrap();
        let episodes: Vec<u64> = progress_episodes(&events).iter().map(|e| e.1).collect();
        assert_eq!(episodes, (1..=EPISODES as u64).collect::<Vec<_>>());

        // The same events reach a browser through SSE.
        let streamed = service.events(id).unwrap();
        let streamed_progress = streamed
            .iter()
            .filter(|(name, _)| name == "progress")
            .count();
        assert_eq!(streamed_progress, EPISODES as usize, "SSE: {streamed:?}");

        // The first progress event carries the latest deposit for the live overlay: finite
        // (x, y) points in metres, at most 300 of them.
        let first = streamed
            .iter()
            .find(|(name, _)| name == "progress")
            .map(|(_, data)| &data["payload"])
            .expect("a progress event");
        let live = first["deposited_m"]
            .as_array()
            .unwrap_or_else(|| panic!("no deposited_m in the first progress event: {first}"));
        assert!(
            (2..=300).contains(&live.len()),
            "{} live points",
            live.len()
        );
        assert!(live.iter().all(|p| p.as_array().is_some_and(
            |xy| xy.len() == 2 && xy.iter().all(|v| v.as_f64().is_some_and(f64::is_finite))
        )));
    }
}

/// The result has the policy and both baselines, each with finite metrics, the deposit, the
/// nozzle path and the target as used.
fn check_result(result: &Value, baselines: &[&str]) {
    let policy = &result["policy"];
    assert_eq!(policy["name"], "policy");
    let mut names: Vec<&str> = result["baselines"]
        .as_array()
        .expect("baselines")
        .iter()
        .map(|b| b["name"].as_str().unwrap())
        .collect();
    names.sort();
    assert_eq!(names, baselines);
    let rollouts = std::iter::once(policy).chain(result["baselines"].as_array().unwrap());
    for rollout in rollouts {
        let metrics = &rollout["metrics"];
        for key in [
            "mean_deviation_m",
            "frechet_m",
            "hausdorff_m",
            "rms_deviation_m",
            "reward",
            "composite_score_m",
        ] {
            let value = metrics[key].as_f64();
            assert!(
                value.is_some_and(f64::is_finite),
                "{}: metrics.{key} = {:?}",
                rollout["name"],
                metrics[key]
            );
        }
        assert!(!rollout["deposited"].as_array().unwrap().is_empty());
        assert!(!rollout["nozzle"].as_array().unwrap().is_empty());
    }
    assert!(result["target"]["points_m"].as_array().unwrap().len() >= 2);
    // Delivered: the controller with the lowest composite score, ties to the first: the
    // policy, or the zero-shot path in a job that trained no episode
    let mut candidates: Vec<&Value> = std::iter::once(policy)
        .chain(result["baselines"].as_array().unwrap())
        .collect();
    if result["episodes_done"] == 0
        && let Some(at) = candidates.iter().position(|r| r["name"] == "pretrained")
    {
        let zero_shot = candidates.remove(at);
        candidates.insert(0, zero_shot);
    }
    let best = candidates
        .into_iter()
        .min_by(|a, b| {
            let score = |r: &Value| r["metrics"]["composite_score_m"].as_f64().unwrap();
            score(a).total_cmp(&score(b))
        })
        .unwrap();
    assert_eq!(
        result["delivered"]["controller"], best["name"],
        "{}",
        result["delivered"]
    );
    assert_eq!(
        result["delivered"]["composite_score_m"],
        best["metrics"]["composite_score_m"]
    );
}

/// `/gcode` is the delivered controller's path, and `?controller=NAME` serves each one's.
fn check_every_gcode(service: &Service, id: &str, result: &Value) {
    let delivered = result["delivered"]["controller"].as_str().unwrap();
    let gcode = service
        .get_text(&format!("/api/jobs/{id}/gcode"))
        .expect("G-code");
    check_gcode(&gcode, result, delivered);
    let rollouts =
        std::iter::once(&result["policy"]).chain(result["baselines"].as_array().unwrap());
    for rollout in rollouts {
        let name = rollout["name"].as_str().unwrap();
        let text = service
            .get_text(&format!("/api/jobs/{id}/gcode?controller={name}"))
            .unwrap_or_else(|e| panic!("G-code of {name}: {e}"));
        check_gcode(&text, result, name);
        if name == delivered {
            assert_eq!(text, gcode, "gcode/{name}.gcode differs from path.gcode");
        }
    }
}

/// The G-code parses (gcode 0.7, strictly) and its moves follow the policy's nozzle path
/// turned by the result's `target_heading_rad` into the target's frame as given: the X and Y
/// extents of the moves match the turned path's within the default profile's merge tolerance
/// of 0.01 mm plus the 1e-4 mm of the written decimals (the profile places the print on the
/// bed, so extents, not absolute positions).
fn check_gcode(text: &str, result: &Value, controller: &str) {
    let moves = gcode_moves(text).expect("the G-code parses");
    let printing: Vec<_> = moves.iter().filter(|m| m.g == 1).collect();
    assert!(printing.len() >= 2, "G1 moves in:\n{text}");
    // The travel (G0) to the first sample and the printing moves (G1) together visit the path.
    let x_mm: Vec<f64> = moves.iter().filter_map(|m| m.x_mm).collect();
    let y_mm: Vec<f64> = moves.iter().filter_map(|m| m.y_mm).collect();
    // The G-code repeats the stabilisation first: from where the nozzle was held still, along
    // +x to where the learned path starts.
    let rollout = std::iter::once(&result["policy"])
        .chain(result["baselines"].as_array().unwrap())
        .find(|r| r["name"] == controller)
        .unwrap_or_else(|| panic!("no rollout {controller}"));
    let nozzle = rollout["nozzle"].as_array().unwrap();
    let still = &result["lead_in"]["still_nozzle_m"];
    let heading = result["target_heading_rad"]
        .as_f64()
        .expect("target_heading_rad in the result");
    let (sin, cos) = heading.sin_cos();
    let (mut path_x, mut path_y) = (Vec::new(), Vec::new());
    let points = nozzle
        .iter()
        .map(|n| [n[1].as_f64().unwrap(), n[2].as_f64().unwrap()])
        .chain(std::iter::once([
            still[0]
                .as_f64()
                .expect("lead_in.still_nozzle_m in the result"),
            still[1].as_f64().unwrap(),
        ]));
    for [x, y] in points {
        path_x.push((cos * x - sin * y) * 1e3);
        path_y.push((sin * x + cos * y) * 1e3);
    }
    let extent = |v: &[f64]| {
        v.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
            - v.iter().cloned().fold(f64::INFINITY, f64::min)
    };
    assert!(
        (extent(&x_mm) - extent(&path_x)).abs() < GCODE_TOLERANCE_MM,
        "x extent: G-code {}, path {}",
        extent(&x_mm),
        extent(&path_x)
    );
    assert!(
        (extent(&y_mm) - extent(&path_y)).abs() < GCODE_TOLERANCE_MM,
        "y extent: G-code {}, path {}",
        extent(&y_mm),
        extent(&path_y)
    );
    // The path is centred on the default profile's origin, the middle of its 220 mm bed.
    let middle = |v: &[f64]| {
        0.5 * (v.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
            + v.iter().cloned().fold(f64::INFINITY, f64::min))
    };
    for (axis, v) in [("x", &x_mm), ("y", &y_mm)] {
        assert!(
            (middle(v) - 110.0).abs() < GCODE_TOLERANCE_MM,
            "{axis}: the G-code's middle is at {} mm, not the bed centre",
            middle(v)
        );
    }
}

/// The README's first job: the `line` preset (8 cm) with every other field at its default, here
/// with a small budget. Its nozzle path starts several centimetres from the simulator's origin
/// (the lead-in runs first), and the G-code must still fit the default bed.
#[test]
fn the_default_line_preset_job_succeeds_with_gcode_on_the_bed() {
    let _serial = serial();
    let service = Service::start(1).expect("service starts");
    let id = service
        .create_job(&serde_json::json!({"target": {"preset": "line"}, "training": {"episodes": 2}}))
        .expect("job created");
    let job = service
        .wait_terminal(&id, Duration::from_secs(300))
        .expect("job finishes");
    assert_eq!(state(&job), "succeeded", "{job}\n{}", service.log_tail());
    let result = service
        .get_json(&format!("/api/jobs/{id}/result"))
        .expect("result");
    // The default job refines a plan first: it is reported, and the kept policy (whose first
    // candidate is that plan) is never worse than it.
    check_result(
        &result,
        &[
            "follow",
            "follow-lagged",
            "follow-tangent",
            "pretrained",
            "refine",
        ],
    );
    let score = |name: &str| {
        std::iter::once(&result["policy"])
            .chain(result["baselines"].as_array().unwrap())
            .find(|r| r["name"] == name)
            .unwrap()["metrics"]["composite_score_m"]
            .as_f64()
            .unwrap()
    };
    assert!(score("policy") <= score("refine") && score("refine") <= score("follow-tangent"));
    check_every_gcode(&service, &id, &result);
}

#[test]
fn a_study_runs_its_children_through_the_queue_on_two_workers() {
    let _serial = serial();
    let service = Service::start(2).expect("service starts");
    // Both workers polling before the study exists, so that neither can take both children
    // while the other is still loading libtorch.
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    while std::fs::read_to_string(service.log_path())
        .unwrap_or_default()
        .matches("worker started")
        .count()
        < 2
    {
        assert!(
            std::time::Instant::now() < deadline,
            "two workers did not start:\n{}",
            service.log_tail()
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let body = serde_json::json!({
        "name": "two heights",
        "spec": short_spec(2, 3),
        "vary": {"nozzle.height_m": [0.015, 0.03]}
    });
    let response = service
        .http
        .post(service.url("/api/studies"))
        .json(&body)
        .send()
        .expect("POST /api/studies");
    assert_eq!(response.status().as_u16(), 201);
    let study: Value = response.json().unwrap();
    let path = format!("/api/studies/{}", study["id"]);
    let deadline = std::time::Instant::now() + Duration::from_secs(300);
    let study = loop {
        let study = service.get_json(&path).expect("study");
        if !matches!(study["state"].as_str(), Some("queued" | "running")) {
            break study;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "study unfinished: {study}\n{}",
            service.log_tail()
        );
        std::thread::sleep(Duration::from_millis(300));
    };
    assert_eq!(
        study["state"],
        "succeeded",
        "{study}\n{}",
        service.log_tail()
    );
    let mut workers = std::collections::BTreeSet::new();
    let mut times = Vec::new();
    for (child, height) in study["children"]
        .as_array()
        .unwrap()
        .iter()
        .zip([0.015, 0.03])
    {
        let result = &child["result"];
        assert_eq!(result["height_m"], height, "{child}");
        // v* is the printing speed over √(g h): the metrics of the delivered controller carry it.
        let v_star = result["v_star"].as_f64().expect("v*");
        let (length, time) = (
            result["printed_length_m"].as_f64().unwrap(),
            result["print_time_s"].as_f64().unwrap(),
        );
        assert!(
            (v_star - length / time / (9.81f64 * height).sqrt()).abs() < 1e-9,
            "{result}"
        );
        times.push(time);
        let curvature = &result["curvature"];
        assert_eq!(
            curvature["arc_length_m"].as_array().unwrap().len(),
            curvature["aligned_per_m"].as_array().unwrap().len()
        );
        assert!(result["deposit_m"].as_array().unwrap().len() >= 2);
        assert_eq!(result["frame"], "target", "{result}");
        let id = child["job"]["id"].as_i64().unwrap();
        let claims: Vec<String> = stored_events(&service.database, id)
            .unwrap()
            .iter()
            .filter(|e| e.payload["state"] == "running")
            .filter_map(|e| e.payload["worker_id"].as_str().map(str::to_string))
            .collect();
        workers.extend(claims);
    }
    assert_eq!(
        workers.len(),
        2,
        "the two children ran on the two workers: {workers:?}"
    );
    assert!(times.iter().all(|t| *t > 0.0));
}

/// A pretrained job (the default `training.init`) on a follow-tangent base: its first progress
/// event is the shipped writer's zero-shot path, with its metrics, deposit and a G-code that
/// parses; the result says the policy started from the writer and lists the writer's path as
/// the `pretrained` controller. With `episodes: 0` the job is that path alone; with
/// `init: "scratch"` there is no zero-shot event.
#[test]
fn a_pretrained_job_sends_the_writers_zero_shot_path_first_then_fine_tunes() {
    let _serial = serial();
    let service = Service::start(1).expect("service starts");
    let spec = |training: Value| {
        serde_json::json!({
            "target": {"preset": "sine", "length_m": 0.04},
            "nozzle": {"height_m": 0.05},
            "training": training,
        })
    };
    let fine_tuned = service
        .create_job(&spec(
            serde_json::json!({"base": "follow-tangent", "episodes": 2, "eval_every": 1}),
        ))
        .expect("job created");
    let zero_only = service
        .create_job(&spec(serde_json::json!({"episodes": 0})))
        .expect("job created");
    let scratch = service
        .create_job(&spec(
            serde_json::json!({"base": "follow-tangent", "episodes": 1, "init": "scratch"}),
        ))
        .expect("job created");
    for id in [&fine_tuned, &zero_only, &scratch] {
        let job = service
            .wait_terminal(id, Duration::from_secs(300))
            .expect("job finishes");
        assert_eq!(state(&job), "succeeded", "{job}\n{}", service.log_tail());
    }

    let progress = |id: &str| -> Vec<Value> {
        service
            .events(id)
            .expect("events")
            .into_iter()
            .filter(|(name, _)| name == "progress")
            .map(|(_, v)| v["payload"].clone())
            .collect()
    };
    for id in [&fine_tuned, &zero_only] {
        let events = progress(id);
        let first = events.first().expect("a progress event");
        assert_eq!(first["phase"], "zero-shot", "{first}");
        assert_eq!(first["deposited_from"], "zero-shot");
        assert!(first["deposited_m"].as_array().unwrap().len() > 10);
        assert!(
            first["eval_composite_score_m"]
                .as_f64()
                .unwrap()
                .is_finite()
        );
        let gcode = first["gcode"].as_str().expect("the zero-shot G-code");
        assert!(gcode_moves(gcode).expect("it parses").len() > 10);
        // The first is a first look: the best of some of the writer's prints; the second, the
        // best of them all, follows before any training.
        assert_eq!(first["zero_shot_search"], "first", "{first}");
        let prints = first["zero_shot_prints"]
            .as_u64()
            .expect("zero_shot_prints");
        let of = first["zero_shot_prints_of"]
            .as_u64()
            .expect("zero_shot_prints_of");
        assert!(0 < prints && prints < of, "{prints} of {of}");
        assert!(first["init"]["fine_tune_deadband"].is_null(), "{first}");
        let zero_shots: Vec<&Value> = events
            .iter()
            .filter(|e| e["phase"] == "zero-shot")
            .collect();
        assert_eq!(zero_shots.len(), 2, "{zero_shots:?}");
        let complete = zero_shots[1];
        assert_eq!(complete, &events[1], "before any training event");
        assert_eq!(complete["zero_shot_search"], "complete", "{complete}");
        assert!(gcode_moves(complete["gcode"].as_str().expect("its G-code")).is_ok());
        let result = service
            .get_json(&format!("/api/jobs/{id}/result"))
            .expect("result");
        assert_eq!(result["init"]["requested"], "pretrained");
        assert_eq!(result["init"]["zero_shot"], true);
        // the zero-shot print's dead band, chosen on this target among the tried ones
        let band = result["init"]["deadband"].as_f64().expect("init.deadband");
        // (trainer::ZERO_SHOT_DEADBANDS: this crate does not link the trainer)
        assert!([0.0, 0.05, 0.15, 0.3].contains(&band), "{band}");
        // and its smoothing, chosen with the band
        let smoothing = result["init"]["smoothing"]
            .as_f64()
            .expect("init.smoothing");
        assert!(
            [0.0, 0.3, 0.5, 0.7, 0.85].contains(&smoothing),
            "{smoothing}"
        );
        // the pair the policy started from the writer fine-tunes through, from the same lists
        let fine_band = result["init"]["fine_tune_deadband"]
            .as_f64()
            .expect("init.fine_tune_deadband");
        assert!([0.0, 0.05, 0.15, 0.3].contains(&fine_band), "{fine_band}");
        let fine_smoothing = result["init"]["fine_tune_smoothing"]
            .as_f64()
            .expect("init.fine_tune_smoothing");
        assert!(
            [0.0, 0.3, 0.5, 0.7, 0.85].contains(&fine_smoothing),
            "{fine_smoothing}"
        );
        // the base both act on: follow-tangent (1) or one of the blends tried
        for key in ["lag_turn", "fine_tune_lag_turn"] {
            let share = result["init"][key]
                .as_f64()
                .unwrap_or_else(|| panic!("init.{key}"));
            assert!([1.0, 0.25, 0.5, 0.75].contains(&share), "{key} {share}");
        }
        // and whether the zero-shot writer was averaged with its mirror image
        assert!(
            result["init"]["mirror_averaged"].is_boolean(),
            "{}",
            result["init"]
        );
        assert_eq!(
            result["init"]["policy_init"], "pretrained",
            "{}",
            result["init"]
        );
        let pretrained = result["baselines"]
            .as_array()
            .unwrap()
            .iter()
            .find(|b| b["name"] == "pretrained")
            .expect("the pretrained controller");
        // The complete zero-shot event carried the path the result scores, and the init the
        // result names.
        assert_eq!(
            pretrained["metrics"]["composite_score_m"].as_f64(),
            complete["eval_composite_score_m"].as_f64()
        );
        assert_eq!(complete["init"], result["init"]);
        check_every_gcode(&service, id, &result);
    }
    let result = service
        .get_json(&format!("/api/jobs/{zero_only}/result"))
        .expect("result");
    assert_eq!(result["episodes_done"], 0);
    assert_eq!(result["reward_curve"].as_array().unwrap().len(), 0);

    assert!(progress(&scratch).iter().all(|e| e["phase"] != "zero-shot"));
    let result = service
        .get_json(&format!("/api/jobs/{scratch}/result"))
        .expect("result");
    assert_eq!(result["init"]["requested"], "scratch");
    assert_eq!(result["init"]["zero_shot"], false);
    assert!(
        result["baselines"]
            .as_array()
            .unwrap()
            .iter()
            .all(|b| b["name"] != "pretrained")
    );
}
