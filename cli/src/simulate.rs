//! `ropetrick simulate --config CONFIG.json --out RESULT.json [--svg PATTERN.svg]`: run the
//! simulator for a given nozzle motion (CONFIG and RESULT as docs/contracts.md §3
//! gives them; `viscous_thread::config` owns both). Unknown or out-of-range fields
//! are refused with the field's name; runs longer than a moment show progress on stderr.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Result, anyhow};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use viscous_thread::config::{SimConfig, run as run_simulation};

use crate::io;

/// Arguments of `ropetrick simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// The simulation: fluid, nozzle, motion, duration_s, optional substrate and numerics.
    #[arg(long, value_name = "CONFIG.json")]
    config: PathBuf,
    /// Where to write the result (deposited points, contact, nozzle path, stats).
    #[arg(long, value_name = "RESULT.json")]
    out: PathBuf,
    /// Also draw the deposited pattern and the nozzle path as SVG.
    #[arg(long, value_name = "PATTERN.svg")]
    svg: Option<PathBuf>,
}

/// Runs `ropetrick simulate`.
pub fn run(args: SimulateArgs) -> Result<()> {
    let text = io::read_text(&args.config)?;
    let config = parse_config(&text).map_err(|e| anyhow!("{}: {e}", args.config.display()))?;

    let bar = ProgressBar::new(1000);
    bar.set_style(
        ProgressStyle::with_template("{spinner} simulated {msg} [{bar:30}] {elapsed} ({eta} left)")
            .expect("a valid progress template")
            .progress_chars("=> "),
    );
    bar.enable_steady_tick(Duration::from_millis(200));
    let duration_s = config.duration_s;
    let result = run_simulation(&config, &mut |fraction| {
        bar.set_position((1000.0 * fraction) as u64);
        bar.set_message(format!("{:.2} / {duration_s:.2} s", fraction * duration_s));
    });
    bar.finish_and_clear();
    let result = result.map_err(|e| anyhow!("simulation failed: {e}"))?;

    io::write_json(&args.out, &result)?;
    if let Some(svg_path) = &args.svg {
        let deposit: Vec<[f64; 2]> = result.deposited.iter().map(|p| [p.x_m, p.y_m]).collect();
        let nozzle: Vec<[f64; 2]> = result.nozzle.iter().map(|n| [n[1], n[2]]).collect();
        // No target in a simulation: the deposit in red, the nozzle path in blue.
        let svg = pattern::svg_out::deposit_svg(&deposit, Some(&nozzle));
        io::write_bytes(svg_path, svg.as_bytes())?;
    }
    eprintln!(
        "ropetrick: {} deposited points over {:.2} s simulated in {:.1} s wall -> {}",
        result.deposited.len(),
        result.stats.sim_time_s,
        result.stats.wall_time_s,
        args.out.display()
    );
    Ok(())
}

/// Parses and validates CONFIG; the error names the offending field (its dotted path for
/// unknown or mistyped fields, the simulator's own field name for out-of-range values).
fn parse_config(text: &str) -> Result<SimConfig> {
    let deserializer = &mut serde_json::Deserializer::from_str(text);
    let config: SimConfig = serde_path_to_error::deserialize(deserializer).map_err(|e| {
        let path = e.path().to_string();
        if path == "." {
            anyhow!("{}", e.inner())
        } else {
            anyhow!("field `{path}`: {}", e.inner())
        }
    })?;
    config.validate().map_err(|e| anyhow!("{e}"))?;
    Ok(config)
}
