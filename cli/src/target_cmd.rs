//! `ropetrick target --in FILE --out TARGET.json [--svg PREVIEW.svg]`: read a target (SVG,
//! points JSON, CSV, or a JSON target spec such as `{"preset": "sine"}`), normalise it with
//! `pattern`, and write it with its size and warnings.

use std::path::PathBuf;

use anyhow::{Result, anyhow};
use clap::Args;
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
    io::write_json(&args.out, &target)?;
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
    Ok(())
}
