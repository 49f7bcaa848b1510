//! `ropetrick study --spec JOB.json --vary FIELD=V1,V2,... --out DIR`: the offline twin of
//! `POST /api/studies`. It checks every child spec and target first (the same plan the server
//! makes, `jobs::study`), then trains the children with `ropetrick-learn train` into
//! `DIR/NN-VALUE/`, one after the other or `--jobs N` at a time, and aggregates them into
//! `DIR/study.json` (the server's child summaries), `DIR/study.csv` (the trade-off table) and
//! `DIR/study.svg` (the deposits side by side to scale). With `--resume`, finished children are
//! kept and checkpointed ones continue.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{Context, Result, anyhow, bail};
use clap::Args;
use jobs::study::ChildResult;
use jobs::{JobSpec, StudyRequest};
use serde::Serialize;
use serde_json::Value;

use crate::io::{read_text, write_bytes, write_json};
use crate::learn;

/// Arguments of `ropetrick study`.
#[derive(Debug, Args)]
pub struct StudyArgs {
    /// The base job spec (the same JSON as `POST /api/jobs`).
    #[arg(long, value_name = "JOB.json")]
    spec: PathBuf,
    /// The varied field and its values: `FIELD=V1,V2,...`, FIELD a dotted path of the job spec
    /// (e.g. `nozzle.height_m=0.02,0.04,0.07,0.1`); each value is read as JSON, else as text
    /// (`configuration=ribe-2006,seed-5pas`).
    #[arg(long, value_name = "FIELD=V1,V2,...")]
    vary: String,
    /// Output directory: one sub-directory per value, and the study's summary files.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// A label for the study.
    #[arg(long)]
    name: Option<String>,
    /// Keep children already finished in DIR and continue checkpointed ones.
    #[arg(long)]
    resume: bool,
    /// libtorch intra-op threads of each child's training.
    #[arg(long, env = "ROPETRICK_TORCH_THREADS")]
    torch_threads: Option<usize>,
    /// Children trained at once (each its own `ropetrick-learn train` process). Above 1, each
    /// child's progress goes to `DIR/NN-VALUE/train.log` instead of the terminal.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=64))]
    jobs: u32,
}

/// `FIELD=V1,V2,...` as the field and its JSON values.
fn parse_vary(text: &str) -> Result<(String, Vec<Value>)> {
    let (field, values) = text.split_once('=').ok_or_else(|| {
        anyhow!("--vary {text:?}: expected FIELD=V1,V2,... (e.g. nozzle.height_m=0.02,0.05)")
    })?;
    let field = field.trim();
    if field.is_empty() {
        bail!("--vary {text:?}: the field before `=` is empty");
    }
    let values = values
        .split(',')
        .map(str::trim)
        .filter(|v| !v.is_empty())
        .map(|v| serde_json::from_str::<Value>(v).unwrap_or_else(|_| Value::String(v.into())))
        .collect();
    Ok((field.to_string(), values))
}

/// A directory name for a value: its position, then the value with anything odd replaced.
fn child_dir_name(position: usize, value: &Value) -> String {
    let text = match value {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    };
    let slug: String = text
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '_') {
                c
            } else {
                '_'
            }
        })
        .take(40)
        .collect();
    format!("{position:02}-{slug}")
}

/// One child in `study.json`.
#[derive(Debug, Serialize)]
struct ChildOut {
    position: usize,
    value: Value,
    dir: String,
    state: &'static str,
    error: Option<String>,
    result: Option<ChildResult>,
}

/// `study.json`.
#[derive(Debug, Serialize)]
struct StudyOut {
    name: Option<String>,
    field: String,
    values: Vec<Value>,
    spec: JobSpec,
    children: Vec<ChildOut>,
}

/// Runs `ropetrick study`.
pub fn run(args: StudyArgs) -> Result<()> {
    let text = read_text(&args.spec)?;
    let spec: Value = serde_json::from_str(&text)
        .with_context(|| format!("{}: malformed JSON", args.spec.display()))?;
    let (field, values) = parse_vary(&args.vary)?;
    let mut vary = serde_json::Map::new();
    vary.insert(field, Value::Array(values));
    let plan = StudyRequest {
        name: args.name.clone(),
        spec,
        vary,
    }
    .plan()
    .map_err(|e| {
        // The plan names `spec.X` for the base and `vary...` for the values: say it as flags.
        let field = e.field.strip_prefix("spec.").unwrap_or(&e.field);
        anyhow!("{}: field `{field}`: {}", origin(&e.field, &args), e.reason)
    })?;
    for (i, child) in plan.children.iter().enumerate() {
        setup::task_setup(child).map_err(|e| {
            anyhow!(
                "--vary value {} ({}): field `{}`: {}",
                i + 1,
                plan.values[i],
                e.field,
                e.reason
            )
        })?;
    }
    if !args.resume
        && args.out.is_dir()
        && std::fs::read_dir(&args.out)
            .with_context(|| format!("reading {}", args.out.display()))?
            .next()
            .is_some()
    {
        bail!(
            "{} is not empty: pass --resume to continue the study in it, or choose a new directory",
            args.out.display()
        );
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let exe = learn::executable()?;

    // Children are taken in order by `--jobs` threads, each running one training process.
    let next = AtomicUsize::new(0);
    let done: Mutex<Vec<Option<ChildOut>>> =
        Mutex::new((0..plan.children.len()).map(|_| None).collect());
    let quiet = args.jobs > 1;
    std::thread::scope(|scope| {
        for _ in 0..args.jobs.min(plan.children.len() as u32) {
            scope.spawn(|| {
                loop {
                    let position = next.fetch_add(1, Ordering::SeqCst);
                    let (Some(value), Some(spec)) =
                        (plan.values.get(position), plan.children.get(position))
                    else {
                        break;
                    };
                    let child = run_child(
                        &exe,
                        &args,
                        &plan.field,
                        position,
                        plan.children.len(),
                        value,
                        spec,
                        quiet,
                    );
                    if let Ok(mut slots) = done.lock() {
                        slots[position] = Some(child);
                    }
                }
            });
        }
    });
    let children: Vec<ChildOut> = done
        .into_inner()
        .map_err(|_| anyhow!("a study thread panicked"))?
        .into_iter()
        .flatten()
        .collect();

    let out = StudyOut {
        name: plan.name,
        field: plan.field,
        values: plan.values,
        spec: plan.base,
        children,
    };
    write_json(&args.out.join("study.json"), &out)?;
    write_bytes(&args.out.join("study.csv"), trade_off_csv(&out)?.as_bytes())?;
    write_bytes(&args.out.join("study.svg"), deposits_svg(&out)?.as_bytes())?;
    print_table(&out);
    let failed = out
        .children
        .iter()
        .filter(|c| c.state != "succeeded")
        .count();
    if failed > 0 {
        bail!(
            "{failed} of {} children failed (study.json says why); the others are summarised in {}",
            out.children.len(),
            args.out.display()
        );
    }
    Ok(())
}

fn origin(field: &str, args: &StudyArgs) -> String {
    if field.starts_with("vary") {
        format!("--vary {}", args.vary)
    } else if field == "name" {
        "--name".into()
    } else {
        args.spec.display().to_string()
    }
}

/// Trains and summarises the child at `position` (of `count`), saying so on stderr.
#[allow(clippy::too_many_arguments)]
fn run_child(
    exe: &Path,
    args: &StudyArgs,
    field: &str,
    position: usize,
    count: usize,
    value: &Value,
    spec: &JobSpec,
    quiet: bool,
) -> ChildOut {
    let name = child_dir_name(position, value);
    let dir = args.out.join(&name);
    eprintln!(
        "ropetrick: study {}/{count}: {field} = {value} -> {}",
        position + 1,
        dir.display()
    );
    let (state, error, result) = match train_child(exe, &dir, spec, args, quiet) {
        Ok(()) => match summarise(&dir, spec) {
            Ok(r) => ("succeeded", None, Some(r)),
            Err(e) => ("failed", Some(format!("{e:#}")), None),
        },
        Err(e) => ("failed", Some(format!("{e:#}")), None),
    };
    match &error {
        Some(e) => eprintln!("ropetrick: study child {name} failed: {e}"),
        None if quiet => eprintln!("ropetrick: study child {name} finished"),
        None => {}
    }
    ChildOut {
        position,
        value: value.clone(),
        dir: name,
        state,
        error,
        result,
    }
}

/// Trains one child with `ropetrick-learn train`, unless `--resume` finds it finished. With
/// `quiet`, the training's stderr (its progress bar) goes to `train.log` in the child's folder.
fn train_child(
    exe: &Path,
    dir: &Path,
    spec: &JobSpec,
    args: &StudyArgs,
    quiet: bool,
) -> Result<()> {
    let spec_path = dir.join("spec.json");
    let result_path = dir.join("result.json");
    if args.resume && result_path.is_file() {
        let same = read_text(&spec_path)
            .ok()
            .and_then(|t| serde_json::from_str::<Value>(&t).ok())
            == serde_json::to_value(spec).ok();
        if same {
            eprintln!("ropetrick: already finished, kept");
            return Ok(());
        }
        bail!(
            "{} holds a result for another spec; move it away or choose a new directory",
            dir.display()
        );
    }
    write_json(&spec_path, spec)?;
    let mut command = Command::new(exe);
    command
        .arg("train")
        .arg("--spec")
        .arg(&spec_path)
        .arg("--out")
        .arg(dir);
    if args.resume {
        command.arg("--resume");
    }
    if let Some(n) = args.torch_threads {
        command.arg("--torch-threads").arg(n.to_string());
    }
    if quiet {
        let log = dir.join("train.log");
        let file =
            std::fs::File::create(&log).with_context(|| format!("creating {}", log.display()))?;
        command.stderr(file).stdout(std::process::Stdio::null());
    }
    let status = command
        .status()
        .with_context(|| format!("starting {}", exe.display()))?;
    if !status.success() {
        if quiet {
            bail!(
                "ropetrick train exited with {status} (its output: {})",
                dir.join("train.log").display()
            );
        }
        bail!("ropetrick train exited with {status}");
    }
    Ok(())
}

fn summarise(dir: &Path, spec: &JobSpec) -> Result<ChildResult> {
    let path = dir.join("result.json");
    let value: Value = serde_json::from_str(&read_text(&path)?)
        .with_context(|| format!("{}: malformed JSON", path.display()))?;
    let own = setup::load_spec_target(spec).ok().map(|t| t.curve.points_m);
    ChildResult::from_result(&value, Some(spec.nozzle.height_m), own.as_deref())
        .with_context(|| path.display().to_string())
}

fn value_text(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// The trade-off table: one row per child, the delivered controller's numbers.
fn trade_off_csv(study: &StudyOut) -> Result<String> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "position",
        &study.field,
        "state",
        "delivered",
        "mean_deviation_m",
        "hausdorff_m",
        "curvature_error",
        "composite_score_m",
        "v_star",
        "print_time_s",
        "printed_length_m",
    ])?;
    let num = |v: Option<f64>| v.map(|x| format!("{x}")).unwrap_or_default();
    for c in &study.children {
        let r = c.result.as_ref();
        w.write_record([
            c.position.to_string(),
            value_text(&c.value),
            c.state.to_string(),
            r.map(|r| r.delivered.clone()).unwrap_or_default(),
            num(r.and_then(|r| r.mean_deviation_m)),
            num(r.and_then(|r| r.hausdorff_m)),
            num(r.and_then(|r| r.curvature_error)),
            num(r.and_then(|r| r.composite_score_m)),
            num(r.and_then(|r| r.v_star)),
            num(r.and_then(|r| r.print_time_s)),
            num(r.and_then(|r| r.printed_length_m)),
        ])?;
    }
    let bytes = w
        .into_inner()
        .map_err(|e| anyhow!("writing the CSV: {e}"))?;
    Ok(String::from_utf8(bytes)?)
}

/// The finished children's targets and deposits side by side at one scale.
fn deposits_svg(study: &StudyOut) -> Result<String> {
    let finished: Vec<(&ChildOut, &ChildResult)> = study
        .children
        .iter()
        .filter_map(|c| Some((c, c.result.as_ref()?)))
        .collect();
    let targets: Vec<Option<pattern::Polyline>> = finished
        .iter()
        .map(|(_, r)| {
            if r.target_bridge.len() + 1 == r.target_m.len() {
                pattern::Polyline::with_bridges(r.target_m.clone(), r.target_bridge.clone()).ok()
            } else {
                pattern::Polyline::new(r.target_m.clone()).ok()
            }
        })
        .collect();
    let captions: Vec<String> = finished
        .iter()
        .map(|(c, r)| {
            format!(
                "{} = {}: ε {}",
                study.field,
                value_text(&c.value),
                r.curvature_error
                    .map(|e| format!("{e:.3}"))
                    .unwrap_or_else(|| "-".into())
            )
        })
        .collect();
    let panels: Vec<pattern::svg_out::Panel> = finished
        .iter()
        .zip(&targets)
        .zip(&captions)
        .map(|(((_, r), t), caption)| pattern::svg_out::Panel {
            caption,
            target: t.as_ref(),
            printed: Some(&r.deposit_m),
        })
        .collect();
    Ok(pattern::svg_out::panels_svg(&panels))
}

fn print_table(study: &StudyOut) {
    println!(
        "{:>14}  {:<14} {:>9} {:>9} {:>7} {:>9} {:>7} {:>8}",
        study.field, "delivered", "mean mm", "Hausd mm", "ε", "comp mm", "v*", "time s"
    );
    let f = |v: Option<f64>, scale: f64, digits: usize| {
        v.map(|x| format!("{:.*}", digits, x * scale))
            .unwrap_or_else(|| "-".into())
    };
    for c in &study.children {
        match &c.result {
            Some(r) => println!(
                "{:>14}  {:<14} {:>9} {:>9} {:>7} {:>9} {:>7} {:>8}",
                value_text(&c.value),
                r.delivered,
                f(r.mean_deviation_m, 1e3, 3),
                f(r.hausdorff_m, 1e3, 3),
                f(r.curvature_error, 1.0, 3),
                f(r.composite_score_m, 1e3, 3),
                f(r.v_star, 1.0, 4),
                f(r.print_time_s, 1.0, 1),
            ),
            None => println!("{:>14}  {}", value_text(&c.value), c.state),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn vary_values_are_json_else_text() {
        let (field, values) = parse_vary("nozzle.height_m=0.02, 0.04,0.1").unwrap();
        assert_eq!(field, "nozzle.height_m");
        assert_eq!(values, vec![json!(0.02), json!(0.04), json!(0.1)]);
        let (_, values) = parse_vary("configuration=ribe-2006,seed-5pas").unwrap();
        assert_eq!(values, vec![json!("ribe-2006"), json!("seed-5pas")]);
        assert!(parse_vary("nozzle.height_m").is_err());
        assert!(parse_vary("=0.1,0.2").is_err());
    }

    #[test]
    fn child_directories_sort_by_position_and_are_plain_names() {
        assert_eq!(child_dir_name(3, &json!(0.07)), "03-0.07");
        assert_eq!(child_dir_name(0, &json!("a b/c")), "00-a_b_c");
    }
}
