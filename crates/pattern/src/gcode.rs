//! G-code from a nozzle trajectory (time, x, y, z, φ, θ at the control period) for a gantry
//! printer with a syringe or pneumatic dispenser: header comments, `G21`/`G90`/`M83`, the
//! profile's begin snippet, a travel to the start, dispense on (+ dwell), one `G1` per
//! (merged) segment in mm and mm/min, dispense off, Z raise, `M400`, `M84`.
//!
//! Hand-written (a few hundred lines, as the ecosystem notes recommend): the emitting crates
//! either need macros from other crates or accept malformed words. Tests check the output with
//! the strict `gcode` 0.7 parser.

use serde::{Deserialize, Serialize};
use std::fmt::Write;
use thiserror::Error;

/// One nozzle pose at time `t_s` (the trainer's nozzle rows `[t, x, y, z, φ, θ]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrajectorySample {
    /// Time, s.
    pub t_s: f64,
    /// x, m (trajectory frame; the profile's origin maps it onto the bed).
    pub x_m: f64,
    /// y, m.
    pub y_m: f64,
    /// Height of the nozzle above the plate, m.
    pub z_m: f64,
    /// Azimuth of the nozzle tilt, rad.
    pub phi_rad: f64,
    /// Polar tilt from the vertical, rad.
    pub theta_rad: f64,
}

impl TrajectorySample {
    /// From a trainer nozzle row `[t, x, y, z, φ, θ]`.
    pub fn from_row(r: [f64; 6]) -> Self {
        TrajectorySample {
            t_s: r[0],
            x_m: r[1],
            y_m: r[2],
            z_m: r[3],
            phi_rad: r[4],
            theta_rad: r[5],
        }
    }
}

/// Firmware flavour (decides the dialect of the default snippets and the header line).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Flavour {
    /// Marlin.
    #[default]
    Marlin,
    /// Klipper.
    Klipper,
    /// RepRapFirmware.
    Reprap,
}

/// How material is dispensed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case", deny_unknown_fields)]
pub enum Dispense {
    /// A plunger on the E axis, relative E per segment = Q·Δt / plunger area (mm of plunger
    /// travel); without a plunger diameter E is the volume in mm³ (volumetric firmware).
    EAxis {
        /// Inner diameter of the syringe barrel, m (None: E in mm³).
        plunger_diameter_m: Option<f64>,
    },
    /// A valve switched by G-code snippets (e.g. `M42 P6 S255` / `M42 P6 S0`, Klipper
    /// `SET_PIN PIN=valve VALUE=1`).
    Digital {
        /// Lines that open the valve.
        on: Vec<String>,
        /// Lines that close it.
        off: Vec<String>,
    },
    /// No dispensing commands (the flow is run by hand or by another controller).
    None,
}

/// A printer: flavour, bed, limits, dispensing and snippets. Default: Marlin, 3 axes,
/// 220 × 220 × 100 mm bed, trajectory origin at the bed centre, E-axis syringe of 4.6 mm bore,
/// segments merged within 0.005 mm (half the 0.01 mm the replay test allows, leaving room for
/// the 4-decimal rounding).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MachineProfile {
    /// Firmware flavour.
    pub flavour: Flavour,
    /// Bed x, y, and the largest z, m.
    pub bed_size_m: [f64; 3],
    /// Where the trajectory's (0, 0) lies on the bed, m. Jobs and `ropetrick train` centre the
    /// learned nozzle path's bounding box on (0, 0), so this is where the print's middle goes.
    pub origin_m: [f64; 2],
    /// Highest feed rate in XYZ, mm/min.
    pub max_feed_mm_min: f64,
    /// Lowest feed rate emitted, mm/min (slower segments are refused: they would stall).
    pub min_feed_mm_min: f64,
    /// Feed of the travel to the start and the final raise, mm/min.
    pub travel_feed_mm_min: f64,
    /// Dispensing.
    pub dispense: Dispense,
    /// Dwell after dispense-on, s.
    pub dwell_after_on_s: f64,
    /// Raise after the print, m.
    pub end_raise_m: f64,
    /// Lines after the header and `G21 G90 M83` (homing, priming...).
    pub begin: Vec<String>,
    /// Lines after the final raise, before `M400`/`M84`.
    pub end: Vec<String>,
    /// A 5-axis head: tilt is written as A/B in degrees (no inverse kinematics: XYZ is the
    /// nozzle tip as given). Without it a tilted trajectory is refused.
    pub five_axis: bool,
    /// Consecutive segments are merged while every skipped point lies within this distance of
    /// the merged segment and the speed stays within 5 %, m.
    pub merge_tolerance_m: f64,
}

impl Default for MachineProfile {
    fn default() -> Self {
        MachineProfile {
            flavour: Flavour::Marlin,
            bed_size_m: [0.22, 0.22, 0.10],
            origin_m: [0.11, 0.11],
            max_feed_mm_min: 6000.0,
            min_feed_mm_min: 1.0,
            travel_feed_mm_min: 1200.0,
            dispense: Dispense::EAxis {
                plunger_diameter_m: Some(4.6e-3),
            },
            dwell_after_on_s: 0.5,
            end_raise_m: 0.01,
            begin: vec!["G28 ; home".into()],
            end: Vec::new(),
            five_axis: false,
            merge_tolerance_m: 5e-6,
        }
    }
}

/// Job facts for the header.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct GcodeMeta {
    /// Job id, if any.
    pub job_id: Option<String>,
    /// The job's settings as JSON (written on one line).
    pub settings_json: String,
    /// Volumetric flow rate Q, m³/s.
    pub flow_rate_m3_s: f64,
    /// How far the trajectory was turned from the simulator's frame into the target's as
    /// given, rad (written as a `; frame:` line; `None`: no line).
    #[serde(default)]
    pub frame_turn_rad: Option<f64>,
}

/// Why no G-code was written.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GcodeError {
    /// A profile field is out of range or malformed.
    #[error("machine.{field}: {reason}")]
    InvalidProfile {
        /// The field.
        field: String,
        /// Why.
        reason: String,
    },
    /// The trajectory is unusable at a sample.
    #[error("trajectory[{index}]: {reason}")]
    InvalidTrajectory {
        /// Sample index.
        index: usize,
        /// Why.
        reason: String,
    },
    /// The nozzle tilts but the profile has no rotary axes.
    #[error(
        "trajectory[{index}]: the nozzle is tilted (theta = {theta_rad:.4} rad) but the machine profile is 3-axis; set machine.five_axis or train without vphi/vtheta"
    )]
    TiltNeedsFiveAxis {
        /// First tilted sample.
        index: usize,
        /// Its tilt.
        theta_rad: f64,
    },
    /// A move leaves the bed.
    #[error(
        "trajectory[{index}]: position ({x_mm:.2}, {y_mm:.2}, {z_mm:.2}) mm is outside the bed"
    )]
    OutsideBed {
        /// Sample index.
        index: usize,
        /// Machine x, mm.
        x_mm: f64,
        /// Machine y, mm.
        y_mm: f64,
        /// Machine z, mm.
        z_mm: f64,
    },
    /// A segment needs a feed rate outside the profile's limits.
    #[error(
        "trajectory[{index}]: feed {feed_mm_min:.1} mm/min is outside the machine limits [{min_mm_min}, {max_mm_min}]"
    )]
    FeedOutOfRange {
        /// Segment end sample index.
        index: usize,
        /// Feed needed.
        feed_mm_min: f64,
        /// Lower limit.
        min_mm_min: f64,
        /// Upper limit.
        max_mm_min: f64,
    },
}

fn bad_profile(field: &str, reason: impl Into<String>) -> GcodeError {
    GcodeError::InvalidProfile {
        field: field.into(),
        reason: reason.into(),
    }
}

fn check_snippet(field: &str, lines: &[String]) -> Result<(), GcodeError> {
    for (i, l) in lines.iter().enumerate() {
        if l.chars().any(|c| c.is_control()) || !l.is_ascii() {
            return Err(bad_profile(
                &format!("{field}[{i}]"),
                "must be one printable ASCII line",
            ));
        }
        let upper = l.split(';').next().unwrap_or("").to_ascii_uppercase();
        if upper
            .split_whitespace()
            .any(|w| w == "G20" || w == "G91" || w == "M82")
        {
            return Err(bad_profile(
                &format!("{field}[{i}]"),
                "must not switch to inches, relative XYZ or absolute E (G20/G91/M82)",
            ));
        }
    }
    Ok(())
}

fn positive(field: &str, v: f64) -> Result<(), GcodeError> {
    if v > 0.0 && v.is_finite() {
        Ok(())
    } else {
        Err(bad_profile(
            field,
            format!("must be positive and finite (got {v})"),
        ))
    }
}

impl MachineProfile {
    /// Check every field; errors name the field.
    pub fn validate(&self) -> Result<(), GcodeError> {
        for (i, v) in self.bed_size_m.iter().enumerate() {
            positive(&format!("bed_size_m[{i}]"), *v)?;
        }
        for (i, v) in self.origin_m.iter().enumerate() {
            if !v.is_finite() || *v < 0.0 || *v > self.bed_size_m[i] {
                return Err(bad_profile(
                    &format!("origin_m[{i}]"),
                    "must lie on the bed",
                ));
            }
        }
        positive("max_feed_mm_min", self.max_feed_mm_min)?;
        positive("min_feed_mm_min", self.min_feed_mm_min)?;
        positive("travel_feed_mm_min", self.travel_feed_mm_min)?;
        if self.min_feed_mm_min > self.max_feed_mm_min {
            return Err(bad_profile(
                "min_feed_mm_min",
                "must not exceed max_feed_mm_min",
            ));
        }
        if self.travel_feed_mm_min > self.max_feed_mm_min {
            return Err(bad_profile(
                "travel_feed_mm_min",
                "must not exceed max_feed_mm_min",
            ));
        }
        if !(self.dwell_after_on_s >= 0.0 && self.dwell_after_on_s <= 600.0) {
            return Err(bad_profile("dwell_after_on_s", "must be in [0, 600]"));
        }
        if !(self.end_raise_m >= 0.0 && self.end_raise_m.is_finite()) {
            return Err(bad_profile(
                "end_raise_m",
                "must be non-negative and finite",
            ));
        }
        if !(self.merge_tolerance_m >= 0.0 && self.merge_tolerance_m <= 1e-3) {
            return Err(bad_profile("merge_tolerance_m", "must be in [0, 0.001]"));
        }
        check_snippet("begin", &self.begin)?;
        check_snippet("end", &self.end)?;
        match &self.dispense {
            Dispense::EAxis {
                plunger_diameter_m: Some(d),
            } => positive("dispense.plunger_diameter_m", *d)?,
            Dispense::Digital { on, off } => {
                check_snippet("dispense.on", on)?;
                check_snippet("dispense.off", off)?;
            }
            _ => {}
        }
        Ok(())
    }
}

/// Nozzle tilt as rotary axes, degrees: B about Y then A about X take the vertical nozzle to
/// the direction (sin θ cos φ, sin θ sin φ, cos θ).
pub fn tilt_to_ab_deg(phi_rad: f64, theta_rad: f64) -> (f64, f64) {
    let (dx, dy, dz) = (
        theta_rad.sin() * phi_rad.cos(),
        theta_rad.sin() * phi_rad.sin(),
        theta_rad.cos(),
    );
    let b = dx.atan2(dz);
    let a = -dy.clamp(-1.0, 1.0).asin();
    (a.to_degrees(), b.to_degrees())
}

#[derive(Clone, Copy)]
struct MachinePoint {
    t: f64,
    /// mm
    p: [f64; 3],
    /// A, B in degrees
    ab: (f64, f64),
}

fn dist3(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn point_line_distance(p: [f64; 3], a: [f64; 3], b: [f64; 3]) -> f64 {
    let ab = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let ap = [p[0] - a[0], p[1] - a[1], p[2] - a[2]];
    let l2 = ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2];
    let t = if l2 > 0.0 {
        ((ap[0] * ab[0] + ap[1] * ab[1] + ap[2] * ab[2]) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    dist3(p, [a[0] + t * ab[0], a[1] + t * ab[1], a[2] + t * ab[2]])
}

/// Indices kept after merging: a run from an anchor is extended while every point in between
/// stays within `tol_mm` of the chord, the speed of each piece is within 5 % of the run's mean,
/// and the tilt does not change.
fn merge(points: &[MachinePoint], tol_mm: f64) -> Vec<usize> {
    let mut keep = vec![0];
    let mut anchor = 0;
    let mut end = 1;
    while end < points.len() {
        // try to extend [anchor, end] to end + 1
        let cand = end + 1;
        let ok = cand < points.len() && {
            let a = points[anchor];
            let c = points[cand];
            let dur = c.t - a.t;
            let len: f64 = (anchor..cand)
                .map(|k| dist3(points[k].p, points[k + 1].p))
                .sum();
            let mean_v = if dur > 0.0 { len / dur } else { 0.0 };
            (anchor + 1..cand).all(|k| point_line_distance(points[k].p, a.p, c.p) <= tol_mm)
                && (anchor..cand).all(|k| {
                    let d = points[k + 1].t - points[k].t;
                    let v = dist3(points[k].p, points[k + 1].p) / d;
                    mean_v > 0.0 && (v - mean_v).abs() <= 0.05 * mean_v
                })
                && (anchor..=cand).all(|k| points[k].ab == a.ab)
        };
        if ok {
            end = cand;
        } else {
            keep.push(end);
            anchor = end;
            end = anchor + 1;
        }
    }
    keep
}

fn fmt_mm(v: f64) -> String {
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.to_string() }
}

/// G-code for `traj` on `profile`. The trajectory frame's (0, 0) goes to `profile.origin_m`;
/// z is the nozzle height above the bed.
pub fn write_gcode(
    traj: &[TrajectorySample],
    profile: &MachineProfile,
    meta: &GcodeMeta,
) -> Result<String, GcodeError> {
    profile.validate()?;
    if traj.len() < 2 {
        return Err(GcodeError::InvalidTrajectory {
            index: traj.len(),
            reason: "needs at least 2 samples".into(),
        });
    }
    if !(meta.flow_rate_m3_s >= 0.0 && meta.flow_rate_m3_s.is_finite()) {
        return Err(bad_profile(
            "flow_rate_m3_s",
            "must be non-negative and finite",
        ));
    }
    let tilt_tol = 1e-9;
    let mut pts = Vec::with_capacity(traj.len());
    for (i, s) in traj.iter().enumerate() {
        let vals = [s.t_s, s.x_m, s.y_m, s.z_m, s.phi_rad, s.theta_rad];
        if vals.iter().any(|v| !v.is_finite()) {
            return Err(GcodeError::InvalidTrajectory {
                index: i,
                reason: "non-finite value".into(),
            });
        }
        if i > 0 && s.t_s <= traj[i - 1].t_s {
            return Err(GcodeError::InvalidTrajectory {
                index: i,
                reason: "time must increase".into(),
            });
        }
        if s.theta_rad.abs() > tilt_tol && !profile.five_axis {
            return Err(GcodeError::TiltNeedsFiveAxis {
                index: i,
                theta_rad: s.theta_rad,
            });
        }
        let p = [
            (s.x_m + profile.origin_m[0]) * 1e3,
            (s.y_m + profile.origin_m[1]) * 1e3,
            s.z_m * 1e3,
        ];
        let bed = profile.bed_size_m.map(|v| v * 1e3);
        if p[0] < 0.0 || p[0] > bed[0] || p[1] < 0.0 || p[1] > bed[1] || p[2] < 0.0 || p[2] > bed[2]
        {
            return Err(GcodeError::OutsideBed {
                index: i,
                x_mm: p[0],
                y_mm: p[1],
                z_mm: p[2],
            });
        }
        let ab = if profile.five_axis {
            tilt_to_ab_deg(s.phi_rad, s.theta_rad)
        } else {
            (0.0, 0.0)
        };
        pts.push(MachinePoint { t: s.t_s, p, ab });
    }
    let raise_z = (pts.last().expect("len >= 2").p[2] + profile.end_raise_m * 1e3)
        .min(profile.bed_size_m[2] * 1e3);

    // E per second.
    let q_mm3_s = meta.flow_rate_m3_s * 1e9;
    let e_per_s = match &profile.dispense {
        Dispense::EAxis {
            plunger_diameter_m: Some(d),
        } => {
            let area_mm2 = std::f64::consts::PI * (d * 1e3 / 2.0).powi(2);
            Some(q_mm3_s / area_mm2)
        }
        Dispense::EAxis {
            plunger_diameter_m: None,
        } => Some(q_mm3_s),
        _ => None,
    };

    let keep = merge(&pts, profile.merge_tolerance_m * 1e3);
    let path_len_mm: f64 = pts.windows(2).map(|w| dist3(w[0].p, w[1].p)).sum();
    let duration = pts.last().expect("len >= 2").t - pts[0].t;
    let bbox = pts.iter().fold(
        [
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ],
        |b, m| {
            [
                b[0].min(m.p[0]),
                b[1].max(m.p[0]),
                b[2].min(m.p[1]),
                b[3].max(m.p[1]),
                b[4].min(m.p[2]),
                b[5].max(m.p[2].max(raise_z)),
            ]
        },
    );
    let settings: String = match serde_json::from_str::<serde_json::Value>(&meta.settings_json) {
        Ok(v) => v.to_string(),
        Err(_) => serde_json::Value::String(meta.settings_json.clone()).to_string(),
    };
    let start = pts[0];
    let travel_time = {
        let lift = raise_z.max(start.p[2]);
        (dist3([start.p[0], start.p[1], lift], start.p) + (lift - start.p[2]).abs() + 50.0)
            / profile.travel_feed_mm_min
            * 60.0
    };
    let est_time = duration + profile.dwell_after_on_s + travel_time;
    let flavour = match profile.flavour {
        Flavour::Marlin => "marlin",
        Flavour::Klipper => "klipper",
        Flavour::Reprap => "reprap",
    };
    let e_desc = match &profile.dispense {
        Dispense::EAxis {
            plunger_diameter_m: Some(_),
        } => "E=mm of plunger travel, relative (M83)",
        Dispense::EAxis {
            plunger_diameter_m: None,
        } => "E=mm3 of material, relative (M83)",
        Dispense::Digital { .. } => "dispensing by digital on/off snippets",
        Dispense::None => "no dispensing commands",
    };

    let mut g = String::with_capacity(64 * keep.len() + 1024);
    let _ = writeln!(
        g,
        "; generated by ropetrick-pattern {}",
        env!("CARGO_PKG_VERSION")
    );
    let _ = writeln!(
        g,
        "; job: {}",
        meta.job_id
            .as_deref()
            .unwrap_or("none")
            .replace(['\n', '\r'], " ")
    );
    let _ = writeln!(g, "; units: mm, mm/min; {e_desc}");
    let _ = writeln!(
        g,
        "; flavour: {flavour}; axes: {}",
        if profile.five_axis { "XYZAB" } else { "XYZ" }
    );
    let _ = writeln!(
        g,
        "; bbox_mm: MINX={:.3} MAXX={:.3} MINY={:.3} MAXY={:.3} MINZ={:.3} MAXZ={:.3}",
        bbox[0], bbox[1], bbox[2], bbox[3], bbox[4], bbox[5]
    );
    let _ = writeln!(g, "; estimated_time_s: {est_time:.2}");
    let _ = writeln!(g, "; path_length_mm: {path_len_mm:.3}");
    let _ = writeln!(g, "; flow_rate_m3_s: {:e}", meta.flow_rate_m3_s);
    if let Some(turn) = meta.frame_turn_rad {
        let _ = writeln!(
            g,
            "; frame: the target's as given (the simulator's turned by {:.3} deg)",
            turn.to_degrees()
        );
    }
    let _ = writeln!(g, "; settings: {}", settings.replace(['\n', '\r'], " "));
    g.push_str("G21 ; millimetres\nG90 ; absolute XYZ\nM83 ; relative E\n");
    for l in &profile.begin {
        let _ = writeln!(g, "{l}");
    }
    // Travel to the start from above, then down.
    let lift = raise_z.max(start.p[2]);
    let ab_words = |ab: (f64, f64)| {
        if profile.five_axis {
            format!(" A{} B{}", fmt_mm(ab.0), fmt_mm(ab.1))
        } else {
            String::new()
        }
    };
    let _ = writeln!(
        g,
        "G0 Z{} F{}",
        fmt_mm(lift),
        fmt_mm(profile.travel_feed_mm_min)
    );
    let _ = writeln!(
        g,
        "G0 X{} Y{}{} F{}",
        fmt_mm(start.p[0]),
        fmt_mm(start.p[1]),
        ab_words(start.ab),
        fmt_mm(profile.travel_feed_mm_min)
    );
    let _ = writeln!(
        g,
        "G0 Z{} F{}",
        fmt_mm(start.p[2]),
        fmt_mm(profile.travel_feed_mm_min)
    );
    // Dispense on.
    if let Dispense::Digital { on, .. } = &profile.dispense {
        g.push_str("M400 ; finish moves before switching the valve\n");
        for l in on {
            let _ = writeln!(g, "{l}");
        }
    }
    if profile.dwell_after_on_s > 0.0 {
        if let Some(e) = e_per_s {
            // prime: dispense at the flow rate for the dwell, nozzle still
            let e_amt = e * profile.dwell_after_on_s;
            let f = e_amt / profile.dwell_after_on_s * 60.0;
            if e_amt > 0.0 {
                let _ = writeln!(g, "G1 E{e_amt:.6} F{} ; prime for the dwell", fmt_mm(f));
            } else {
                let _ = writeln!(g, "G4 P{:.0}", profile.dwell_after_on_s * 1e3);
            }
        } else {
            let _ = writeln!(
                g,
                "G4 P{:.0} ; dwell after dispense on",
                profile.dwell_after_on_s * 1e3
            );
        }
    }
    // The path.
    // Dispensing with the nozzle held where it is, for `dt` seconds: the thread keeps flowing.
    let dispense_in_place = |g: &mut String, dt: f64| match e_per_s {
        Some(e) if e > 0.0 => {
            let _ = writeln!(g, "G1 E{:.6} F{}", e * dt, fmt_mm(e * 60.0));
        }
        _ => {
            let _ = writeln!(g, "G4 P{:.0}", dt * 1e3);
        }
    };
    for w in keep.windows(2) {
        let (a, b) = (pts[w[0]], pts[w[1]]);
        let dt = b.t - a.t;
        let len = dist3(a.p, b.p);
        if len < 1e-6 {
            dispense_in_place(&mut g, dt);
            continue;
        }
        let mut feed = len / dt * 60.0;
        if feed > profile.max_feed_mm_min * (1.0 + 1e-9) {
            return Err(GcodeError::FeedOutOfRange {
                index: w[1],
                feed_mm_min: feed,
                min_mm_min: profile.min_feed_mm_min,
                max_mm_min: profile.max_feed_mm_min,
            });
        }
        // A nozzle creeping slower than the machine's slowest feed (a policy that nearly holds
        // still) is written as a dwell followed by the move at the slowest feed: the same path
        // and the same total time, so the deposited volume stays right.
        let mut move_dt = dt;
        if feed < profile.min_feed_mm_min {
            feed = profile.min_feed_mm_min;
            move_dt = len / feed * 60.0;
            dispense_in_place(&mut g, dt - move_dt);
        }
        let e_word = match e_per_s {
            Some(e) => format!(" E{:.6}", e * move_dt),
            None => String::new(),
        };
        let _ = writeln!(
            g,
            "G1 X{} Y{} Z{}{}{} F{}",
            fmt_mm(b.p[0]),
            fmt_mm(b.p[1]),
            fmt_mm(b.p[2]),
            ab_words(b.ab),
            e_word,
            fmt_mm(feed)
        );
    }
    // End.
    if let Dispense::Digital { off, .. } = &profile.dispense {
        g.push_str("M400 ; finish moves before switching the valve\n");
        for l in off {
            let _ = writeln!(g, "{l}");
        }
    }
    let _ = writeln!(
        g,
        "G0 Z{} F{} ; raise",
        fmt_mm(raise_z),
        fmt_mm(profile.travel_feed_mm_min)
    );
    for l in &profile.end {
        let _ = writeln!(g, "{l}");
    }
    g.push_str("M400 ; wait for moves to finish\nM84 ; motors off\n");
    Ok(g)
}

/// Default dispense-on/off snippets for a digital valve on `flavour` (pin or output name as
/// given).
pub fn default_valve_snippets(flavour: Flavour, pin: &str) -> Dispense {
    match flavour {
        Flavour::Klipper => Dispense::Digital {
            on: vec![format!("SET_PIN PIN={pin} VALUE=1")],
            off: vec![format!("SET_PIN PIN={pin} VALUE=0")],
        },
        Flavour::Marlin | Flavour::Reprap => Dispense::Digital {
            on: vec![format!("M42 P{pin} S255")],
            off: vec![format!("M42 P{pin} S0")],
        },
    }
}
