//! The versioned job spec: what a user submits, what the queue stores (normalised) and what the
//! worker reads. Every field but `target` has a default; `normalised()` writes each default out
//! explicitly and checks every range, so a stored spec is complete and valid on its own.
//!
//! This module knows nothing of presets, SVG parsing or the simulator: the target is carried as
//! data and checked for shape only; the server validates it further with the `pattern` crate.

use serde::de::Error as _;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use serde_json::{Map, Value};

/// The spec version this crate writes and reads.
pub const SPEC_VERSION: u32 = 1;

/// Largest number of target points accepted in a spec.
pub const MAX_TARGET_POINTS: usize = 100_000;
/// Largest inline SVG accepted in a spec, in bytes.
pub const MAX_SVG_BYTES: usize = 8 * 1024 * 1024;

/// A spec field that is missing, malformed or out of range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct SpecError {
    /// Dotted path of the offending field, e.g. `nozzle.height_m` or `target.points_m[3]`.
    pub field: String,
    /// What is wrong with it, in words a user can act on.
    pub reason: String,
}

impl SpecError {
    /// An error for `field` with `reason`.
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            reason: reason.into(),
        }
    }
}

/// A training job as submitted and stored (`spec_version` 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct JobSpec {
    /// Always 1 for this format.
    #[serde(default = "default_spec_version")]
    pub spec_version: u32,
    /// The curve to print.
    #[cfg_attr(feature = "openapi", schema(schema_with = crate::openapi::target_schema))]
    pub target: TargetSpec,
    /// How the target is scaled before training.
    #[serde(default)]
    pub fit: FitSpec,
    /// Named parameter set that supplies the fluid and nozzle defaults.
    #[serde(default)]
    pub configuration: Configuration,
    /// Fluid properties; unset fields come from `configuration`.
    #[serde(default)]
    pub fluid: FluidSpec,
    /// Nozzle geometry, flow and motion bounds.
    #[serde(default)]
    pub nozzle: NozzleSpec,
    /// Learner settings.
    #[serde(default)]
    pub training: TrainingSpec,
    /// G-code machine profile, passed as is to `pattern::gcode` (`{}` = its defaults).
    #[serde(default)]
    #[cfg_attr(feature = "openapi", schema(value_type = Object))]
    pub machine: Map<String, Value>,
}

fn default_spec_version() -> u32 {
    SPEC_VERSION
}

/// The target curve as a spec carries it; the key present picks the kind.
#[derive(Debug, Clone, PartialEq)]
pub enum TargetSpec {
    /// `{"preset": name, ...options}`: a built-in curve with its options.
    Preset {
        /// Preset name, e.g. `line`.
        preset: String,
        /// The preset's options (every key but `preset`).
        options: Map<String, Value>,
    },
    /// `{"points_m": [[x, y], ...]}`: a polyline in metres.
    Points {
        /// The vertices, in metres.
        points_m: Vec<[f64; 2]>,
    },
    /// `{"svg": "<svg ...>"}`: an SVG document, read in its physical units.
    Svg {
        /// The SVG text.
        svg: String,
    },
    /// `{"csv": "x_m,y_m\n..."}`: CSV text with header `x_m,y_m` or `x_mm,y_mm`.
    Csv {
        /// The CSV text.
        csv: String,
    },
}

impl TargetSpec {
    /// The kind of target: `preset`, `points_m` or `svg`.
    pub fn kind(&self) -> &'static str {
        match self {
            TargetSpec::Preset { .. } => "preset",
            TargetSpec::Points { .. } => "points_m",
            TargetSpec::Svg { .. } => "svg",
            TargetSpec::Csv { .. } => "csv",
        }
    }

    /// Shape checks that need no knowledge of presets or SVG (the server checks those).
    pub fn validate(&self) -> Result<(), SpecError> {
        match self {
            TargetSpec::Preset { preset, .. } => {
                if preset.trim().is_empty() {
                    return Err(SpecError::new("target.preset", "must not be empty"));
                }
            }
            TargetSpec::Points { points_m } => {
                if points_m.len() < 2 {
                    return Err(SpecError::new(
                        "target.points_m",
                        format!("needs at least 2 points, got {}", points_m.len()),
                    ));
                }
                if points_m.len() > MAX_TARGET_POINTS {
                    return Err(SpecError::new(
                        "target.points_m",
                        format!(
                            "has {} points, more than the limit of {MAX_TARGET_POINTS}",
                            points_m.len()
                        ),
                    ));
                }
                if let Some(i) = points_m
                    .iter()
                    .position(|p| !(p[0].is_finite() && p[1].is_finite()))
                {
                    return Err(SpecError::new(
                        format!("target.points_m[{i}]"),
                        "coordinates must be finite numbers",
                    ));
                }
            }
            TargetSpec::Svg { svg: text } | TargetSpec::Csv { csv: text } => {
                let field = format!("target.{}", self.kind());
                if text.trim().is_empty() {
                    return Err(SpecError::new(field, "must not be empty"));
                }
                if text.len() > MAX_SVG_BYTES {
                    return Err(SpecError::new(
                        field,
                        format!(
                            "is {} bytes, more than the limit of {MAX_SVG_BYTES}",
                            text.len()
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}

impl Serialize for TargetSpec {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut map = Map::new();
        match self {
            TargetSpec::Preset { preset, options } => {
                map.insert("preset".into(), Value::String(preset.clone()));
                for (k, v) in options {
                    map.insert(k.clone(), v.clone());
                }
            }
            TargetSpec::Points { points_m } => {
                map.insert(
                    "points_m".into(),
                    serde_json::to_value(points_m).map_err(serde::ser::Error::custom)?,
                );
            }
            TargetSpec::Svg { svg } => {
                map.insert("svg".into(), Value::String(svg.clone()));
            }
            TargetSpec::Csv { csv } => {
                map.insert("csv".into(), Value::String(csv.clone()));
            }
        }
        map.serialize(serializer)
    }
}

impl<'de> Deserialize<'de> for TargetSpec {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let mut map = Map::<String, Value>::deserialize(deserializer)?;
        let kinds: Vec<&str> = ["preset", "points_m", "svg", "csv"]
            .into_iter()
            .filter(|k| map.contains_key(*k))
            .collect();
        if kinds.len() != 1 {
            return Err(D::Error::custom(format!(
                "a target needs exactly one of the keys `preset`, `points_m`, `svg`, `csv`; found {}",
                if kinds.is_empty() {
                    "none".to_string()
                } else {
                    kinds.join(", ")
                }
            )));
        }
        match kinds[0] {
            "preset" => {
                let preset = match map.remove("preset") {
                    Some(Value::String(s)) => s,
                    _ => return Err(D::Error::custom("`preset` must be a string")),
                };
                Ok(TargetSpec::Preset {
                    preset,
                    options: map,
                })
            }
            "points_m" => {
                let value = map.remove("points_m").unwrap_or(Value::Null);
                if let Some(extra) = map.keys().next() {
                    return Err(D::Error::custom(format!(
                        "unknown field `{extra}` next to `points_m`"
                    )));
                }
                let points_m: Vec<[f64; 2]> =
                    serde_path_to_error::deserialize(value).map_err(|e| {
                        D::Error::custom(format!(
                            "points_m{}: {} (expected [[x, y], ...] in metres)",
                            path_suffix(e.path()),
                            e.inner()
                        ))
                    })?;
                Ok(TargetSpec::Points { points_m })
            }
            key => {
                let text = match map.remove(key) {
                    Some(Value::String(s)) => s,
                    _ => return Err(D::Error::custom(format!("`{key}` must be a string"))),
                };
                if let Some(extra) = map.keys().next() {
                    return Err(D::Error::custom(format!(
                        "unknown field `{extra}` next to `{key}`"
                    )));
                }
                Ok(if key == "svg" {
                    TargetSpec::Svg { svg: text }
                } else {
                    TargetSpec::Csv { csv: text }
                })
            }
        }
    }
}

fn path_suffix(path: &serde_path_to_error::Path) -> String {
    let s = path.to_string();
    if s == "." {
        String::new()
    } else {
        // serde_path_to_error writes sequence indices as `[i]` joined by dots: `?[3][1]` style.
        s.split('.').map(|seg| format!("[{seg}]")).collect()
    }
}

/// Scaling of the target before training.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct FitSpec {
    /// Scale the target uniformly to this width; `null` keeps its own size.
    #[serde(default)]
    pub width_m: Option<f64>,
}

/// Named parameter sets (physics.md §4): they pick the fluid and nozzle defaults.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub enum Configuration {
    /// The Ribe 2006 reference silicone oil (η = 97 Pa s, d = 0.68 mm, Q = 2.15e-9 m³/s).
    #[default]
    #[serde(rename = "ribe-2006")]
    Ribe2006,
    /// The seed paper's 5 Pa s fluid (a0 = 0.5 mm, Q = 1e-8 m³/s).
    #[serde(rename = "seed-5pas")]
    Seed5Pas,
}

impl Configuration {
    /// The name as written in a spec.
    pub fn name(self) -> &'static str {
        match self {
            Configuration::Ribe2006 => "ribe-2006",
            Configuration::Seed5Pas => "seed-5pas",
        }
    }

    /// Fluid defaults of this configuration.
    pub fn fluid(self) -> Fluid {
        match self {
            Configuration::Ribe2006 => Fluid {
                viscosity_pa_s: 97.0,
                density_kg_m3: 970.0,
                surface_tension_n_m: 0.0215,
            },
            Configuration::Seed5Pas => Fluid {
                viscosity_pa_s: 5.0,
                density_kg_m3: 970.0,
                surface_tension_n_m: 0.0215,
            },
        }
    }

    /// Nozzle radius and flow rate defaults of this configuration: (radius_m, flow_rate_m3_s).
    pub fn nozzle_source(self) -> (f64, f64) {
        match self {
            Configuration::Ribe2006 => (0.34e-3, 2.15e-9),
            Configuration::Seed5Pas => (0.5e-3, 1.0e-8),
        }
    }
}

/// Concrete fluid properties.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Fluid {
    /// Dynamic viscosity.
    pub viscosity_pa_s: f64,
    /// Density.
    pub density_kg_m3: f64,
    /// Surface tension coefficient.
    pub surface_tension_n_m: f64,
}

/// Fluid properties as submitted; `null` fields take the configuration's value.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct FluidSpec {
    /// Dynamic viscosity (Pa s).
    #[serde(default)]
    pub viscosity_pa_s: Option<f64>,
    /// Density (kg/m³).
    #[serde(default)]
    pub density_kg_m3: Option<f64>,
    /// Surface tension (N/m); 0 turns it off.
    #[serde(default)]
    pub surface_tension_n_m: Option<f64>,
}

/// A controllable degree of freedom of the nozzle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum Dof {
    /// Velocity along x.
    Vx,
    /// Velocity along y.
    Vy,
    /// Velocity along z (height).
    Vz,
    /// Rate of the tilt azimuth φ.
    Vphi,
    /// Rate of the tilt angle θ.
    Vtheta,
}

/// Nozzle geometry, flow and motion bounds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct NozzleSpec {
    /// Nozzle radius (m); `null` = the configuration's.
    #[serde(default)]
    pub radius_m: Option<f64>,
    /// Volumetric flow rate (m³/s); `null` = the configuration's.
    #[serde(default)]
    pub flow_rate_m3_s: Option<f64>,
    /// Starting height above the plate (m).
    #[serde(default = "default_height_m")]
    pub height_m: f64,
    /// Lowest allowed height (m); below it the episode ends.
    #[serde(default = "default_min_height_m")]
    pub min_height_m: f64,
    /// Highest allowed height (m).
    #[serde(default = "default_max_height_m")]
    pub max_height_m: f64,
    /// The controlled degrees of freedom.
    #[serde(default = "default_dof")]
    pub dof: Vec<Dof>,
    /// Bound on each linear velocity component (m/s).
    #[serde(default = "default_max_speed_m_s")]
    pub max_speed_m_s: f64,
    /// Bound on each angular velocity component (rad/s).
    #[serde(default = "default_max_angular_speed_rad_s")]
    pub max_angular_speed_rad_s: f64,
    /// Time between two actions (s).
    #[serde(default = "default_control_period_s")]
    pub control_period_s: f64,
}

fn default_height_m() -> f64 {
    0.05
}
fn default_min_height_m() -> f64 {
    0.01
}
fn default_max_height_m() -> f64 {
    0.125
}
fn default_dof() -> Vec<Dof> {
    vec![Dof::Vx, Dof::Vy]
}
fn default_max_speed_m_s() -> f64 {
    0.05
}
fn default_max_angular_speed_rad_s() -> f64 {
    1.0
}
fn default_control_period_s() -> f64 {
    // The seed paper's actuation period (issue 4).
    0.01
}

impl Default for NozzleSpec {
    fn default() -> Self {
        Self {
            radius_m: None,
            flow_rate_m3_s: None,
            height_m: default_height_m(),
            min_height_m: default_min_height_m(),
            max_height_m: default_max_height_m(),
            dof: default_dof(),
            max_speed_m_s: default_max_speed_m_s(),
            max_angular_speed_rad_s: default_max_angular_speed_rad_s(),
            control_period_s: default_control_period_s(),
        }
    }
}

/// The learning algorithm.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum Algorithm {
    /// V-RACER with Remember-and-Forget Experience Replay (rl.md).
    #[default]
    Vracer,
    /// No network: iterative learning control on follow-tangent, then CMA-ES over smooth
    /// offsets of the nozzle path, on the composite shape score (for one fixed target).
    Refine,
}

/// What V-RACER's action is.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum Action {
    /// A residual on the base controller's reference point (normal-offset rate and progress-rate
    /// correction); zero action = the base exactly.
    #[default]
    Residual,
    /// The nozzle's velocities on the degrees of freedom (the seed paper).
    Absolute,
}

/// The controller a residual policy moves.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "kebab-case")]
pub enum Base {
    /// The refine plan, computed first inside the job.
    #[default]
    Refine,
    /// The follow-tangent controller.
    FollowTangent,
}

/// Where the policy's network starts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum Init {
    /// The pretrained generalist shipped with ropetrick, where its weights fit the job (degrees
    /// of freedom, observation, network, fluid, nozzle, height): its zero-shot path comes first,
    /// then it is fine-tuned on a follow-tangent base; otherwise scratch, and the result says why.
    #[default]
    Pretrained,
    /// Fresh weights (zero mean head: the base exactly).
    Scratch,
}

/// Policy/value network architecture.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum Network {
    /// Feed-forward network.
    #[default]
    Mlp,
    /// Recurrent network (LSTM).
    Lstm,
}

/// What the policy observes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum Observation {
    /// The seed paper's observation.
    #[default]
    Paper,
    /// A richer observation (rl.md).
    Rich,
    /// Target-aware, in the frame of the deposited trace at the contact point (the residual
    /// action's default; not with the absolute action).
    Contact,
}

/// Learner settings; the hyperparameter defaults follow rl.md §2 (smarties VRACER.json) except
/// the replay sizes, which are scaled to jobs of a few hundred episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct TrainingSpec {
    /// Learning algorithm.
    #[serde(default)]
    pub algorithm: Algorithm,
    /// Number of training episodes; 0 = the pretrained writer's zero-shot path only (needs
    /// `init: "pretrained"`).
    #[serde(default = "default_episodes")]
    pub episodes: u32,
    /// Where the policy's network starts.
    #[serde(default)]
    pub init: Init,
    /// Seed of every random stream of the run.
    #[serde(default)]
    pub seed: u64,
    /// Network architecture.
    #[serde(default)]
    pub network: Network,
    /// Observation kind; `null` = `contact` with the residual action, `paper` with the
    /// absolute one.
    #[serde(default)]
    pub observation: Option<Observation>,
    /// V-RACER's action.
    #[serde(default)]
    pub action: Action,
    /// The residual's base controller.
    #[serde(default)]
    pub base: Base,
    /// Share of the lag, in [0, 1], that the base reference (follow-tangent's, and the refine
    /// plan's start) turns with the target's tangent; the rest follows the target ahead as
    /// follow-lagged does. `null` (default): the job prints the bases of 0.25, 0.5 and 0.75 and
    /// takes the best of them where it scores at least 1 % below follow-tangent (1). A policy
    /// fine-tuned from the pretrained writer acts on the base of the writer's best print.
    #[serde(default)]
    pub base_lag_turn: Option<f64>,
    /// Time between two decisions of the policy (s); `null` = 0.05 with the residual action
    /// (the 100 Hz servo runs in between), the control period with the absolute one.
    #[serde(default)]
    pub decision_period_s: Option<f64>,
    /// Gradient steps per decision; `null` = 0.5 for a residual on the refine plan, 1 for a
    /// residual on follow-tangent and for the absolute action.
    #[serde(default)]
    pub update_to_data: Option<f64>,
    /// Act V-RACER's training episodes on a collector thread beside the gradient steps (the
    /// acting policy is one episode behind the learner); default `false`, one thread.
    #[serde(default)]
    pub collector_thread: bool,
    /// Refine's iterative-learning-control iterations (the first is follow-tangent itself).
    #[serde(default = "default_refine_ilc_iterations")]
    pub refine_ilc_iterations: u32,
    /// Refine's CMA-ES generations.
    #[serde(default = "default_refine_generations")]
    pub refine_generations: u32,
    /// Nozzle speed of the "follow the target" baseline (m/s); default 0.005 (the seed's
    /// uncontrolled translation speed); `null` is read as that default.
    #[serde(default = "default_follow_speed_m_s")]
    pub follow_speed_m_s: Option<f64>,
    /// Evaluate the deterministic policy every this many episodes and after the last (0 = only after the last).
    #[serde(default = "default_eval_every")]
    pub eval_every: u32,
    /// Adam learning rate.
    #[serde(default = "default_learning_rate")]
    pub learning_rate: f64,
    /// Minibatch size.
    #[serde(default = "default_batch_size")]
    pub batch_size: u32,
    /// Discount factor per decision; `null` = 0.98 with the residual action, 0.995 with the
    /// absolute one.
    #[serde(default)]
    pub gamma: Option<f64>,
    /// Hidden layer widths.
    #[serde(default = "default_hidden_layers")]
    pub hidden_layers: Vec<u32>,
    /// Replay memory capacity (observations).
    #[serde(default = "default_replay_size")]
    pub replay_size: u32,
    /// Observations collected before learning starts.
    #[serde(default = "default_replay_start_size")]
    pub replay_start_size: u32,
    /// Initial policy standard deviation (pre-tanh, in units of the action bound); `null` =
    /// 0.15 with the residual action, √0.2 with the absolute one.
    #[serde(default)]
    pub initial_std: Option<f64>,
    /// ReF-ER importance-weight cutoff C.
    #[serde(default = "default_ref_er_c")]
    pub ref_er_c: f64,
    /// ReF-ER target fraction of far-policy samples D.
    #[serde(default = "default_ref_er_d")]
    pub ref_er_d: f64,
}

fn default_episodes() -> u32 {
    300
}
fn default_follow_speed_m_s() -> Option<f64> {
    Some(0.005)
}
fn default_eval_every() -> u32 {
    10
}
fn default_learning_rate() -> f64 {
    1e-4
}
fn default_batch_size() -> u32 {
    256
}
fn default_refine_ilc_iterations() -> u32 {
    20
}
fn default_refine_generations() -> u32 {
    40
}
fn default_hidden_layers() -> Vec<u32> {
    vec![128, 128]
}
fn default_replay_size() -> u32 {
    65_536
}
fn default_replay_start_size() -> u32 {
    1_024
}
fn absolute_initial_std() -> f64 {
    0.447_214
}
fn default_ref_er_c() -> f64 {
    4.0
}
fn default_ref_er_d() -> f64 {
    0.1
}

impl Default for TrainingSpec {
    fn default() -> Self {
        Self {
            algorithm: Algorithm::Vracer,
            episodes: default_episodes(),
            init: Init::Pretrained,
            seed: 0,
            network: Network::Mlp,
            observation: None,
            action: Action::Residual,
            base: Base::Refine,
            base_lag_turn: None,
            decision_period_s: None,
            update_to_data: None,
            collector_thread: false,
            refine_ilc_iterations: default_refine_ilc_iterations(),
            refine_generations: default_refine_generations(),
            follow_speed_m_s: default_follow_speed_m_s(),
            eval_every: default_eval_every(),
            learning_rate: default_learning_rate(),
            batch_size: default_batch_size(),
            gamma: None,
            hidden_layers: default_hidden_layers(),
            replay_size: default_replay_size(),
            replay_start_size: default_replay_start_size(),
            initial_std: None,
            ref_er_c: default_ref_er_c(),
            ref_er_d: default_ref_er_d(),
        }
    }
}

/// Checks `lo <= value <= hi` (and finiteness) for a float field.
fn check_range(field: &str, value: f64, lo: f64, hi: f64, unit: &str) -> Result<(), SpecError> {
    if !value.is_finite() {
        return Err(SpecError::new(field, "must be a finite number"));
    }
    if value < lo || value > hi {
        return Err(SpecError::new(
            field,
            format!("{value} {unit} is out of range [{lo}, {hi}] {unit}"),
        ));
    }
    Ok(())
}

/// Checks `0 < value <= hi` for a float field.
fn check_positive(field: &str, value: f64, hi: f64, unit: &str) -> Result<(), SpecError> {
    if !value.is_finite() {
        return Err(SpecError::new(field, "must be a finite number"));
    }
    if value <= 0.0 || value > hi {
        return Err(SpecError::new(
            field,
            format!("{value} {unit} must be > 0 and <= {hi} {unit}"),
        ));
    }
    Ok(())
}

fn check_int(field: &str, value: u64, lo: u64, hi: u64) -> Result<(), SpecError> {
    if value < lo || value > hi {
        return Err(SpecError::new(
            field,
            format!("{value} is out of range [{lo}, {hi}]"),
        ));
    }
    Ok(())
}

impl JobSpec {
    /// A spec for `target` with every other field at its default (not yet normalised).
    pub fn new(target: TargetSpec) -> Self {
        Self {
            spec_version: SPEC_VERSION,
            target,
            fit: FitSpec::default(),
            configuration: Configuration::default(),
            fluid: FluidSpec::default(),
            nozzle: NozzleSpec::default(),
            training: TrainingSpec::default(),
            machine: Map::new(),
        }
    }

    /// Parses a spec from JSON; the error names the field (`nozzle.height_m`, `target`, ...).
    pub fn from_json(json: &str) -> Result<Self, SpecError> {
        let de = &mut serde_json::Deserializer::from_str(json);
        let spec: JobSpec = serde_path_to_error::deserialize(de).map_err(path_error)?;
        Ok(spec)
    }

    /// Parses a spec from a JSON value; the error names the field.
    pub fn from_value(value: Value) -> Result<Self, SpecError> {
        serde_path_to_error::deserialize(value).map_err(path_error)
    }

    /// Fluid properties with the configuration's defaults filled in.
    pub fn resolved_fluid(&self) -> Fluid {
        let d = self.configuration.fluid();
        Fluid {
            viscosity_pa_s: self.fluid.viscosity_pa_s.unwrap_or(d.viscosity_pa_s),
            density_kg_m3: self.fluid.density_kg_m3.unwrap_or(d.density_kg_m3),
            surface_tension_n_m: self
                .fluid
                .surface_tension_n_m
                .unwrap_or(d.surface_tension_n_m),
        }
    }

    /// Nozzle radius (m) with the configuration's default filled in.
    pub fn resolved_radius_m(&self) -> f64 {
        self.nozzle
            .radius_m
            .unwrap_or(self.configuration.nozzle_source().0)
    }

    /// Flow rate (m³/s) with the configuration's default filled in.
    pub fn resolved_flow_rate_m3_s(&self) -> f64 {
        self.nozzle
            .flow_rate_m3_s
            .unwrap_or(self.configuration.nozzle_source().1)
    }

    /// Fills every default explicitly (the configuration's fluid and nozzle values included) and
    /// validates every range. Idempotent.
    pub fn normalised(mut self) -> Result<JobSpec, SpecError> {
        if self.spec_version != SPEC_VERSION {
            return Err(SpecError::new(
                "spec_version",
                format!(
                    "version {} is not supported (this server reads {SPEC_VERSION})",
                    self.spec_version
                ),
            ));
        }
        self.target.validate()?;
        if let Some(w) = self.fit.width_m {
            check_positive("fit.width_m", w, 2.0, "m")?;
        }

        let fluid = self.resolved_fluid();
        check_positive("fluid.viscosity_pa_s", fluid.viscosity_pa_s, 1e6, "Pa s")?;
        check_range(
            "fluid.density_kg_m3",
            fluid.density_kg_m3,
            1.0,
            1e5,
            "kg/m3",
        )?;
        check_range(
            "fluid.surface_tension_n_m",
            fluid.surface_tension_n_m,
            0.0,
            1.0,
            "N/m",
        )?;
        self.fluid = FluidSpec {
            viscosity_pa_s: Some(fluid.viscosity_pa_s),
            density_kg_m3: Some(fluid.density_kg_m3),
            surface_tension_n_m: Some(fluid.surface_tension_n_m),
        };

        let radius_m = self.resolved_radius_m();
        let flow_rate_m3_s = self.resolved_flow_rate_m3_s();
        check_range("nozzle.radius_m", radius_m, 1e-5, 1e-2, "m")?;
        check_positive("nozzle.flow_rate_m3_s", flow_rate_m3_s, 1e-5, "m3/s")?;
        self.nozzle.radius_m = Some(radius_m);
        self.nozzle.flow_rate_m3_s = Some(flow_rate_m3_s);
        let n = &self.nozzle;
        check_range("nozzle.min_height_m", n.min_height_m, 1e-4, 1.0, "m")?;
        check_range("nozzle.max_height_m", n.max_height_m, 1e-4, 1.0, "m")?;
        if n.min_height_m >= n.max_height_m {
            return Err(SpecError::new(
                "nozzle.min_height_m",
                format!(
                    "{} m must be below nozzle.max_height_m ({} m)",
                    n.min_height_m, n.max_height_m
                ),
            ));
        }
        check_range(
            "nozzle.height_m",
            n.height_m,
            n.min_height_m,
            n.max_height_m,
            "m",
        )?;
        // Jobs run the simulator's default numerics, which it refuses above one
        // gravitational-viscous length (ν²/g)^(1/3) of the fluid (viscous_thread's
        // `numerics.inertial_height_lengths`, docs/contracts.md §3): say so now, not after
        // the job is queued.
        let nu_m2_s = fluid.viscosity_pa_s / fluid.density_kg_m3;
        let viscous_gravity_length_m = (nu_m2_s * nu_m2_s / 9.81).cbrt();
        if n.height_m > viscous_gravity_length_m {
            return Err(SpecError::new(
                "nozzle.height_m",
                format!(
                    "{} m is above one gravitational-viscous length (ν²/g)^(1/3) = {:.4} m of this fluid: there the simulator's default numerics are not converged and it refuses to run; lower the nozzle (or raise the viscosity)",
                    n.height_m, viscous_gravity_length_m
                ),
            ));
        }
        if n.dof.is_empty() {
            return Err(SpecError::new(
                "nozzle.dof",
                "needs at least one of vx, vy, vz, vphi, vtheta",
            ));
        }
        let mut dof = n.dof.clone();
        dof.sort();
        if dof.windows(2).any(|w| w[0] == w[1]) {
            return Err(SpecError::new(
                "nozzle.dof",
                "lists a degree of freedom twice",
            ));
        }
        check_positive("nozzle.max_speed_m_s", n.max_speed_m_s, 1.0, "m/s")?;
        check_positive(
            "nozzle.max_angular_speed_rad_s",
            n.max_angular_speed_rad_s,
            100.0,
            "rad/s",
        )?;
        check_range(
            "nozzle.control_period_s",
            n.control_period_s,
            1e-3,
            10.0,
            "s",
        )?;
        self.nozzle.dof = dof;

        if self.training.follow_speed_m_s.is_none() {
            self.training.follow_speed_m_s = default_follow_speed_m_s();
        }
        let t = &self.training;
        check_int("training.episodes", t.episodes.into(), 0, 100_000)?;
        if t.episodes == 0 && t.init != Init::Pretrained {
            return Err(SpecError::new(
                "training.episodes",
                "0 means the pretrained writer's zero-shot path only: it needs `training.init: \"pretrained\"`",
            ));
        }
        if let Some(v) = t.follow_speed_m_s {
            check_positive("training.follow_speed_m_s", v, 1.0, "m/s")?;
        }
        check_int("training.eval_every", t.eval_every.into(), 0, 100_000)?;
        if !(t.learning_rate.is_finite() && t.learning_rate > 0.0 && t.learning_rate < 1.0) {
            return Err(SpecError::new(
                "training.learning_rate",
                format!("{} must be in (0, 1)", t.learning_rate),
            ));
        }
        check_int("training.batch_size", t.batch_size.into(), 1, 65_536)?;
        if t.hidden_layers.is_empty() || t.hidden_layers.len() > 8 {
            return Err(SpecError::new(
                "training.hidden_layers",
                "needs 1 to 8 layer widths",
            ));
        }
        if let Some(i) = t.hidden_layers.iter().position(|&w| w == 0 || w > 4096) {
            return Err(SpecError::new(
                format!("training.hidden_layers[{i}]"),
                "a layer width must be in [1, 4096]",
            ));
        }
        check_int("training.replay_size", t.replay_size.into(), 1, 16_777_216)?;
        // Learning starts once a minibatch can be drawn: at least batch_size samples.
        check_int(
            "training.replay_start_size",
            t.replay_start_size.into(),
            t.batch_size.into(),
            t.replay_size.into(),
        )?;
        let residual = t.action == Action::Residual;
        let observation = t.observation.unwrap_or(if residual {
            Observation::Contact
        } else {
            Observation::Paper
        });
        if !residual && observation == Observation::Contact {
            return Err(SpecError::new(
                "training.observation",
                "`contact` needs `training.action: \"residual\"` (it reads the base's reference)",
            ));
        }
        let control_period_s = self.nozzle.control_period_s;
        let decision_period_s = t.decision_period_s.unwrap_or(if residual {
            (0.05f64).max(control_period_s)
        } else {
            control_period_s
        });
        let ratio = decision_period_s / control_period_s;
        if !(decision_period_s.is_finite()
            && ratio >= 1.0 - 1e-9
            && (ratio - ratio.round()).abs() < 1e-6
            && ratio.round() <= 1000.0)
        {
            return Err(SpecError::new(
                "training.decision_period_s",
                format!(
                    "{decision_period_s} s must be 1 to 1000 whole control periods ({control_period_s} s)"
                ),
            ));
        }
        if !residual && ratio.round() != 1.0 {
            return Err(SpecError::new(
                "training.decision_period_s",
                "the absolute action decides every control period",
            ));
        }
        // Measured (BENCHMARKS.md "Update-to-data and the collector thread"): on the refine plan
        // more gradient steps bought at most 7 %; alone on follow-tangent, 1 step a decision beat
        // 0.5 on 4 of 5 tasks for 1.5x the CPU.
        let update_to_data = t.update_to_data.unwrap_or(match (residual, t.base) {
            (true, Base::Refine) => 0.5,
            _ => 1.0,
        });
        check_positive("training.update_to_data", update_to_data, 64.0, "")?;
        let gamma = t.gamma.unwrap_or(if residual { 0.98 } else { 0.995 });
        if !(gamma.is_finite() && gamma > 0.0 && gamma <= 1.0) {
            return Err(SpecError::new(
                "training.gamma",
                format!("{gamma} must be in (0, 1]"),
            ));
        }
        let initial_std = t.initial_std.unwrap_or(if residual {
            0.15
        } else {
            absolute_initial_std()
        });
        check_positive("training.initial_std", initial_std, 10.0, "")?;
        check_int(
            "training.refine_ilc_iterations",
            t.refine_ilc_iterations.into(),
            1,
            1000,
        )?;
        check_int(
            "training.refine_generations",
            t.refine_generations.into(),
            0,
            10_000,
        )?;
        check_range("training.ref_er_c", t.ref_er_c, 0.0, 1e3, "")?;
        check_range("training.ref_er_d", t.ref_er_d, 0.0, 1.0, "")?;
        if let Some(share) = t.base_lag_turn {
            check_range("training.base_lag_turn", share, 0.0, 1.0, "")?;
        }
        let t = &mut self.training;
        t.observation = Some(observation);
        t.decision_period_s = Some(decision_period_s);
        t.update_to_data = Some(update_to_data);
        t.gamma = Some(gamma);
        t.initial_std = Some(initial_std);
        Ok(self)
    }
}

/// Turns a serde error with its path into a SpecError naming the field.
fn path_error<E: std::fmt::Display>(e: serde_path_to_error::Error<E>) -> SpecError {
    let path = e.path().to_string();
    let inner = e.inner().to_string();
    // serde_path_to_error already ends the path with an unknown field's name; a missing
    // required field is reported at the level that lacks it.
    let field = match inner.strip_prefix("missing field `") {
        Some(rest) => {
            let name = rest.split('`').next().unwrap_or("");
            if path == "." {
                name.to_string()
            } else {
                format!("{path}.{name}")
            }
        }
        None if path == "." || path == "?" => "(body)".to_string(),
        None => path,
    };
    SpecError::new(field, inner)
}
