//! `ropetrick target --in FILE --out TARGET.json [--svg PREVIEW.svg] [--height-m H]
//! [--spec SPEC.json]`: read a target (SVG, points JSON, CSV, or a JSON target spec such as
//! `{"preset": "sine"}`), normalise it with `pattern`, and write it with its size and warnings;
//! with a height or a job spec, also the printability advice for that set-up
//! (`setup::advice`: the target's smallest features against the coil the thread lays there).

use std::path::PathBuf;

use anyhow::{Context, Result, anyhow};
use clap::Args;
use jobs::JobSpec;
use pattern::Normalisation;

use crate::io;

/// Arguments of `ropetrick target`.
#[derive(Debug, Args)]
pub struct TargetArgs {
    /// The target: .svg, .csv (x_m,y_m or x_mm,y_mm), or .json ({"points_m": ...} or
    /// {"preset": name, ...options}).
    #[arg(long = "in", value_name = "FILE")]
    input: PathBuf,
    /// Where to write the normalised target (JSON: curve, width_m, height_m, length_m, warnings).
    #[arg(long, value_name = "TARGET.json")]
    out: PathBuf,
    /// Also draw the normalised target as SVG.
    #[arg(long, value_name = "PREVIEW.svg")]
    svg: Option<PathBuf>,
    /// Scale the target uniformly to this width (m).
    #[arg(long, value_name = "M")]
    fit_width_m: Option<f64>,
    /// Resample the curve by arc length at this spacing (m).
    #[arg(long, value_name = "M")]
    spacing_m: Option<f64>,
    /// Advise on printability at this nozzle height (m); overrides the spec's.
    #[arg(long, value_name = "M")]
    height_m: Option<f64>,
    /// Advise on printability for this job spec's configuration, fluid and nozzle (its
    /// target is not used: the target is `--in`).
    #[arg(long, value_name = "SPEC.json")]
    spec: Option<PathBuf>,
}

/// Runs `ropetrick target`.
pub fn run(args: TargetArgs) -> Result<()> {
    let bytes = io::read_bytes(&args.input)?;
    let normalisation = Normalisation {
        fit_width_m: args.fit_width_m,
        spacing_m: args.spacing_m.or(Normalisation::default().spacing_m),
        ..Normalisation::default()
    };
    let target =
        pattern::target_from_file_bytes(&bytes, &io::file_name(&args.input), &normalisation)
            .map_err(|e| anyhow!("{}: {e}", args.input.display()))?;
    for warning in &target.warnings {
        eprintln!("ropetrick: warning: {}: {warning}", args.input.display());
    }
    let advice = if args.height_m.is_some() || args.spec.is_some() {
        Some(advise(&args, &target)?)
    } else {
        None
    };
    match &advice {
        None => io::write_json(&args.out, &target)?,
        Some(advice) => {
            for warning in &advice.warnings {
                eprintln!(
                    "ropetrick: warning: {}: {}",
                    args.input.display(),
                    warning.message
                );
            }
            let mut out = serde_json::to_value(&target).context("the target as JSON")?;
            if let Some(list) = out["warnings"].as_array_mut() {
                list.extend(
                    advice
                        .warnings
                        .iter()
                        .map(|w| serde_json::Value::String(w.message.clone())),
                );
            }
            out["printability"] = serde_json::to_value(advice).context("the advice as JSON")?;
            io::write_json(&args.out, &out)?;
        }
    }
    if let Some(svg) = &args.svg {
        io::write_bytes(
            svg,
            pattern::svg_out::pattern_svg(&target.curve, None, None).as_bytes(),
        )?;
    }
    eprintln!(
        "ropetrick: target {:.1} x {:.1} mm, length {:.1} mm, {} points -> {}",
        target.width_m * 1e3,
        target.height_m * 1e3,
        target.length_m * 1e3,
        target.curve.points_m.len(),
        args.out.display()
    );
    if let Some(advice) = &advice {
        match (&advice.thread, advice.expected_print_time_s) {
            (Some(t), Some(time_s)) => eprintln!(
                "ropetrick: at {:.1} cm the thread coils at R = {:.2} mm and lays {:.2} cm/s: \
                 print about {time_s:.0} s; {}",
                advice.height_m * 100.0,
                t.coil_radius_m * 1e3,
                t.laying_speed_m_s * 100.0,
                if advice.warnings.is_empty() {
                    "no printability warning".to_string()
                } else {
                    format!("{} printability warning(s)", advice.warnings.len())
                }
            ),
            _ => eprintln!("ropetrick: no steady thread measured (see the warning)"),
        }
    }
    Ok(())
}

/// The printability advice for `target` at the set-up the arguments give.
fn advise(
    args: &TargetArgs,
    target: &pattern::Target,
) -> Result<setup::advice::PrintabilityAdvice> {
    let mut spec = match &args.spec {
        Some(path) => JobSpec::from_json(&io::read_text(path)?)
            .map_err(|e| anyhow!("{}: {e}", path.display()))?,
        None => JobSpec::new(jobs::TargetSpec::Preset {
            preset: "line".into(),
            options: Default::default(),
        }),
    };
    if let Some(h) = args.height_m {
        spec.nozzle.height_m = h;
    }
    setup::advice::printability(&spec, target).map_err(|e| {
        let from = args
            .spec
            .as_ref()
            .map_or(String::new(), |p| format!("{}: ", p.display()));
        if e.field == "nozzle.height_m" && args.height_m.is_some() {
            anyhow!("--height-m: {}", e.reason)
        } else {
            anyhow!("{from}{e}")
        }
    })
}
