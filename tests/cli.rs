//! The offline subcommands through the real binary: `simulate`, `target` and `metrics` on good
//! input write what the contracts say; on bad input they exit non-zero with a message that
//! names the problem (the field, the file), and never panic.

use std::path::Path;

use ropetrick_e2e::ropetrick;
use serde_json::{Value, json};

fn write(dir: &Path, name: &str, text: &str) -> String {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path.to_string_lossy().into_owned()
}

fn read_json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Asserts a failed run: non-zero exit, no panic, stderr mentions every `needle`.
fn assert_refused(output: &std::process::Output, needles: &[&str]) {
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        !output.status.success(),
        "expected failure, stderr: {stderr}"
    );
    assert!(!stderr.contains("panicked"), "panicked: {stderr}");
    for needle in needles {
        assert!(stderr.contains(needle), "stderr lacks {needle:?}: {stderr}");
    }
}

#[test]
fn simulate_writes_the_result_contract_and_svg() {
    let dir = tempfile::tempdir().unwrap();
    let config = write(
        dir.path(),
        "config.json",
        &json!({
            "nozzle": {"height_m": 0.02},
            "motion": {"constant_velocity": [0.01, 0.0, 0.0, 0.0, 0.0]},
            "duration_s": 1.0
        })
        .to_string(),
    );
    let out = dir.path().join("result.json");
    let svg = dir.path().join("pattern.svg");
    let output = ropetrick(&[
        "simulate",
        "--config",
        &config,
        "--out",
        out.to_str().unwrap(),
        "--svg",
        svg.to_str().unwrap(),
    ]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let result = read_json(&out);
    let deposited = result["deposited"].as_array().expect("deposited");
    assert!(!deposited.is_empty(), "a 1 s run from 2 cm lays thread");
    let times: Vec<f64> = deposited
        .iter()
        .map(|p| p["t_s"].as_f64().unwrap())
        .collect();
    // Points come in order along the thread; a vertex's touch-down time is interpolated
    // within a step, so neighbours may swap by up to one 0.01 s sample, never more.
    assert!(
        times.iter().all(|t| (0.0..=1.0 + 1e-9).contains(t)),
        "{times:?}"
    );
    assert!(
        times.windows(2).all(|w| w[1] >= w[0] - 0.01 - 1e-9),
        "deposition order: {times:?}"
    );
    for key in ["x_m", "y_m", "t_s", "radius_m"] {
        assert!(deposited[0][key].is_number(), "deposited[0].{key}");
    }
    // The nozzle moves exactly as told: x = vx t.
    let nozzle = result["nozzle"].as_array().expect("nozzle");
    let last = nozzle.last().unwrap().as_array().unwrap();
    let (t, x) = (last[0].as_f64().unwrap(), last[1].as_f64().unwrap());
    assert!((x - 0.01 * t).abs() < 1e-9, "nozzle x {x} at t {t}");
    assert!(result["contact"].is_array());
    let stats = &result["stats"];
    for key in [
        "sim_time_s",
        "wall_time_s",
        "steps",
        "mean_active_nodes",
        "real_time_factor",
        "volume_error_rel",
    ] {
        assert!(stats[key].is_number(), "stats.{key} in {stats}");
    }
    assert!((stats["sim_time_s"].as_f64().unwrap() - 1.0).abs() < 1e-6);
    let svg_text = std::fs::read_to_string(&svg).unwrap();
    assert!(svg_text.contains("<svg"), "an SVG document");
    // A simulation has no target: the deposit is drawn as the printed layer, not as a target.
    assert!(
        svg_text.contains(r#"class="printed""#),
        "deposit drawn as printed"
    );
    assert!(
        !svg_text.contains(r#"class="target"#),
        "no target layer in a simulation"
    );
}

#[test]
fn simulate_refuses_unknown_and_out_of_range_fields_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("result.json");
    let out = out.to_str().unwrap();
    let cases = [
        (
            json!({"fluid": {"viscosity": 5.0}, "motion": {"constant_velocity": [0,0,0,0,0]}, "duration_s": 0.1}),
            "viscosity",
        ),
        (
            json!({"nozzle": {"height_m": -0.01}, "motion": {"constant_velocity": [0,0,0,0,0]}, "duration_s": 0.1}),
            "height_m",
        ),
        (
            json!({"motion": {"constant_velocity": [0,0,0,0,0]}}),
            "duration_s",
        ),
    ];
    for (index, (config, field)) in cases.iter().enumerate() {
        let path = write(dir.path(), &format!("bad{index}.json"), &config.to_string());
        let output = ropetrick(&["simulate", "--config", &path, "--out", out]);
        assert_refused(&output, &[field]);
        assert!(
            !Path::new(out).exists(),
            "nothing written for a refused config"
        );
    }
    let missing = ropetrick(&["simulate", "--config", "/nonexistent/c.json", "--out", out]);
    assert_refused(&missing, &["/nonexistent/c.json"]);
}

#[test]
fn target_normalises_a_preset_and_an_svg() {
    let dir = tempfile::tempdir().unwrap();
    let preset = write(dir.path(), "sine.json", r#"{"preset": "sine"}"#);
    let svg = write(dir.path(), "wave.svg", ropetrick_e2e::SMALL_SVG);
    for input in [preset, svg] {
        let out = dir.path().join("target.json");
        let preview = dir.path().join("preview.svg");
        let output = ropetrick(&[
            "target",
            "--in",
            &input,
            "--out",
            out.to_str().unwrap(),
            "--svg",
            preview.to_str().unwrap(),
        ]);
        assert!(
            output.status.success(),
            "{input}: {}",
            String::from_utf8_lossy(&output.stderr)
        );
        let target = read_json(&out);
        let points = target["curve"]["points_m"]
            .as_array()
            .expect("curve.points_m");
        assert!(points.len() >= 2);
        for key in ["width_m", "height_m", "length_m"] {
            assert!(target[key].as_f64().unwrap() > 0.0, "{input}: {key}");
        }
        assert!(target["warnings"].is_array());
        assert!(std::fs::read_to_string(&preview).unwrap().contains("<svg"));
    }
    // The SVG is 10 mm wide in physical units (path from x = 1 mm to x = 11 mm).
    let target = read_json(&dir.path().join("target.json"));
    let width = target["width_m"].as_f64().unwrap();
    assert!((width - 0.010).abs() < 1e-4, "width {width}");
}

#[test]
fn target_refuses_bad_files_naming_them() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("target.json");
    let out = out.to_str().unwrap();
    let broken = write(dir.path(), "broken.svg", "<svg xmlns=");
    assert_refused(
        &ropetrick(&["target", "--in", &broken, "--out", out]),
        &["broken.svg"],
    );
    let one_point = write(dir.path(), "one.json", r#"{"points_m": [[0.0, 0.0]]}"#);
    assert_refused(
        &ropetrick(&["target", "--in", &one_point, "--out", out]),
        &["one.json"],
    );
    let unknown = write(
        dir.path(),
        "unknown.json",
        r#"{"preset": "no-such-preset"}"#,
    );
    assert_refused(
        &ropetrick(&["target", "--in", &unknown, "--out", out]),
        &["no-such-preset"],
    );
    assert!(!Path::new(out).exists());
}

#[test]
fn target_advises_on_printability_at_a_height_and_refuses_a_bad_one() {
    let dir = tempfile::tempdir().unwrap();
    // A serpentine 40 mm wide, rows 1.5 mm apart: finer than the 1.7 mm coil at 5 cm.
    let mut points = Vec::new();
    for k in 0..6 {
        let y = k as f64 * 1.5e-3;
        let (a, b) = if k % 2 == 0 { (0.0, 0.04) } else { (0.04, 0.0) };
        points.push([a, y]);
        points.push([b, y]);
    }
    let input = write(
        dir.path(),
        "hatch.json",
        &json!({ "points_m": points }).to_string(),
    );
    let out = dir.path().join("target.json");
    let output = ropetrick(&[
        "target",
        "--in",
        &input,
        "--out",
        out.to_str().unwrap(),
        "--height-m",
        "0.05",
    ]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    assert!(stderr.contains("1.5 mm across"), "{stderr}");
    let target = read_json(&out);
    let advice = &target["printability"];
    assert_eq!(
        advice["warnings"][0]["code"], "feature-smaller-than-coil",
        "{advice}"
    );
    assert!(advice["thread"]["coil_radius_m"].as_f64().unwrap() > 1.5e-3);
    assert!(
        advice["suggested_height_m"].is_null(),
        "the suggestion is in the warning"
    );
    assert!(
        advice["warnings"][0]["suggested_height_m"]
            .as_f64()
            .unwrap()
            < 0.05
    );
    // The curve itself is what it is without the flags.
    assert!(target["curve"]["points_m"].as_array().unwrap().len() >= 12);

    let bad = dir.path().join("bad.json");
    assert_refused(
        &ropetrick(&[
            "target",
            "--in",
            &input,
            "--out",
            bad.to_str().unwrap(),
            "--height-m",
            "2",
        ]),
        &["--height-m", "out of range"],
    );
    assert!(!bad.exists());
}

#[test]
fn metrics_measure_a_known_offset() {
    let dir = tempfile::tempdir().unwrap();
    // A 2 cm line and the same line 1 mm higher: every deviation is exactly 1 mm.
    let line: Vec<[f64; 2]> = (0..=200).map(|i| [i as f64 * 1e-4, 0.0]).collect();
    let shifted: Vec<[f64; 2]> = line.iter().map(|p| [p[0], p[1] + 1e-3]).collect();
    let target = write(
        dir.path(),
        "t.json",
        &json!({ "points_m": line }).to_string(),
    );
    let printed_json = write(
        dir.path(),
        "p.json",
        &json!({ "points_m": shifted }).to_string(),
    );
    let mut csv = String::from("x_m,y_m\n");
    for p in &shifted {
        csv.push_str(&format!("{},{}\n", p[0], p[1]));
    }
    let printed_csv = write(dir.path(), "p.csv", &csv);
    for printed in [&printed_json, &printed_csv] {
        let out = dir.path().join("metrics.json");
        let output = ropetrick(&[
            "metrics",
            "--target",
            &target,
            "--printed",
            printed,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(
            output.status.success(),
            "{printed}: {}",
            String::from_utf8_lossy(&output.stderr)
        );
        let metrics = read_json(&out);
        let mean = metrics["mean_deviation_m"].as_f64().unwrap();
        assert!(
            (mean - 1e-3).abs() < 1e-6,
            "{printed}: mean deviation {mean}"
        );
        let hausdorff = metrics["hausdorff_m"].as_f64().unwrap();
        assert!(
            (hausdorff - 1e-3).abs() < 1e-6,
            "{printed}: hausdorff {hausdorff}"
        );
    }
    // A curve against itself: zero deviation.
    let out = dir.path().join("self.json");
    let output = ropetrick(&[
        "metrics",
        "--target",
        &target,
        "--printed",
        &target,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(output.status.success());
    assert!(read_json(&out)["mean_deviation_m"].as_f64().unwrap().abs() < 1e-12);

    // README's chain: `ropetrick target` writes target.json, `ropetrick metrics` reads it back.
    let csv_target = write(dir.path(), "line.csv", &csv);
    let normalised = dir.path().join("target.json");
    let output = ropetrick(&[
        "target",
        "--in",
        &csv_target,
        "--out",
        normalised.to_str().unwrap(),
    ]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let out = dir.path().join("chained.json");
    let normalised = normalised.to_str().unwrap();
    let output = ropetrick(&[
        "metrics",
        "--target",
        normalised,
        "--printed",
        normalised,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(read_json(&out)["hausdorff_m"].as_f64().unwrap().abs() < 1e-12);
}

#[test]
fn metrics_refuse_bad_input_naming_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("metrics.json");
    let out = out.to_str().unwrap();
    let target = write(dir.path(), "t.json", r#"{"points_m": [[0, 0], [0.01, 0]]}"#);
    let no_points = write(dir.path(), "p.json", r#"{"something": 1}"#);
    assert_refused(
        &ropetrick(&[
            "metrics",
            "--target",
            &target,
            "--printed",
            &no_points,
            "--out",
            out,
        ]),
        &["p.json", "points_m"],
    );
    let not_json = write(dir.path(), "q.json", "[[0, 0], [0.01");
    assert_refused(
        &ropetrick(&[
            "metrics",
            "--target",
            &target,
            "--printed",
            &not_json,
            "--out",
            out,
        ]),
        &["q.json", "JSON"],
    );
    assert!(!Path::new(out).exists());
}

#[test]
fn study_trains_each_value_and_summarises_them_and_refuses_a_bad_field() {
    let _serial = ropetrick_e2e::serial();
    let dir = tempfile::tempdir().unwrap();
    let spec = write(
        dir.path(),
        "spec.json",
        &ropetrick_e2e::short_spec(2, 5).to_string(),
    );
    let out = dir.path().join("study");
    let out_s = out.to_string_lossy().into_owned();
    let run = |extra: &[&str]| {
        let mut args = vec![
            "study",
            "--spec",
            &spec,
            "--vary",
            "nozzle.max_speed_m_s=0.02,0.04",
            "--out",
            &out_s,
            "--name",
            "speeds",
        ];
        args.extend_from_slice(extra);
        ropetrick(&args)
    };
    // Both children at once: each training's progress goes to its own log.
    let output = run(&["--jobs", "2"]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let study = read_json(&out.join("study.json"));
    assert_eq!(study["field"], "nozzle.max_speed_m_s");
    assert_eq!(study["name"], "speeds");
    let children = study["children"].as_array().unwrap();
    assert_eq!(children.len(), 2);
    for (child, speed) in children.iter().zip([0.02, 0.04]) {
        assert_eq!(child["state"], "succeeded", "{child}");
        let dir = out.join(child["dir"].as_str().unwrap());
        assert_eq!(
            read_json(&dir.join("spec.json"))["nozzle"]["max_speed_m_s"],
            speed
        );
        assert!(dir.join("path.gcode").is_file());
        assert!(
            dir.join("train.log").is_file(),
            "--jobs 2 logs each training"
        );
        assert!(child["result"]["curvature_error"].is_number(), "{child}");
        // Drawn as the target was given: a 1 cm line from (0, 0) along +x.
        assert_eq!(child["result"]["frame"], "target", "{child}");
        assert_eq!(child["result"]["target_m"][0], json!([0.0, 0.0]), "{child}");
    }
    let csv = std::fs::read_to_string(out.join("study.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "{csv}");
    assert!(csv.starts_with("position,nozzle.max_speed_m_s,state,delivered"));
    let svg = std::fs::read_to_string(out.join("study.svg")).unwrap();
    assert_eq!(svg.matches("class=\"panel\"").count(), 2);
    // The table on stdout has a row per value.
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        stdout.contains("0.02") && stdout.contains("0.04"),
        "{stdout}"
    );

    // Again into the same directory: refused without --resume, kept with it.
    assert_refused(&run(&[]), &["not empty", "--resume"]);
    let again = run(&["--resume"]);
    assert!(again.status.success());
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert_eq!(
        stderr.matches("already finished, kept").count(),
        2,
        "{stderr}"
    );

    // Bad requests name the problem and train nothing.
    let fresh = dir.path().join("bad").to_string_lossy().into_owned();
    for (vary, needles) in [
        ("nozzle.heigth_m=0.02,0.03", &["--vary", "not a field"][..]),
        ("nozzle.height_m=0.02,0.5", &["vary.nozzle.height_m[1]"][..]),
        ("nozzle.height_m", &["FIELD=V1,V2"][..]),
    ] {
        let output = ropetrick(&["study", "--spec", &spec, "--vary", vary, "--out", &fresh]);
        assert_refused(&output, needles);
    }
    assert!(!Path::new(&fresh).exists(), "nothing was written");
}

/// `serve --workers=0` and `worker` given `flag` both exit refusing it with `needles`.
fn assert_serve_and_worker_refuse(data_dir: &str, flag: &str, needles: &[&str]) {
    let serve = ropetrick(&["serve", "--workers=0", "--bind=127.0.0.1:0", data_dir, flag]);
    assert_refused(&serve, needles);
    let worker = ropetrick(&["worker", data_dir, flag]);
    assert_refused(&worker, needles);
}

#[test]
fn serve_and_worker_refuse_a_bad_database_url_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let data_dir = format!("--data-dir={}", dir.path().display());
    for (url, says) in [
        ("mysql://db/ropetrick", "unknown scheme \"mysql\""),
        ("sqlite://", "needs a file path"),
        (
            "postgres://db:notaport/ropetrick",
            "postgres://db:notaport/ropetrick",
        ),
    ] {
        assert_serve_and_worker_refuse(
            &data_dir,
            &format!("--database-url={url}"),
            &["database_url", says],
        );
    }
    // An unreachable PostgreSQL fails at start, saying which database (password hidden).
    let serve = ropetrick(&[
        "serve",
        "--workers=0",
        "--bind=127.0.0.1:0",
        &data_dir,
        "--database-url=postgres://rt:hunter2@127.0.0.1:1/ropetrick",
    ]);
    assert_refused(&serve, &["postgres://rt:***@127.0.0.1:1/ropetrick"]);
    assert!(!String::from_utf8_lossy(&serve.stderr).contains("hunter2"));
}

#[test]
fn serve_and_worker_refuse_a_bad_or_unreachable_artifact_store_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let data_dir = format!("--data-dir={}", dir.path().display());
    for (url, says) in [
        ("gs://bucket/x", "unknown scheme \"gs\""),
        ("file://relative", "absolute"),
        ("s3://x/prefix", "bucket \"x\""),
        ("/srv/artifacts", "not a URL"),
    ] {
        assert_serve_and_worker_refuse(
            &data_dir,
            &format!("--artifact-store={url}"),
            &["artifact_store", says],
        );
    }
    // A store that does not answer fails the start, naming it (a port nothing listens on).
    let port = ropetrick_e2e::free_port();
    let unreachable = std::process::Command::new(ropetrick_e2e::ropetrick_bin())
        .args([
            "serve",
            "--workers=0",
            "--bind=127.0.0.1:0",
            &data_dir,
            "--artifact-store=s3://ropetrick-nowhere/p",
        ])
        .env("AWS_ENDPOINT_URL", format!("http://127.0.0.1:{port}"))
        .env("AWS_ALLOW_HTTP", "true")
        .env("AWS_ACCESS_KEY_ID", "k")
        .env("AWS_SECRET_ACCESS_KEY", "s")
        .env("AWS_DEFAULT_REGION", "us-east-1")
        .output()
        .unwrap();
    assert_refused(
        &unreachable,
        &["reaching the artifact store s3://ropetrick-nowhere/p"],
    );
}

/// `ropetrick pretrain` writes weights, their manifest and licence that load; the same command
/// twice gives the same validation history and the same weights (one seed, one result); a
/// damaged weights file is refused by `train --pretrained` with the checksum reason; bad
/// arguments are refused by name.
#[test]
fn pretrain_is_reproducible_and_damaged_weights_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let run = |out: &Path| {
        let output = ropetrick(&[
            "pretrain",
            "--out",
            out.to_str().unwrap(),
            "--episodes",
            "60",
            "--eval-every",
            "30",
            "--heights-cm",
            "5",
            "--curves-per-height",
            "2",
            "--validation-per-height",
            "1",
            "--hindsight-prints",
            "1",
            "--hindsight-epochs",
            "2",
            "--deadbands",
            "0,0.3",
            "--lag-turn",
            "0.75",
            "--window-s",
            "3",
            "--torch-threads",
            "1",
        ]);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(output.status.success(), "{stderr}");
        assert!(stderr.contains("sha256"), "{stderr}");
        assert!(stderr.contains("hindsight round 1"), "{stderr}");
        assert!(stderr.contains("dead band 0.3: validation"), "{stderr}");
        // the validations are against the base the writer was trained on
        assert!(
            stderr.contains("of the base turning 0.75 of the lag"),
            "{stderr}"
        );
    };
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    run(&a);
    run(&b);
    let manifest = read_json(&a.join("manifest.json"));
    assert_eq!(manifest["format"], "ropetrick-pretrained-policy");
    assert_eq!(manifest["training"]["episodes"], 60);
    assert!(
        manifest["training"]["command"]
            .as_str()
            .unwrap()
            .contains("--episodes 60")
    );
    assert!(
        manifest["training"]["command"]
            .as_str()
            .unwrap()
            .contains("--hindsight-prints 1")
    );
    assert!(
        manifest["training"]["command"]
            .as_str()
            .unwrap()
            .contains("--deadbands 0,0.3")
    );
    let command = manifest["training"]["command"].as_str().unwrap();
    assert!(
        command.contains("--lag-turn 0.75 --window-s 3"),
        "{command}"
    );
    // the writer's base and window travel with it: jobs print it on that base
    assert_eq!(manifest["residual"]["lag_turn"], 0.75);
    assert_eq!(manifest["residual"]["window_s"], 3.0);
    let band = manifest["residual"]["deadband"].as_f64().unwrap();
    assert!(band == 0.0 || band == 0.3, "{band}");
    assert!(a.join("LICENSE").is_file());
    let history =
        |d: &Path| read_json(&d.join("checkpoint/pretrain_state.json"))["reports"].clone();
    let strip_times = |mut v: Value| {
        for r in v.as_array_mut().unwrap() {
            r.as_object_mut().unwrap().remove("wall_time_s");
        }
        v
    };
    assert_eq!(strip_times(history(&a)), strip_times(history(&b)));
    // the hindsight round is validated before the first episode
    assert_eq!(history(&a)[0]["hindsight_round"], 0);
    assert_eq!(history(&a)[0]["episode"], 0);
    assert_eq!(
        std::fs::read(a.join("weights.json")).unwrap(),
        std::fs::read(b.join("weights.json")).unwrap()
    );

    // A damaged weights file: `train` refuses to start from it, naming the checksum.
    let weights = a.join("weights.json");
    let mut bytes = std::fs::read(&weights).unwrap();
    let at = bytes.iter().position(|c| c.is_ascii_digit()).unwrap();
    bytes[at] = if bytes[at] == b'1' { b'2' } else { b'1' };
    std::fs::write(&weights, bytes).unwrap();
    let spec = write(dir.path(), "job.json", r#"{"target": {"preset": "line"}}"#);
    let output = ropetrick(&[
        "train",
        "--spec",
        &spec,
        "--out",
        dir.path().join("out").to_str().unwrap(),
        "--pretrained",
        a.to_str().unwrap(),
    ]);
    assert_refused(&output, &["checksum mismatch", "ropetrick pretrain"]);

    // bad settings, each refused by name before anything runs
    let out = dir.path().join("c");
    let refusals: [(&[&str], &[&str]); 6] = [
        (&["--budget-s=-1"], &["--budget-s"]),
        (&["--lag-turn", "1.5"], &["residual.lag_turn"]),
        (&["--window-s", "0"], &["residual.window_s"]),
        (&["--heights-cm", "30"], &["heights_m"]),
        (&["--deadbands", "0,1"], &["deadbands", "[0, 1)"]),
        (
            &["--learning-rate", "0"],
            &["learner.learning_rate", "must be finite and > 0"],
        ),
    ];
    for (bad, needles) in refusals {
        let mut args = vec!["pretrain", "--out", out.to_str().unwrap()];
        args.extend_from_slice(bad);
        assert_refused(&ropetrick(&args), needles);
    }
}

/// `ropetrick train` on a target drawn along +y: the simulator turns it to leave along +x, and
/// the G-code and pattern.svg turn the motion back, so the printer lays the line along y as it
/// was drawn (the result records the turn as `target_heading_rad`, the G-code header too).
#[test]
fn train_writes_gcode_in_the_orientation_the_target_was_drawn_in() {
    let dir = tempfile::tempdir().unwrap();
    let spec = write(
        dir.path(),
        "up.json",
        r#"{"target": {"points_m": [[0.0, 0.0], [0.0, 0.03]]},
            "nozzle": {"height_m": 0.03}, "training": {"episodes": 0}}"#,
    );
    let out = dir.path().join("up");
    let output = ropetrick(&["train", "--spec", &spec, "--out", out.to_str().unwrap()]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let result = read_json(&out.join("result.json"));
    // The set-up's printability advice is kept with the result: the thread at 3 cm, the line's
    // features, and no warning for a straight 3 cm line.
    let advice = &result["printability"];
    assert_eq!(advice["height_m"], 0.03, "{advice}");
    assert!(
        advice["thread"]["coil_radius_m"].as_f64().unwrap() > 0.0,
        "{advice}"
    );
    assert_eq!(advice["features"]["corners"], 0, "{advice}");
    assert_eq!(advice["warnings"], json!([]), "{advice}");
    let heading = result["target_heading_rad"].as_f64().unwrap();
    assert!(
        (heading - std::f64::consts::FRAC_PI_2).abs() < 1e-9,
        "{heading}"
    );
    let gcode = std::fs::read_to_string(out.join("path.gcode")).unwrap();
    assert!(
        gcode.contains("; frame: the target's as given (the simulator's turned by 90.000 deg)"),
        "{gcode:.2000}"
    );
    let moves = ropetrick_e2e::gcode_moves(&gcode).expect("the G-code parses");
    let extent = |v: Vec<f64>| {
        v.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
            - v.iter().cloned().fold(f64::INFINITY, f64::min)
    };
    let x_mm = extent(moves.iter().filter_map(|m| m.x_mm).collect());
    let y_mm = extent(moves.iter().filter_map(|m| m.y_mm).collect());
    // The 3 cm line and the lead-in before it run along y; across it only the thread's lag
    // and the controllers' corrections, a few millimetres.
    assert!(y_mm > 30.0, "y extent {y_mm} mm");
    assert!(x_mm < 0.2 * y_mm, "x extent {x_mm} mm against y {y_mm} mm");
    // pattern.svg is drawn the same way: taller than wide.
    let svg = std::fs::read_to_string(out.join("pattern.svg")).unwrap();
    let size = |name: &str| -> f64 {
        let at = svg.find(&format!("{name}=\"")).unwrap() + name.len() + 2;
        let text = &svg[at..];
        text[..text
            .find(|c: char| !(c.is_ascii_digit() || c == '.'))
            .unwrap()]
            .parse()
            .unwrap()
    };
    assert!(size("height") > 2.0 * size("width"), "{svg:.400}");
}

/// `ropetrick pretrain --init DIR` starts from a writer: the run validates it before the first
/// episode (a report at episode 0), and the manifest's command and `init_weights_sha256` name
/// it, also after a resume without `--init`; a writer kept unchanged keeps its height range.
/// A damaged writer, a start beside the hindsight regression and a resume naming another
/// writer than the checkpoint's are refused with the reason.
#[test]
fn pretrain_starts_from_a_writer_and_refuses_a_damaged_one() {
    let dir = tempfile::tempdir().unwrap();
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/generalist");
    let shipped_sha = read_json(&shipped.join("manifest.json"))["weights_sha256"].clone();
    // a run of no episodes on one 2 cm training and one validation curve
    let tiny_run = |out: &Path, extra: &[&str]| {
        let mut args = vec![
            "pretrain",
            "--out",
            out.to_str().unwrap(),
            "--episodes",
            "0",
            "--heights-cm",
            "2",
            "--curves-per-height",
            "1",
            "--validation-per-height",
            "1",
            "--torch-threads",
            "1",
        ];
        args.extend_from_slice(extra);
        ropetrick(&args)
    };
    let pretrain = |out: &Path, init: &Path, extra: &[&str]| {
        let mut args = vec!["--init", init.to_str().unwrap()];
        args.extend_from_slice(extra);
        tiny_run(out, &args)
    };
    // the manifest in `out` names the shipped writer as the run's start
    let records_the_shipped_start = |out: &Path| {
        let manifest = read_json(&out.join("manifest.json"));
        assert_eq!(manifest["training"]["init_weights_sha256"], shipped_sha);
        let command = manifest["training"]["command"].as_str().unwrap().to_owned();
        assert!(
            command.ends_with(&format!("--init {}", shipped.display())),
            "{command}"
        );
        manifest
    };
    let out = dir.path().join("from-shipped");
    let output = pretrain(&out, &shipped, &[]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    assert!(stderr.contains("starting from"), "{stderr}");
    let manifest = records_the_shipped_start(&out);
    let reports = read_json(&out.join("checkpoint/pretrain_state.json"))["reports"].clone();
    assert_eq!(reports.as_array().unwrap().len(), 1, "{reports}");
    assert_eq!(reports[0]["episode"], 0);
    // Nothing trained, so the writer is kept unchanged, and it keeps its own height range
    // rather than claiming the 2 cm this run validated it at.
    let shipped_manifest = read_json(&shipped.join("manifest.json"));
    assert_eq!(manifest["weights_sha256"], shipped_sha);
    assert_eq!(
        manifest["height_range_m"], shipped_manifest["height_range_m"],
        "{stderr}"
    );

    // Resumed without --init, the run still records the writer its checkpoint started from.
    let resume = |out: &Path, extra: &[&str]| {
        let mut args = vec!["--resume"];
        args.extend_from_slice(extra);
        tiny_run(out, &args)
    };
    std::fs::remove_file(out.join("manifest.json")).unwrap();
    let output = resume(&out, &[]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    records_the_shipped_start(&out);

    // A run from an untrained network (another writer: other weights), and a resume that
    // names a writer its checkpoint did not start from, either way round.
    let untrained = dir.path().join("untrained");
    let output = resume(&untrained, &[]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert_ne!(
        read_json(&untrained.join("manifest.json"))["weights_sha256"],
        shipped_sha
    );
    let output = resume(&out, &["--init", untrained.to_str().unwrap()]);
    assert_refused(&output, &["--init", "started from", "not"]);
    let output = resume(&untrained, &["--init", shipped.to_str().unwrap()]);
    assert_refused(&output, &["--init", "records no starting writer"]);

    let output = pretrain(
        &dir.path().join("with-hindsight"),
        &shipped,
        &["--hindsight-prints", "1"],
    );
    assert_refused(&output, &["init", "hindsight"]);

    // a copy of the shipped writer with one digit of its weights changed
    let damaged = dir.path().join("damaged");
    std::fs::create_dir_all(&damaged).unwrap();
    std::fs::copy(shipped.join("manifest.json"), damaged.join("manifest.json")).unwrap();
    let mut bytes = std::fs::read(shipped.join("weights.json")).unwrap();
    let at = bytes.iter().position(|c| c.is_ascii_digit()).unwrap();
    bytes[at] = if bytes[at] == b'1' { b'2' } else { b'1' };
    std::fs::write(damaged.join("weights.json"), bytes).unwrap();
    let output = pretrain(&dir.path().join("from-damaged"), &damaged, &[]);
    assert_refused(&output, &["--init", "checksum mismatch"]);
}
