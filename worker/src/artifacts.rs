//! The files a finished training leaves in its directory: `result.json` (metrics of the policy
//! and of each baseline, deposited pattern, nozzle path, target as used, the delivered
//! controller, the printability advice of the set-up), `reward.csv` (one row per step),
//! `path.gcode` (the delivered controller's nozzle path for a real printer: the one with the
//! lowest composite shape score), `gcode/NAME.gcode` (every controller's) and `pattern.svg`
//! (the delivered controller's deposit).
//! The worker and `ropetrick train` both call [`write_artifacts`], so a job and an offline run
//! leave the same files.

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use jobs::{ArtifactKind, JobSpec};
use pattern::gcode::{GcodeMeta, TrajectorySample, write_gcode};
use trainer::{LeadIn, TrainOutcome};

/// The trainer checkpoint directory inside an artifact directory.
pub const CHECKPOINT_DIR: &str = "checkpoint";

/// What the artifacts need besides the outcome: the (normalised) spec, for the G-code machine
/// profile, the flow rate and the settings header, and the job id when there is one.
#[derive(Debug, Clone)]
pub struct ArtifactContext<'a> {
    /// The normalised job spec the outcome was trained from.
    pub spec: &'a JobSpec,
    /// The job id, written into the G-code header; `None` for an offline run.
    pub job_id: Option<String>,
}

/// One file written, with the kind the queue records it under.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WrittenArtifact {
    /// What it is (its file name is `kind.file_name()`).
    pub kind: ArtifactKind,
    /// Where it was written.
    pub path: PathBuf,
}

/// Writes result.json, reward.csv, path.gcode and pattern.svg into `dir` (created if needed).
/// Each file is written to a temporary name and renamed, so a reader never sees half a file.
pub fn write_artifacts(
    outcome: &TrainOutcome,
    context: &ArtifactContext<'_>,
    dir: &Path,
) -> Result<Vec<WrittenArtifact>> {
    fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut written = Vec::new();

    let mut result = serde_json::to_value(outcome).context("serialising the result")?;
    result["printability"] =
        serde_json::to_value(printability_of(context.spec)).context("serialising the advice")?;
    let result = serde_json::to_vec_pretty(&result).context("serialising the result")?;
    written.push(write_atomic(dir, ArtifactKind::Result, &result)?);
    written.push(write_atomic(
        dir,
        ArtifactKind::RewardCsv,
        &reward_csv(outcome)?,
    )?);
    let delivered = outcome.delivered_rollout();
    let gcode = gcode_for(
        &outcome.lead_in,
        &delivered.nozzle,
        outcome.target_heading_rad,
        context,
    )
    .with_context(|| format!("the delivered controller `{}`", delivered.name))?;
    written.push(write_atomic(dir, ArtifactKind::Gcode, gcode.as_bytes())?);
    written.push(write_controller_gcodes(outcome, context, dir)?);
    let svg = pattern_svg(outcome);
    written.push(write_atomic(dir, ArtifactKind::PatternSvg, svg.as_bytes())?);
    Ok(written)
}

/// The printability advice for `spec` (the coil radius and laying speed at its height against
/// its target's smallest features, with the warnings `ropetrick target` and the new-job page
/// give), so a job submitted without a preview still says what it was warned about. `None`
/// where the target or the set-up cannot be advised on (the job itself loaded them, so this
/// does not happen for a job that trained). It measures the coil at the job's height, and at
/// other heights where a feature is too small (about 1 s at worst for the default fluid, once
/// per process: the measurements are cached).
pub fn printability_of(spec: &JobSpec) -> Option<setup::advice::PrintabilityAdvice> {
    let target = setup::load_spec_target(spec).ok()?;
    setup::advice::printability(spec, &target).ok()
}

/// The reward curve as CSV, one row per episode, with a header naming each column (units in
/// the names, as everywhere).
pub fn reward_csv(outcome: &TrainOutcome) -> Result<Vec<u8>> {
    let mut writer = csv::Writer::from_writer(Vec::new());
    for report in &outcome.reward_curve {
        writer
            .serialize(report)
            .with_context(|| format!("writing episode {} to the reward CSV", report.episode))?;
    }
    if outcome.reward_curve.is_empty() {
        // serde writes the header with the first row; an empty curve still gets one.
        writer.write_record(REWARD_CSV_HEADER)?;
    }
    writer.into_inner().context("finishing the reward CSV")
}

/// Column names of reward.csv (the fields of `trainer::EpisodeReport`, in order).
const REWARD_CSV_HEADER: [&str; 16] = [
    "episode",
    "phase",
    "episode_return",
    "length_steps",
    "printed_length_m",
    "beta",
    "far_policy_fraction",
    "sigma",
    "wall_time_s",
    "eval_return",
    "eval_mean_deviation_m",
    "best_return",
    "terminal",
    "grad_steps",
    "eval_composite_score_m",
    "best_composite_score_m",
];

/// G-code of one controller's nozzle path (`nozzle`, rows of the outcome's rollouts), after
/// the stabilisation that precedes it ([`with_stabilisation`]), with the spec's machine
/// profile. The motion is turned by `heading_rad` (the outcome's `target_heading_rad`) back
/// into the frame the target was given in ([`turned_rows`]), then centred
/// ([`centred_trajectory`]), so the printer lays the drawing as drawn and the profile's
/// `origin_m` (the bed centre by default) is where the middle of the print goes.
pub fn gcode_for(
    lead_in: &LeadIn,
    nozzle: &[[f64; 6]],
    heading_rad: f64,
    context: &ArtifactContext<'_>,
) -> Result<String> {
    let profile = crate::convert::machine_profile(context.spec)?;
    let trajectory = centred_trajectory(&turned_rows(
        &with_stabilisation(lead_in, nozzle),
        heading_rad,
    ));
    let meta = GcodeMeta {
        job_id: context.job_id.clone(),
        settings_json: serde_json::to_string(context.spec).context("serialising the spec")?,
        flow_rate_m3_s: context.spec.resolved_flow_rate_m3_s(),
        frame_turn_rad: Some(heading_rad),
    };
    write_gcode(&trajectory, &profile, &meta).context("writing the G-code of the learned path")
}

/// `gcode/NAME.gcode` for every controller of the outcome (written to a temporary directory,
/// then renamed over the old one). A controller whose path cannot be written (it leaves the bed,
/// say) is left out with a warning: it is not the one delivered unless `path.gcode` failed too.
fn write_controller_gcodes(
    outcome: &TrainOutcome,
    context: &ArtifactContext<'_>,
    dir: &Path,
) -> Result<WrittenArtifact> {
    let name = ArtifactKind::ControllerGcode.file_name();
    let path = dir.join(name);
    let temporary = dir.join(format!(".{name}.tmp"));
    let _ = fs::remove_dir_all(&temporary);
    fs::create_dir_all(&temporary).with_context(|| format!("creating {}", temporary.display()))?;
    for rollout in outcome.rollouts() {
        match gcode_for(
            &outcome.lead_in,
            &rollout.nozzle,
            outcome.target_heading_rad,
            context,
        ) {
            Ok(gcode) => {
                let file = temporary.join(format!("{}.gcode", rollout.name));
                fs::write(&file, gcode).with_context(|| format!("writing {}", file.display()))?;
            }
            Err(e) => tracing::warn!(controller = %rollout.name, "no G-code: {e:#}"),
        }
    }
    let _ = fs::remove_dir_all(&path);
    fs::rename(&temporary, &path).with_context(|| format!("renaming to {}", path.display()))?;
    Ok(WrittenArtifact {
        kind: ArtifactKind::ControllerGcode,
        path,
    })
}

/// The whole motion a printer must make to lay what the simulator laid: the stabilisation the
/// trainer ran once before every episode's snapshot (the nozzle dispensing in place until the
/// coil is steady, then moving along +x at the lead-in speed until the trace is straight),
/// ending exactly where the learned path begins, then the learned path. Without it the
/// printer would start the learned path with a coiling thread the policy never saw. Rows are
/// [t, x, y, z, phi, theta] in the simulator's frame; a checkpoint from before the lead-in
/// was recorded (no still position) gives the learned path alone.
pub fn with_stabilisation(lead: &LeadIn, path: &[[f64; 6]]) -> Vec<[f64; 6]> {
    let mut rows = Vec::with_capacity(path.len() + 2);
    let recorded = lead.still_nozzle_m[2] > 0.0;
    if let Some(first) = path.first()
        && recorded
        && lead.motion_start_s < first[0]
    {
        let [x, y, z] = lead.still_nozzle_m;
        if lead.motion_start_s > 0.0 {
            rows.push([0.0, x, y, z, 0.0, 0.0]);
        }
        rows.push([lead.motion_start_s, x, y, z, 0.0, 0.0]);
    }
    rows.extend_from_slice(path);
    rows
}

/// Nozzle rows [t, x, y, z, φ, θ] turned by `heading_rad` about the origin, the tilt's azimuth
/// φ with them: from the simulator's frame, where the target leaves its start along +x, back
/// into the frame it was given in. Nothing in the model has a direction in the plane (the plate
/// is flat, gravity vertical), so the turned motion lays the same thread turned: the drawing as
/// drawn, not as the simulator happened to face it.
pub fn turned_rows(rows: &[[f64; 6]], heading_rad: f64) -> Vec<[f64; 6]> {
    let (s, c) = heading_rad.sin_cos();
    rows.iter()
        .map(|&[t, x, y, z, phi, theta]| {
            [t, c * x - s * y, s * x + c * y, z, phi + heading_rad, theta]
        })
        .collect()
}

/// The nozzle samples ([t, x, y, z, phi, theta], simulator frame) as G-code trajectory samples
/// moved so that the centre of their x–y bounding box is (0, 0). The simulator's origin is
/// where the stabilisation started, several centimetres behind the pattern (the lead-in runs
/// along +x before the first episode), so taking its frame as is pushed an 8 cm line off a
/// 22 cm bed.
pub fn centred_trajectory(nozzle: &[[f64; 6]]) -> Vec<TrajectorySample> {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for n in nozzle {
        for axis in 0..2 {
            lo[axis] = lo[axis].min(n[axis + 1]);
            hi[axis] = hi[axis].max(n[axis + 1]);
        }
    }
    let centre = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])];
    nozzle
        .iter()
        .map(|&[t, x, y, z, phi, theta]| {
            TrajectorySample::from_row([t, x - centre[0], y - centre[1], z, phi, theta])
        })
        .collect()
}

/// Target, the delivered controller's deposit and its nozzle path in one SVG, turned as the
/// G-code is ([`turned_rows`]): the drawing in the orientation it was given in.
pub fn pattern_svg(outcome: &TrainOutcome) -> String {
    let delivered = outcome.delivered_rollout();
    let (s, c) = outcome.target_heading_rad.sin_cos();
    let turn = |x: f64, y: f64| [c * x - s * y, s * x + c * y];
    let deposit: Vec<[f64; 2]> = delivered
        .deposited
        .iter()
        .map(|p| turn(p[0], p[1]))
        .collect();
    let nozzle: Vec<[f64; 2]> = delivered.nozzle.iter().map(|n| turn(n[1], n[2])).collect();
    let target = outcome.target.rotated(outcome.target_heading_rad);
    pattern::svg_out::pattern_svg(&target, Some(&deposit), Some(&nozzle))
}

fn write_atomic(dir: &Path, kind: ArtifactKind, bytes: &[u8]) -> Result<WrittenArtifact> {
    let name = kind.file_name();
    let path = dir.join(name);
    let temporary = dir.join(format!(".{name}.tmp"));
    fs::write(&temporary, bytes).with_context(|| format!("writing {}", temporary.display()))?;
    fs::rename(&temporary, &path).with_context(|| format!("renaming to {}", path.display()))?;
    Ok(WrittenArtifact { kind, path })
}

#[cfg(test)]
mod tests {
    use super::{centred_trajectory, with_stabilisation};
    use pattern::gcode::{GcodeMeta, MachineProfile, write_gcode};

    /// An 8 cm line printed at 5 cm/s, 5 cm up, starting 3 cm from the simulator's origin, as
    /// a default job's nozzle path is.
    fn line_path() -> Vec<[f64; 6]> {
        (0..=170)
            .map(|i| {
                let t = 4.5 + 0.01 * i as f64;
                [t, 0.031 + 0.05 * 0.01 * i as f64, 1e-4, 0.05, 0.0, 0.0]
            })
            .collect()
    }

    #[test]
    fn the_path_is_centred_on_the_origin() {
        let samples = centred_trajectory(&line_path());
        let xs: Vec<f64> = samples.iter().map(|s| s.x_m).collect();
        let (min, max) = xs
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        assert!((min + max).abs() < 1e-12, "x from {min} to {max}");
        assert!((max - min - 0.085).abs() < 1e-12, "the shape is kept");
        assert!(samples.iter().all(|s| s.y_m.abs() < 1e-12 && s.z_m == 0.05));
        assert_eq!(samples[17].t_s, 4.5 + 0.17);
    }

    fn lead_in() -> trainer::LeadIn {
        trainer::LeadIn {
            laying_speed_m_s: 0.0174,
            lead_in_speed_m_s: 0.0208,
            lag_m: [0.0088, 0.0],
            snapshot_time_s: 4.5,
            straight: true,
            spread_m: 7e-6,
            motion_start_s: 3.0,
            still_nozzle_m: [0.0, 0.0, 0.05],
        }
    }

    #[test]
    fn the_printer_repeats_the_stabilisation_before_the_learned_path() {
        let path = line_path();
        let rows = with_stabilisation(&lead_in(), &path);
        assert_eq!(rows.len(), path.len() + 2);
        // Dispensing in place from t = 0 to the end of the still phase...
        assert_eq!(rows[0], [0.0, 0.0, 0.0, 0.05, 0.0, 0.0]);
        assert_eq!(rows[1], [3.0, 0.0, 0.0, 0.05, 0.0, 0.0]);
        // ...then one straight move to where the learned path starts, then the path itself.
        assert_eq!(&rows[2..], &path[..]);
        // The stabilisation fits the default bed with the 8 cm line after it.
        let profile = MachineProfile::default();
        let meta = GcodeMeta {
            job_id: None,
            settings_json: "{}".into(),
            flow_rate_m3_s: 2.15e-9,
            frame_turn_rad: None,
        };
        let gcode = write_gcode(&centred_trajectory(&rows), &profile, &meta).unwrap();
        assert!(
            gcode.contains("G1 E"),
            "dispensing in place during the still phase:\n{gcode}"
        );
    }

    #[test]
    fn a_lead_in_without_a_recorded_still_position_adds_nothing() {
        let mut old = lead_in();
        old.motion_start_s = 0.0;
        old.still_nozzle_m = [0.0; 3];
        assert_eq!(with_stabilisation(&old, &line_path()), line_path());
    }

    #[test]
    fn a_default_jobs_line_fits_the_default_bed() {
        let profile = MachineProfile::default();
        let meta = GcodeMeta {
            job_id: None,
            settings_json: "{}".into(),
            flow_rate_m3_s: 2.15e-9,
            frame_turn_rad: None,
        };
        // Uncentred, the line would end at 110 + 116 mm, beyond the 220 mm bed.
        let uncentred: Vec<_> = line_path()
            .into_iter()
            .map(pattern::gcode::TrajectorySample::from_row)
            .collect();
        assert!(write_gcode(&uncentred, &profile, &meta).is_err());
        let gcode = write_gcode(&centred_trajectory(&line_path()), &profile, &meta).unwrap();
        assert!(gcode.contains("G1"), "{gcode}");
    }
}
