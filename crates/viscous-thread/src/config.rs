//! The `ropetrick simulate` contract (architecture.md "Contracts"): the CONFIG document
//! ([`SimConfig`]), the RESULT document ([`SimResult`]) and [`run`], which turns one into the
//! other. No file IO here: the CLI reads and writes the JSON.
//!
//! ```
//! let cfg: viscous_thread::config::SimConfig =
//!     serde_json::from_str(r#"{"nozzle": {"height_m": 0.02}, "duration_s": 0.05}"#).unwrap();
//! let result = viscous_thread::config::run(&cfg, &mut |_| {}).unwrap();
//! assert!(!result.deposited.is_empty());
//! ```

use serde::{Deserialize, Serialize};

use crate::{
    DepositedPoint, NozzlePose, NozzleVelocity, Numerics, SimError, SimParams, Simulation,
};

/// Which named parameter set supplies the defaults of `fluid` and `nozzle`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Configuration {
    /// Ribe, Habibi & Bonn 2006 reference oil and nozzle (the default).
    #[default]
    #[serde(rename = "ribe-2006")]
    Ribe2006,
    /// The seed paper's 5 Pa·s fluid, a0 = 0.5 mm, Q = 1e-8 m³/s.
    #[serde(rename = "seed-5pas")]
    Seed5Pas,
}

impl Configuration {
    /// The parameter set.
    pub fn params(self) -> SimParams {
        match self {
            Configuration::Ribe2006 => SimParams::ribe_2006(),
            Configuration::Seed5Pas => SimParams::seed_5pas(),
        }
    }
}

/// CONFIG `fluid`; every field defaults to the chosen `configuration`'s value.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FluidConfig {
    /// Dynamic viscosity in Pa·s. Default 97 (ribe-2006) or 5 (seed-5pas). Higher: slower,
    /// wider coils.
    pub viscosity_pa_s: Option<f64>,
    /// Density in kg/m³. Default 970. Sets weight and inertia.
    pub density_kg_m3: Option<f64>,
    /// Surface tension in N/m. Default 0.0215. Acts only when `surface_tension` is true.
    pub surface_tension_n_m: Option<f64>,
}

/// CONFIG `nozzle`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NozzleConfig {
    /// Nozzle radius in m. Default 0.34e-3 (ribe-2006) or 0.5e-3 (seed-5pas).
    pub radius_m: Option<f64>,
    /// Flow rate in m³/s. Default 2.15e-9 (ribe-2006) or 1e-8 (seed-5pas). Sets the
    /// extrusion speed Q/(πa0²).
    pub flow_rate_m3_s: Option<f64>,
    /// Initial height of the nozzle exit above the plate in m. Default 0.05. Higher: faster,
    /// larger coils.
    pub height_m: f64,
}

impl Default for NozzleConfig {
    fn default() -> Self {
        Self {
            radius_m: None,
            flow_rate_m3_s: None,
            height_m: 0.05,
        }
    }
}

/// CONFIG `motion`: either `constant_velocity`, or `control_period_s` with `velocities`.
/// Default: a still nozzle. Velocities are [vx, vy, vz] in m/s and [vφ, vθ] in rad/s.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MotionConfig {
    /// One velocity held for the whole run.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub constant_velocity: Option<[f64; 5]>,
    /// Period in s for which each entry of `velocities` is held.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub control_period_s: Option<f64>,
    /// Velocity schedule; entry k holds during [k·T, (k+1)·T). After the last entry the
    /// nozzle stands still.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub velocities: Option<Vec<[f64; 5]>>,
}

fn default_true() -> bool {
    true
}

/// The CONFIG document of `ropetrick simulate`. Only `duration_s` is required.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// Named parameter set supplying the fluid and nozzle defaults. Default "ribe-2006".
    #[serde(default)]
    pub configuration: Configuration,
    /// Fluid properties (defaults from `configuration`).
    #[serde(default)]
    pub fluid: FluidConfig,
    /// Nozzle size, flow rate and initial height.
    #[serde(default)]
    pub nozzle: NozzleConfig,
    /// Nozzle motion. Default: still.
    #[serde(default)]
    pub motion: MotionConfig,
    /// Plate (belt) velocity [vx, vy] in m/s. Default [0, 0].
    #[serde(default)]
    pub substrate_velocity_m_s: [f64; 2],
    /// Whether surface tension acts. Default true.
    #[serde(default = "default_true")]
    pub surface_tension: bool,
    /// Simulated duration in s (required), in (0, 3600].
    pub duration_s: f64,
    /// Numerical settings (see [`Numerics`]; every field has a default).
    #[serde(default)]
    pub numerics: Numerics,
}

impl SimConfig {
    /// The simulator parameters this configuration describes (validated).
    pub fn params(&self) -> Result<SimParams, SimError> {
        let mut p = self.configuration.params();
        if let Some(v) = self.fluid.viscosity_pa_s {
            p.fluid.viscosity_pa_s = v;
        }
        if let Some(v) = self.fluid.density_kg_m3 {
            p.fluid.density_kg_m3 = v;
        }
        if let Some(v) = self.fluid.surface_tension_n_m {
            p.fluid.surface_tension_n_m = v;
        }
        if let Some(v) = self.nozzle.radius_m {
            p.nozzle.radius_m = v;
        }
        if let Some(v) = self.nozzle.flow_rate_m3_s {
            p.nozzle.flow_rate_m3_s = v;
        }
        p.substrate_velocity_m_s = self.substrate_velocity_m_s;
        p.surface_tension = self.surface_tension;
        p.numerics = self.numerics;
        p.validate()?;
        Ok(p)
    }

    /// Check every field (the error names it).
    pub fn validate(&self) -> Result<(), SimError> {
        let p = self.params()?;
        let h = self.nozzle.height_m;
        if !(h.is_finite() && h > 4.0 * p.nozzle.radius_m && h <= 1.0) {
            return Err(SimError::invalid(
                "nozzle.height_m",
                format!(
                    "must be in (4·radius_m, 1] m = ({}, 1], got {h}",
                    4.0 * p.nozzle.radius_m
                ),
            ));
        }
        let d = self.duration_s;
        if !(d.is_finite() && d > 0.0 && d <= 3600.0) {
            return Err(SimError::invalid(
                "duration_s",
                format!("must be in (0, 3600] s, got {d}"),
            ));
        }
        let m = &self.motion;
        match (&m.constant_velocity, m.control_period_s, &m.velocities) {
            (Some(v), None, None) => check_velocity("motion.constant_velocity", v)?,
            (None, Some(period), Some(list)) => {
                if !(period.is_finite() && (1e-4..=3600.0).contains(&period)) {
                    return Err(SimError::invalid(
                        "motion.control_period_s",
                        format!("must be in [1e-4, 3600] s, got {period}"),
                    ));
                }
                if list.len() > 10_000_000 {
                    return Err(SimError::invalid(
                        "motion.velocities",
                        "more than 1e7 entries",
                    ));
                }
                for (k, v) in list.iter().enumerate() {
                    check_velocity(&format!("motion.velocities[{k}]"), v)?;
                }
            }
            (None, None, None) => {}
            (Some(_), _, _) => {
                return Err(SimError::invalid(
                    "motion",
                    "give either constant_velocity or control_period_s with velocities, not both",
                ));
            }
            (None, None, Some(_)) => {
                return Err(SimError::invalid(
                    "motion.control_period_s",
                    "required with velocities",
                ));
            }
            (None, Some(_), None) => {
                return Err(SimError::invalid(
                    "motion.velocities",
                    "required with control_period_s",
                ));
            }
        }
        Ok(())
    }

    /// Nozzle velocity at time t (piecewise constant).
    fn velocity_at(&self, t: f64) -> NozzleVelocity {
        let m = &self.motion;
        if let Some(v) = m.constant_velocity {
            return v;
        }
        if let (Some(period), Some(list)) = (m.control_period_s, &m.velocities) {
            let k = (t / period + 1e-9).floor();
            if k >= 0.0 && (k as usize) < list.len() {
                return list[k as usize];
            }
        }
        [0.0; 5]
    }

    /// End of the constant-velocity piece containing t.
    fn piece_end(&self, t: f64) -> f64 {
        if let Some(period) = self.motion.control_period_s {
            ((t / period + 1e-9).floor() + 1.0) * period
        } else {
            f64::INFINITY
        }
    }
}

fn check_velocity(field: &str, v: &[f64; 5]) -> Result<(), SimError> {
    for (i, x) in v.iter().enumerate() {
        let limit = if i < 3 { 1.0 } else { 100.0 };
        if !(x.is_finite() && x.abs() <= limit) {
            let unit = if i < 3 { "m/s" } else { "rad/s" };
            return Err(SimError::invalid(
                &format!("{field}[{i}]"),
                format!("must be finite with |v| <= {limit} {unit}, got {x}"),
            ));
        }
    }
    Ok(())
}

/// RESULT `stats`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ResultStats {
    /// Simulated time in s.
    pub sim_time_s: f64,
    /// Wall-clock time of the run in s.
    pub wall_time_s: f64,
    /// Accepted time steps.
    pub steps: u64,
    /// Mean number of vertices in the solve.
    pub mean_active_nodes: f64,
    /// Simulated seconds per wall-clock second.
    pub real_time_factor: f64,
    /// Relative volume balance error |thread + deposited − emitted| / emitted.
    pub volume_error_rel: f64,
}

/// The RESULT document of `ropetrick simulate`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimResult {
    /// The deposited curve in deposition order (plate frame).
    pub deposited: Vec<DepositedPoint>,
    /// [t_s, x_m, y_m, radius_m] every 0.01 s: where the thread touches the plate.
    pub contact: Vec<[f64; 4]>,
    /// [t_s, x_m, y_m, z_m, phi_rad, theta_rad] every 0.01 s.
    pub nozzle: Vec<[f64; 6]>,
    /// Counters.
    pub stats: ResultStats,
}

/// Sampling interval of `contact` and `nozzle`, s.
pub const SAMPLE_PERIOD_S: f64 = 0.01;

/// Run a CONFIG to its RESULT. `progress` receives the fraction done (0..=1) after every
/// sample.
pub fn run(config: &SimConfig, progress: &mut dyn FnMut(f64)) -> Result<SimResult, SimError> {
    config.validate()?;
    let params = config.params()?;
    let started = std::time::Instant::now();
    let mut sim = Simulation::new(params, NozzlePose::at_height(config.nozzle.height_m))?;
    let mut contact = Vec::new();
    let mut nozzle = Vec::new();
    let sample = |sim: &Simulation, contact: &mut Vec<[f64; 4]>, nozzle: &mut Vec<[f64; 6]>| {
        let t = sim.time_s();
        if let Some(c) = sim.contact() {
            contact.push([t, c.x_m, c.y_m, c.radius_m]);
        }
        let p = sim.nozzle();
        nozzle.push([t, p.x_m, p.y_m, p.z_m, p.phi_rad, p.theta_rad]);
    };
    sample(&sim, &mut contact, &mut nozzle);
    let total = config.duration_s;
    let mut k: u64 = 0;
    while sim.time_s() < total - 1e-12 {
        k += 1;
        let next_sample = (k as f64 * SAMPLE_PERIOD_S).min(total);
        // Hold each control value exactly over its period.
        while sim.time_s() < next_sample - 1e-12 {
            let t = sim.time_s();
            let until = config.piece_end(t).min(next_sample);
            sim.advance(config.velocity_at(t), until - t)?;
        }
        sample(&sim, &mut contact, &mut nozzle);
        progress((sim.time_s() / total).min(1.0));
    }
    let wall = started.elapsed().as_secs_f64();
    let st = sim.stats();
    Ok(SimResult {
        deposited: sim.deposited(),
        contact,
        nozzle,
        stats: ResultStats {
            sim_time_s: sim.time_s(),
            wall_time_s: wall,
            steps: st.steps,
            mean_active_nodes: st.mean_active_nodes,
            real_time_factor: if wall > 0.0 {
                sim.time_s() / wall
            } else {
                f64::INFINITY
            },
            volume_error_rel: st.volume_error_rel,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(json: &str) -> Result<SimConfig, serde_json::Error> {
        serde_json::from_str(json)
    }

    #[test]
    fn defaults_fill_everything_but_duration() {
        let cfg = parse(r#"{"duration_s": 1.0}"#).unwrap();
        assert_eq!(cfg.configuration, Configuration::Ribe2006);
        assert!(cfg.surface_tension);
        assert_eq!(cfg.nozzle.height_m, 0.05);
        assert_eq!(cfg.params().unwrap(), SimParams::ribe_2006());
        assert!(
            parse(r#"{}"#)
                .unwrap_err()
                .to_string()
                .contains("duration_s")
        );
    }

    #[test]
    fn unknown_fields_are_refused_with_their_name() {
        let err = parse(r#"{"duration_s": 1.0, "nozzle": {"hieght_m": 0.02}}"#).unwrap_err();
        assert!(err.to_string().contains("hieght_m"), "{err}");
        let err = parse(r#"{"duration_s": 1.0, "numerics": {"dt": 0.001}}"#).unwrap_err();
        assert!(err.to_string().contains("dt"), "{err}");
        let err = parse(r#"{"duration_s": 1.0, "configuration": "honey"}"#).unwrap_err();
        assert!(err.to_string().contains("honey"), "{err}");
    }

    #[test]
    fn out_of_range_values_name_the_field() {
        let field_of = |json: &str| match parse(json).unwrap().validate() {
            Err(SimError::InvalidParameter { field, .. }) => field,
            other => panic!("expected InvalidParameter, got {other:?}"),
        };
        assert_eq!(field_of(r#"{"duration_s": -1}"#), "duration_s");
        assert_eq!(
            field_of(r#"{"duration_s": 1, "fluid": {"viscosity_pa_s": 0}}"#),
            "fluid.viscosity_pa_s"
        );
        assert_eq!(
            field_of(r#"{"duration_s": 1, "nozzle": {"height_m": 0.0001}}"#),
            "nozzle.height_m"
        );
        assert_eq!(
            field_of(
                r#"{"duration_s": 1, "motion": {"control_period_s": 0.01, "velocities": [[0,0,0,0,0],[9,0,0,0,0]]}}"#
            ),
            "motion.velocities[1][0]"
        );
        assert_eq!(
            field_of(r#"{"duration_s": 1, "numerics": {"dt_s": -0.1}}"#),
            "numerics.dt_s"
        );
        assert_eq!(
            field_of(r#"{"duration_s": 1, "motion": {"velocities": [[0,0,0,0,0]]}}"#),
            "motion.control_period_s"
        );
    }

    #[test]
    fn seed_configuration_and_overrides() {
        let cfg = parse(r#"{"duration_s": 1, "configuration": "seed-5pas", "fluid": {"viscosity_pa_s": 7.5}, "surface_tension": false}"#)
            .unwrap();
        let p = cfg.params().unwrap();
        assert_eq!(p.fluid.viscosity_pa_s, 7.5);
        assert_eq!(p.nozzle.radius_m, 0.5e-3);
        assert!(!p.surface_tension);
    }

    #[test]
    fn run_samples_contact_and_nozzle_every_hundredth_of_a_second() {
        let cfg = parse(
            r#"{"duration_s": 0.1, "nozzle": {"height_m": 0.02},
                "motion": {"control_period_s": 0.03, "velocities": [[0.01,0,0,0,0],[0,0.01,0,0,0]]}}"#,
        )
        .unwrap();
        let mut fractions = Vec::new();
        let r = run(&cfg, &mut |f| fractions.push(f)).unwrap();
        assert_eq!(r.nozzle.len(), 11);
        for (k, row) in r.nozzle.iter().enumerate() {
            assert!((row[0] - 0.01 * k as f64).abs() < 1e-9, "{row:?}");
        }
        // x moved 0.01 m/s for 0.03 s, then y for 0.03 s, then still.
        let last = r.nozzle.last().unwrap();
        assert!(
            (last[1] - 3e-4).abs() < 1e-12 && (last[2] - 3e-4).abs() < 1e-12,
            "{last:?}"
        );
        assert!(!r.contact.is_empty() && !r.deposited.is_empty());
        assert!((fractions.last().unwrap() - 1.0).abs() < 1e-12);
        assert!(r.stats.volume_error_rel < 1e-9);
        assert!((r.stats.sim_time_s - 0.1).abs() < 1e-12);
        let json = serde_json::to_value(&r).unwrap();
        for key in ["deposited", "contact", "nozzle", "stats"] {
            assert!(json.get(key).is_some(), "{key}");
        }
        let d0 = &json["deposited"][0];
        for key in ["x_m", "y_m", "t_s", "radius_m"] {
            assert!(d0.get(key).is_some(), "{key}");
        }
        for key in [
            "sim_time_s",
            "wall_time_s",
            "steps",
            "mean_active_nodes",
            "real_time_factor",
            "volume_error_rel",
        ] {
            assert!(json["stats"].get(key).is_some(), "{key}");
        }
    }
}
