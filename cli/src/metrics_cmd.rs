//! `ropetrick metrics --target T --printed P --out METRICS.json`: compare a printed curve with a
//! target using `pattern::metrics` (reward, distances, curvature, coherence, elastic alignment).
//! T is an SVG, CSV or points JSON; P is a CSV or a JSON holding points: `{"points_m": ...}`,
//! a bare `[[x, y], ...]`, the RESULT of `ropetrick simulate` (`deposited`), or the result.json
//! of a training (`policy.deposited`). Points are taken in place (no fitting or translation),
//! so the comparison is in the coordinates the files give; an SVG target is joined and moved
//! to start at the origin, as `ropetrick target` writes it.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use clap::Args;
use pattern::Polyline;
use pattern::metrics::{MetricOptions, evaluate};
use serde_json::Value;

use crate::io;

/// Arguments of `ropetrick metrics`.
#[derive(Debug, Args)]
pub struct MetricsArgs {
    /// The target curve: .svg, .csv or .json.
    #[arg(long, value_name = "T")]
    target: PathBuf,
    /// The printed curve: .csv or .json.
    #[arg(long, value_name = "P")]
    printed: PathBuf,
    /// Where to write the metrics JSON.
    #[arg(long, value_name = "METRICS.json")]
    out: PathBuf,
    /// Samples per Welch segment of the curvature coherence.
    #[arg(long)]
    coherence_segment: Option<usize>,
    /// Nozzle height (m), for v* = (S/t_p)/sqrt(g h).
    #[arg(long, value_name = "M")]
    height_m: Option<f64>,
    /// Printing time (s), for v*.
    #[arg(long, value_name = "S")]
    print_time_s: Option<f64>,
}

/// Runs `ropetrick metrics`.
pub fn run(args: MetricsArgs) -> Result<()> {
    let target = read_target(&args.target)?;
    let printed = read_printed(&args.printed)?;
    let mut options = MetricOptions {
        height_m: args.height_m,
        print_time_s: args.print_time_s,
        ..MetricOptions::default()
    };
    if let Some(segment) = args.coherence_segment {
        options.coherence_segment = segment;
    }
    let metrics =
        evaluate(&target, &printed, &options).map_err(|e| anyhow!("computing the metrics: {e}"))?;
    io::write_json(&args.out, &metrics)?;
    eprintln!(
        "ropetrick: mean deviation {:.3} mm, Frechet {:.3} mm, reward {:.4e} -> {}",
        metrics.mean_deviation_m * 1e3,
        metrics.frechet_m * 1e3,
        metrics.reward,
        args.out.display()
    );
    Ok(())
}

/// The target: JSON and CSV points in place; an SVG through `pattern` (joined into one stroke
/// and, as `ropetrick target` does, moved to start at the origin).
fn read_target(path: &Path) -> Result<Polyline> {
    let name = io::file_name(path).to_ascii_lowercase();
    let bytes = io::read_bytes(path)?;
    let context = || format!("target {}", path.display());
    if name.ends_with(".json") {
        return points_from_json(&bytes).with_context(context);
    }
    if name.ends_with(".csv") {
        return points_from_csv(&bytes).with_context(context);
    }
    let target = pattern::target_from_file_bytes(&bytes, &name, &pattern::Normalisation::default())
        .map_err(|e| anyhow!("{}: {e}", context()))?;
    Ok(target.curve)
}

/// The printed curve, in place: CSV, or JSON in any of the shapes the module doc lists.
fn read_printed(path: &Path) -> Result<Polyline> {
    let name = io::file_name(path).to_ascii_lowercase();
    let bytes = io::read_bytes(path)?;
    let context = || format!("printed {}", path.display());
    if name.ends_with(".csv") {
        return points_from_csv(&bytes).with_context(context);
    }
    points_from_json(&bytes).with_context(context)
}

/// Points from CSV with the header `x_m,y_m` or `x_mm,y_mm`, taken in place. (pattern's CSV
/// reader normalises the curve to start at the origin, which a comparison must not do.)
fn points_from_csv(bytes: &[u8]) -> Result<Polyline> {
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(bytes);
    let header: Vec<String> = reader
        .headers()
        .context("reading the CSV header")?
        .iter()
        .map(str::to_string)
        .collect();
    let scale = match header
        .iter()
        .map(String::as_str)
        .collect::<Vec<_>>()
        .as_slice()
    {
        ["x_m", "y_m", ..] => 1.0,
        ["x_mm", "y_mm", ..] => 1e-3,
        other => bail!("the CSV header must start with x_m,y_m or x_mm,y_mm, not {other:?}"),
    };
    let mut points = Vec::new();
    for (index, record) in reader.records().enumerate() {
        let record = record.with_context(|| format!("CSV row {}", index + 2))?;
        let coordinate = |column: usize| -> Result<f64> {
            let text = record.get(column).unwrap_or("");
            let value: f64 = text.parse().with_context(|| {
                format!(
                    "CSV row {}, {}: {text:?} is not a number",
                    index + 2,
                    header[column]
                )
            })?;
            if !value.is_finite() {
                bail!(
                    "CSV row {}, {}: not a finite number",
                    index + 2,
                    header[column]
                );
            }
            Ok(value * scale)
        };
        points.push([coordinate(0)?, coordinate(1)?]);
    }
    Polyline::new(points).map_err(|e| anyhow!("{e}"))
}

/// Points from JSON: `{"points_m"}`, `ropetrick target`'s `{"curve": {"points_m"}}`,
/// `[[x, y], ...]`, `{"deposited"}` or `{"policy": {"deposited"}}`.
fn points_from_json(bytes: &[u8]) -> Result<Polyline> {
    let value: Value = serde_json::from_slice(bytes).context("not valid JSON")?;
    let points = if let Some(points) = value.get("points_m") {
        xy_pairs(points, "points_m")?
    } else if let Some(points) = value.get("curve").and_then(|c| c.get("points_m")) {
        xy_pairs(points, "curve.points_m")?
    } else if value.is_array() {
        xy_pairs(&value, "the top-level array")?
    } else if let Some(deposited) = value
        .get("deposited")
        .or_else(|| value.get("policy").and_then(|p| p.get("deposited")))
    {
        deposited_points(deposited)?
    } else {
        bail!(
            "expected `points_m`, `curve.points_m`, an array of [x, y], `deposited` or \
             `policy.deposited`"
        );
    };
    Polyline::new(points).map_err(|e| anyhow!("{e}"))
}

fn xy_pairs(value: &Value, what: &str) -> Result<Vec<[f64; 2]>> {
    let pairs: Vec<[f64; 2]> = serde_json::from_value(value.clone())
        .with_context(|| format!("`{what}` must be a list of [x_m, y_m] pairs"))?;
    Ok(pairs)
}

fn deposited_points(value: &Value) -> Result<Vec<[f64; 2]>> {
    let Some(list) = value.as_array() else {
        bail!("`deposited` must be a list");
    };
    list.iter()
        .enumerate()
        .map(|(i, p)| {
            // {"x_m", "y_m", ...} objects, or [x, y, ...] arrays.
            let x = p.get("x_m").or_else(|| p.get(0)).and_then(Value::as_f64);
            let y = p.get("y_m").or_else(|| p.get(1)).and_then(Value::as_f64);
            match (x, y) {
                (Some(x), Some(y)) => Ok([x, y]),
                _ => Err(anyhow!("`deposited[{i}]` has no numeric x_m, y_m")),
            }
        })
        .collect()
}
