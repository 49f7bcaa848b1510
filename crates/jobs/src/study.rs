//! Studies: one base job spec and one varied field (the seed paper's Fig. 3: the same target
//! from several heights). This module owns what needs no database: the request as submitted,
//! the child specs it stands for (the base with the field set to each value, each normalised and
//! range-checked on its own), and the summary of a child's `result.json` that a study page and
//! `ropetrick study` aggregate (the delivered controller's metrics, its deposit thinned, the
//! aligned curvatures). The queue stores studies in `queue::studies`.

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use crate::spec::{JobSpec, SpecError};

/// Most values one study may list (each is a job in the queue).
pub const MAX_STUDY_VALUES: usize = 24;
/// Fewest values: a study compares.
pub const MIN_STUDY_VALUES: usize = 2;
/// Longest study name, in characters.
pub const MAX_STUDY_NAME_CHARS: usize = 200;
/// Most points of a child's target in its summary.
pub const SUMMARY_POINTS: usize = 600;
/// Most points of a child's deposit in its summary: a coiled deposit needs several points per
/// coil (1500 over the 40 cm of a cursive word at 10 cm is 0.27 mm apart, against a 2 mm coil).
pub const SUMMARY_DEPOSIT_POINTS: usize = 1500;
/// Summary coordinates are rounded to this (m): far below a thread's width, and it keeps the
/// answer short.
const SUMMARY_RESOLUTION_M: f64 = 1e-7;

/// A study as submitted: `{"name": ..., "spec": {job spec}, "vary": {"nozzle.height_m": [...]}}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct StudyRequest {
    /// A label for people (optional, at most 200 characters).
    #[serde(default)]
    pub name: Option<String>,
    /// The base job spec (section 4 of the contracts), target included.
    #[cfg_attr(feature = "openapi", schema(value_type = JobSpec))]
    pub spec: Value,
    /// Exactly one field of the normalised spec, as a dotted path, with the values it takes:
    /// one child job per value, in this order.
    #[cfg_attr(feature = "openapi", schema(value_type = Object, example = json!({"nozzle.height_m": [0.02, 0.04, 0.07, 0.1]})))]
    pub vary: Map<String, Value>,
}

/// A checked study: the normalised base and one child spec per value.
#[derive(Debug, Clone, PartialEq)]
pub struct StudyPlan {
    /// The label, trimmed; `None` when absent or blank.
    pub name: Option<String>,
    /// The varied field (dotted path in the normalised spec).
    pub field: String,
    /// Its values, in order.
    pub values: Vec<Value>,
    /// The base spec, normalised.
    pub base: JobSpec,
    /// One normalised spec per value.
    pub children: Vec<JobSpec>,
}

impl StudyRequest {
    /// Checks the request and builds its child specs. A refusal names the field as it appears
    /// in the request: `name`, `spec.…` for the base, `vary` for the choice of field, and
    /// `vary.FIELD[i]` for a value that makes an invalid spec (the reason says which field of
    /// the child refused it).
    pub fn plan(&self) -> Result<StudyPlan, SpecError> {
        let name = match &self.name {
            Some(n) if n.chars().count() > MAX_STUDY_NAME_CHARS => {
                return Err(SpecError::new(
                    "name",
                    format!("is longer than {MAX_STUDY_NAME_CHARS} characters"),
                ));
            }
            Some(n) if !n.trim().is_empty() => Some(n.trim().to_string()),
            _ => None,
        };
        if !self.spec.is_object() {
            return Err(SpecError::new("spec", "must be a job spec (a JSON object)"));
        }
        let base = JobSpec::from_value(self.spec.clone())
            .and_then(JobSpec::normalised)
            .map_err(|e| prefixed("spec", e))?;
        let (field, values) = match self.vary.iter().collect::<Vec<_>>().as_slice() {
            [(field, values)] => ((*field).clone(), *values),
            [] => {
                return Err(SpecError::new(
                    "vary",
                    "names no field: give one field with its values, e.g. {\"nozzle.height_m\": [0.02, 0.05]}",
                ));
            }
            more => {
                return Err(SpecError::new(
                    "vary",
                    format!("names {} fields; a study varies exactly one", more.len()),
                ));
            }
        };
        let values = values
            .as_array()
            .ok_or_else(|| SpecError::new(format!("vary.{field}"), "must be an array of values"))?;
        let children = child_specs(&self.spec, &base, &field, values)?;
        Ok(StudyPlan {
            name,
            field,
            values: values.clone(),
            base,
            children,
        })
    }
}

fn prefixed(prefix: &str, e: SpecError) -> SpecError {
    SpecError::new(format!("{prefix}.{}", e.field), e.reason)
}

/// The children of a study: the raw base spec with `field` set to each value, each parsed and
/// normalised on its own. The field must be a leaf of the normalised base (so it is one the
/// spec knows, even where the base leaves it to a default), and neither the target nor the
/// spec version.
pub fn child_specs(
    raw_base: &Value,
    normalised_base: &JobSpec,
    field: &str,
    values: &[Value],
) -> Result<Vec<JobSpec>, SpecError> {
    let path: Vec<&str> = field.split('.').collect();
    if path.iter().any(|p| p.is_empty()) {
        return Err(SpecError::new(
            "vary",
            format!("{field:?} is not a dotted field path such as nozzle.height_m"),
        ));
    }
    if matches!(path[0], "target" | "spec_version") {
        return Err(SpecError::new(
            "vary",
            format!(
                "{field} cannot be varied: a study prints one target with one spec version; vary a set-up field such as nozzle.height_m"
            ),
        ));
    }
    let normalised =
        serde_json::to_value(normalised_base).map_err(|e| SpecError::new("spec", e.to_string()))?;
    let mut node = &normalised;
    for (depth, key) in path.iter().enumerate() {
        node = node.get(key).ok_or_else(|| {
            SpecError::new(
                "vary",
                format!(
                    "{field} is not a field of the job spec ({} has no {key:?}; the spec's fields are in the contracts, section 4)",
                    if depth == 0 { "the spec".to_string() } else { path[..depth].join(".") }
                ),
            )
        })?;
    }
    if node.is_object() {
        return Err(SpecError::new(
            "vary",
            format!("{field} is a group of fields; vary one of its fields"),
        ));
    }
    if values.len() < MIN_STUDY_VALUES || values.len() > MAX_STUDY_VALUES {
        return Err(SpecError::new(
            format!("vary.{field}"),
            format!(
                "lists {} values; a study takes {MIN_STUDY_VALUES} to {MAX_STUDY_VALUES}",
                values.len()
            ),
        ));
    }
    let mut children: Vec<JobSpec> = Vec::with_capacity(values.len());
    for (i, value) in values.iter().enumerate() {
        let at = format!("vary.{field}[{i}]");
        if let Some(j) = values[..i].iter().position(|v| v == value) {
            return Err(SpecError::new(at, format!("repeats value [{j}] ({value})")));
        }
        let mut raw = raw_base.clone();
        set_path(&mut raw, &path, value.clone());
        let child = JobSpec::from_value(raw)
            .and_then(JobSpec::normalised)
            .map_err(|e| {
                SpecError::new(
                    at.clone(),
                    format!("with {field} = {value}, {}: {}", e.field, e.reason),
                )
            })?;
        children.push(child);
    }
    Ok(children)
}

/// Sets `path` in `root`, creating objects on the way (and replacing a `null` by one).
fn set_path(root: &mut Value, path: &[&str], value: Value) {
    let mut node = root;
    for key in &path[..path.len() - 1] {
        if !node.is_object() {
            *node = Value::Object(Map::new());
        }
        node = node
            .as_object_mut()
            .map(|o| o.entry(key.to_string()).or_insert(Value::Null))
            .expect("made an object above");
    }
    if !node.is_object() {
        *node = Value::Object(Map::new());
    }
    if let Some(o) = node.as_object_mut() {
        o.insert(path[path.len() - 1].to_string(), value);
    }
}

/// The curvatures of a child's delivered print along arc length (the seed paper's Fig. 3D/E),
/// from its metrics' elastic alignment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct CurvatureProfile {
    /// Sample positions along the target, m.
    pub arc_length_m: Vec<f64>,
    /// The target's curvature κ0, 1/m.
    pub target_per_m: Vec<Option<f64>>,
    /// The print's curvature κ as laid, 1/m.
    pub printed_per_m: Vec<Option<f64>>,
    /// The print's curvature after the elastic alignment, κ ∘ γ, 1/m.
    pub aligned_per_m: Vec<Option<f64>>,
}

/// One controller's score in a child's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ControllerScore {
    /// The rollout's `name`.
    pub name: String,
    /// Its composite score, m; `null` = +∞.
    pub composite_score_m: Option<f64>,
}

/// What a study shows of one finished child: its delivered controller's numbers and drawings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ChildResult {
    /// The delivered controller's `name`.
    pub delivered: String,
    /// Its composite score, m (`null` = +∞).
    pub composite_score_m: Option<f64>,
    /// Its mean deviation from the target, m.
    pub mean_deviation_m: Option<f64>,
    /// Its Hausdorff distance to the target, m.
    pub hausdorff_m: Option<f64>,
    /// Its curvature error ε (m^(1/2)).
    pub curvature_error: Option<f64>,
    /// Its dimensionless printing speed v* = (S_P / t_p) / √(g h).
    pub v_star: Option<f64>,
    /// Its printing time, s.
    pub print_time_s: Option<f64>,
    /// Its printed length, m.
    pub printed_length_m: Option<f64>,
    /// The nozzle height of the job, m.
    pub height_m: Option<f64>,
    /// Every controller of the result with its composite score.
    pub controllers: Vec<ControllerScore>,
    /// The target as used, at most 600 points, m (frame: `frame`).
    pub target_m: Vec<[f64; 2]>,
    /// Which target segments are bridges (pen up between strokes), one per segment of the full
    /// target; `null` when the result has none. Thinned with the points: segment i joins
    /// `target_m[i]` and `target_m[i+1]`.
    pub target_bridge: Vec<bool>,
    /// The delivered deposit, at most 1500 points, m (frame: `frame`).
    pub deposit_m: Vec<[f64; 2]>,
    /// The delivered print's curvatures along arc length; `null` when they were not computed.
    pub curvature: Option<CurvatureProfile>,
    /// Mean composite score of the delivered path replayed with 5 % velocity noise, m.
    pub noisy_composite_score_mean_m: Option<f64>,
    /// The frame of `target_m` and `deposit_m`: `"target"`, the target's own (as the user gave
    /// it, normalised: the word reads as written), or `"simulator"` (the result's, where the
    /// target leaves along +x; used when the target's own points were not given or do not match).
    pub frame: String,
}

/// Why a `result.json` could not be summarised.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("result.json: {0}")]
pub struct ResultShapeError(pub String);

impl ChildResult {
    /// The summary of one `result.json` (section 5 of the contracts), `height_m` being the
    /// job's nozzle height. With `own_target`, the target's points in its own frame (as `pattern`
    /// loads the spec's target), the drawings are moved back into that frame by the rigid motion
    /// that placed it in the simulator (a result holds the placed copy, vertex for vertex).
    pub fn from_result(
        result: &Value,
        height_m: Option<f64>,
        own_target: Option<&[[f64; 2]]>,
    ) -> Result<Self, ResultShapeError> {
        let delivered = result
            .pointer("/delivered/controller")
            .and_then(Value::as_str)
            .ok_or_else(|| ResultShapeError("no delivered.controller".into()))?
            .to_string();
        let rollouts: Vec<&Value> = std::iter::once(result.get("policy"))
            .flatten()
            .chain(
                result
                    .get("baselines")
                    .and_then(Value::as_array)
                    .into_iter()
                    .flatten(),
            )
            .collect();
        let name_of = |r: &Value| r.get("name").and_then(Value::as_str).map(str::to_string);
        let rollout = rollouts
            .iter()
            .find(|r| name_of(r).as_deref() == Some(delivered.as_str()))
            .ok_or_else(|| ResultShapeError(format!("no rollout named {delivered:?}")))?;
        let metrics = rollout
            .get("metrics")
            .ok_or_else(|| ResultShapeError(format!("rollout {delivered:?} has no metrics")))?;
        let number = |v: &Value, key: &str| v.get(key).and_then(Value::as_f64);
        let controllers = rollouts
            .iter()
            .filter_map(|r| {
                Some(ControllerScore {
                    name: name_of(r)?,
                    composite_score_m: r.pointer("/metrics/composite_score_m")?.as_f64(),
                })
            })
            .collect();
        let mut target: Vec<[f64; 2]> = points(result.pointer("/target/points_m"));
        let bridge: Vec<bool> = result
            .pointer("/target/bridge")
            .and_then(Value::as_array)
            .map(|b| b.iter().map(|x| x.as_bool().unwrap_or(false)).collect())
            .unwrap_or_default();
        let mut deposit: Vec<[f64; 2]> = points(rollout.get("deposited"));
        let motion = own_target.and_then(|own| RigidMotion::between(&target, own));
        let frame = match &motion {
            Some(m) => {
                for p in target.iter_mut().chain(deposit.iter_mut()) {
                    *p = m.apply(*p);
                }
                "target"
            }
            None => "simulator",
        };
        let (target_m, target_bridge) = thin_with_bridges(&target, &bridge, SUMMARY_POINTS);
        let target_m = rounded(target_m);
        let curvature = metrics.get("srvf").and_then(|s| {
            let floats = |key: &str| -> Option<Vec<Option<f64>>> {
                Some(s.get(key)?.as_array()?.iter().map(Value::as_f64).collect())
            };
            Some(CurvatureProfile {
                arc_length_m: floats("arc_length_m")?.into_iter().flatten().collect(),
                target_per_m: floats("target_curvature_per_m")?,
                printed_per_m: floats("printed_curvature_per_m")?,
                aligned_per_m: floats("aligned_curvature_per_m")?,
            })
        });
        Ok(ChildResult {
            delivered,
            composite_score_m: number(metrics, "composite_score_m"),
            mean_deviation_m: number(metrics, "mean_deviation_m"),
            hausdorff_m: number(metrics, "hausdorff_m"),
            curvature_error: number(metrics, "curvature_error"),
            v_star: number(metrics, "v_star"),
            print_time_s: number(rollout, "print_time_s").or(number(metrics, "print_time_s")),
            printed_length_m: number(metrics, "printed_length_m"),
            height_m,
            controllers,
            target_m,
            target_bridge,
            deposit_m: rounded(thin(&deposit, SUMMARY_DEPOSIT_POINTS)),
            curvature,
            noisy_composite_score_mean_m: result
                .pointer("/noise_robustness/composite_score_m/mean")
                .and_then(Value::as_f64),
            frame: frame.to_string(),
        })
    }
}

/// A rotation and translation of the plane: x ↦ R(θ)(x − from) + to.
#[derive(Debug, Clone, Copy)]
struct RigidMotion {
    cos: f64,
    sin: f64,
    from: [f64; 2],
    to: [f64; 2],
}

/// Farther than this (RMS, m) from a rigid copy, two point lists are not one placed curve.
const RIGID_COPY_TOLERANCE_M: f64 = 1e-7;

impl RigidMotion {
    /// The least-squares rigid motion taking `a[i]` to `b[i]` (2-D Procrustes), when the two
    /// lists are the same curve moved rigidly; `None` otherwise.
    fn between(a: &[[f64; 2]], b: &[[f64; 2]]) -> Option<Self> {
        if a.len() != b.len() || a.len() < 2 {
            return None;
        }
        let n = a.len() as f64;
        let centroid = |ps: &[[f64; 2]]| {
            let s = ps
                .iter()
                .fold([0.0, 0.0], |s, p| [s[0] + p[0], s[1] + p[1]]);
            [s[0] / n, s[1] / n]
        };
        let (ca, cb) = (centroid(a), centroid(b));
        let (mut dot, mut cross) = (0.0, 0.0);
        for (p, q) in a.iter().zip(b) {
            let (px, py) = (p[0] - ca[0], p[1] - ca[1]);
            let (qx, qy) = (q[0] - cb[0], q[1] - cb[1]);
            dot += px * qx + py * qy;
            cross += px * qy - py * qx;
        }
        let theta = cross.atan2(dot);
        let motion = Self {
            cos: theta.cos(),
            sin: theta.sin(),
            from: ca,
            to: cb,
        };
        let rms = (a
            .iter()
            .zip(b)
            .map(|(p, q)| {
                let m = motion.apply(*p);
                (m[0] - q[0]).powi(2) + (m[1] - q[1]).powi(2)
            })
            .sum::<f64>()
            / n)
            .sqrt();
        (rms <= RIGID_COPY_TOLERANCE_M).then_some(motion)
    }

    fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        let (x, y) = (p[0] - self.from[0], p[1] - self.from[1]);
        [
            self.cos * x - self.sin * y + self.to[0],
            self.sin * x + self.cos * y + self.to[1],
        ]
    }
}

/// `[[x, y, ...], ...]` as planar points (extra columns, e.g. time and radius, dropped).
fn points(v: Option<&Value>) -> Vec<[f64; 2]> {
    v.and_then(Value::as_array)
        .map(|rows| {
            rows.iter()
                .filter_map(|p| {
                    let p = p.as_array()?;
                    Some([p.first()?.as_f64()?, p.get(1)?.as_f64()?])
                })
                .collect()
        })
        .unwrap_or_default()
}

fn rounded(points: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    let r = |v: f64| (v / SUMMARY_RESOLUTION_M).round() * SUMMARY_RESOLUTION_M;
    points.into_iter().map(|p| [r(p[0]), r(p[1])]).collect()
}

/// Every k-th point, the last always kept, so at most about `max` remain.
fn thin(points: &[[f64; 2]], max: usize) -> Vec<[f64; 2]> {
    thin_indices(points.len(), max)
        .into_iter()
        .map(|i| points[i])
        .collect()
}

fn thin_indices(n: usize, max: usize) -> Vec<usize> {
    if n <= max || max < 2 {
        return (0..n).collect();
    }
    let stride = n.div_ceil(max - 1);
    let mut idx: Vec<usize> = (0..n).step_by(stride).collect();
    if idx.last() != Some(&(n - 1)) {
        idx.push(n - 1);
    }
    idx
}

/// Thins a target and its per-segment bridge flags together: a kept segment is a bridge when
/// any original segment it spans is one, so a pen-up never disappears.
fn thin_with_bridges(
    points: &[[f64; 2]],
    bridge: &[bool],
    max: usize,
) -> (Vec<[f64; 2]>, Vec<bool>) {
    let idx = thin_indices(points.len(), max);
    let kept = idx.iter().map(|&i| points[i]).collect();
    let flags = if bridge.is_empty() {
        Vec::new()
    } else {
        idx.windows(2)
            .map(|w| bridge.get(w[0]..w[1]).is_some_and(|s| s.iter().any(|&b| b)))
            .collect()
    };
    (kept, flags)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn request(vary: Value) -> StudyRequest {
        StudyRequest {
            name: Some(" heights ".into()),
            spec: json!({"target": {"preset": "line"}, "training": {"episodes": 3}}),
            vary: vary.as_object().cloned().unwrap(),
        }
    }

    #[test]
    fn each_child_is_the_base_with_the_field_set() {
        let plan = request(json!({"nozzle.height_m": [0.02, 0.04, 0.07]}))
            .plan()
            .unwrap();
        assert_eq!(plan.name.as_deref(), Some("heights"));
        let heights: Vec<f64> = plan.children.iter().map(|c| c.nozzle.height_m).collect();
        assert_eq!(heights, vec![0.02, 0.04, 0.07]);
        for child in &plan.children {
            assert_eq!(child.training.episodes, 3);
            let mut same = child.clone();
            same.nozzle.height_m = plan.base.nozzle.height_m;
            assert_eq!(same, plan.base, "only the varied field differs");
        }
    }

    #[test]
    fn a_field_left_to_its_default_can_be_varied() {
        // The base spec says nothing of the fluid: its normalised form has the field.
        let plan = request(json!({"fluid.viscosity_pa_s": [50.0, 200.0]}))
            .plan()
            .unwrap();
        assert_eq!(plan.children[1].fluid.viscosity_pa_s, Some(200.0));
        // Varying the configuration changes the fluid defaults each child resolves.
        // 1.2 cm: below one gravitational-viscous length of both fluids (1.4 cm for the seed's).
        let mut by_configuration = request(json!({"configuration": ["ribe-2006", "seed-5pas"]}));
        by_configuration.spec =
            json!({"target": {"preset": "line"}, "nozzle": {"height_m": 0.012}});
        let plan = by_configuration.plan().unwrap();
        assert_eq!(plan.children[0].fluid.viscosity_pa_s, Some(97.0));
        assert_eq!(plan.children[1].fluid.viscosity_pa_s, Some(5.0));
    }

    #[test]
    fn refusals_name_the_field() {
        let cases = [
            (json!({}), "vary"),
            (json!({"nozzle.heigth_m": [0.02, 0.03]}), "vary"),
            (json!({"nozzle": [0.02, 0.03]}), "vary"),
            (json!({"target.preset": ["line", "circle"]}), "vary"),
            (
                json!({"nozzle.height_m": [0.02], "nozzle.max_speed_m_s": [0.01]}),
                "vary",
            ),
            (json!({"nozzle.height_m": 0.02}), "vary.nozzle.height_m"),
            (json!({"nozzle.height_m": [0.02]}), "vary.nozzle.height_m"),
            (
                json!({"nozzle.height_m": [0.02, 0.5]}),
                "vary.nozzle.height_m[1]",
            ),
            (
                json!({"nozzle.height_m": [0.02, 0.03, 0.02]}),
                "vary.nozzle.height_m[2]",
            ),
            (
                json!({"training.network": ["mlp", "gru"]}),
                "vary.training.network[1]",
            ),
        ];
        for (vary, field) in cases {
            let err = request(vary.clone()).plan().unwrap_err();
            assert_eq!(err.field, field, "{vary}: {err}");
        }
        let mut bad_base = request(json!({"nozzle.height_m": [0.02, 0.03]}));
        bad_base.spec = json!({"target": {"preset": "line"}, "nozzle": {"max_speed_m_s": -1.0}});
        assert_eq!(
            bad_base.plan().unwrap_err().field,
            "spec.nozzle.max_speed_m_s"
        );
        let out_of_range = request(json!({"nozzle.height_m": [0.02, 0.5]}))
            .plan()
            .unwrap_err();
        assert!(
            out_of_range.reason.contains("nozzle.height_m"),
            "{out_of_range}"
        );
    }

    #[test]
    fn a_result_is_summarised_by_its_delivered_rollout() {
        let metrics = |c: f64| {
            json!({"composite_score_m": c, "mean_deviation_m": c / 3.0, "hausdorff_m": c / 2.0,
                   "curvature_error": 0.3, "v_star": 0.02, "printed_length_m": 0.05,
                   "srvf": {"arc_length_m": [0.0, 0.05], "target_curvature_per_m": [1.0, 2.0],
                            "printed_curvature_per_m": [1.5, null], "aligned_curvature_per_m": [1.1, 2.1]}})
        };
        let deposit: Vec<Value> = (0..1000)
            .map(|i| json!([i as f64 * 1e-4, 0.0, 0.0, 1e-4]))
            .collect();
        let result = json!({
            "policy": {"name": "policy", "metrics": metrics(0.004), "print_time_s": 9.0, "deposited": []},
            "baselines": [{"name": "follow-tangent", "metrics": metrics(0.002), "print_time_s": 8.0,
                           "deposited": deposit}],
            "delivered": {"controller": "follow-tangent", "composite_score_m": 0.002},
            "target": {"points_m": [[0.0, 0.0], [0.05, 0.0]], "bridge": [false]},
            "noise_robustness": {"composite_score_m": {"mean": 0.003}}
        });
        let s = ChildResult::from_result(&result, Some(0.04), None).unwrap();
        assert_eq!(s.frame, "simulator");
        assert_eq!(s.delivered, "follow-tangent");
        assert_eq!(s.composite_score_m, Some(0.002));
        assert_eq!(s.print_time_s, Some(8.0));
        assert_eq!(s.controllers.len(), 2);
        assert!(s.deposit_m.len() <= SUMMARY_DEPOSIT_POINTS);
        let last = s.deposit_m.last().unwrap();
        assert!(
            (last[0] - 999.0 * 1e-4).abs() < 1e-7 && last[1] == 0.0,
            "{last:?}"
        );
        assert_eq!(s.target_bridge, vec![false]);
        let k = s.curvature.unwrap();
        assert_eq!(k.printed_per_m, vec![Some(1.5), None]);
        assert_eq!(s.noisy_composite_score_mean_m, Some(0.003));
        assert!(ChildResult::from_result(&json!({}), None, None).is_err());
    }

    #[test]
    fn drawings_move_back_into_the_targets_own_frame() {
        // The target as given leaves upwards from (0, 0); the result holds it placed at
        // (0.01, 0) leaving along +x, and a deposit 1 mm to its left.
        let own: Vec<[f64; 2]> = vec![[0.0, 0.0], [0.0, 0.02], [0.01, 0.03]];
        let placed: Vec<[f64; 2]> = own.iter().map(|p| [0.01 + p[1], -p[0]]).collect();
        let deposit: Vec<Value> = placed
            .iter()
            .map(|p| json!([p[0], p[1] + 1e-3, 0.0, 1e-4]))
            .collect();
        let result = json!({
            "policy": {"name": "policy", "metrics": {}, "deposited": deposit},
            "delivered": {"controller": "policy"},
            "target": {"points_m": placed, "bridge": [false, false]}
        });
        let s = ChildResult::from_result(&result, None, Some(&own)).unwrap();
        assert_eq!(s.frame, "target");
        for (got, want) in s.target_m.iter().zip(&own) {
            assert!(
                (got[0] - want[0]).abs() < 1e-7 && (got[1] - want[1]).abs() < 1e-7,
                "{got:?}"
            );
        }
        // 1 mm to the left of the placed start (+y there) is 1 mm to the left of the upward start.
        assert!((s.deposit_m[0][0] + 1e-3).abs() < 1e-7 && s.deposit_m[0][1].abs() < 1e-7);
        // Points that are not a rigid copy keep the simulator frame.
        let other: Vec<[f64; 2]> = vec![[0.0, 0.0], [0.0, 0.03], [0.01, 0.03]];
        let s = ChildResult::from_result(&result, None, Some(&other)).unwrap();
        assert_eq!(s.frame, "simulator");
    }

    #[test]
    fn thinning_keeps_every_pen_up() {
        let pts: Vec<[f64; 2]> = (0..1000).map(|i| [i as f64, 0.0]).collect();
        let mut bridge = vec![false; 999];
        bridge[501] = true;
        let (kept, flags) = thin_with_bridges(&pts, &bridge, 100);
        assert!(kept.len() <= 101);
        assert_eq!(flags.len(), kept.len() - 1);
        assert_eq!(flags.iter().filter(|&&b| b).count(), 1);
        assert_eq!(kept.last(), Some(&[999.0, 0.0]));
    }
}
