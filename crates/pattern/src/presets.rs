//! Built-in targets. Each preset takes options (sizes in metres) with documented defaults and
//! yields strokes in metres; [`crate::load_target`] then normalises them like any other target.
//!
//! | preset | shape | options (defaults) |
//! |---|---|---|
//! | `line` | straight line along +x | `length_m` 0.08 |
//! | `sine` | the paper's decaying wave y = A·exp(−x/L)·sin(2πx/λ), 0 ≤ x ≤ length | `length_m` 0.08, `amplitude_m` 0.01, `wavelength_m` 0.02, `decay_length_m` 0.04 |
//! | `cursive` | a word in Hershey Script Simplex, joined into one stroke | `text` "Cambridge", `width_m` 0.10 |
//! | `peano` | Peano curve of order n through the 3ⁿ × 3ⁿ cell centres of a square (so it spans size·(1 − 3⁻ⁿ)) | `order` 2 (1..=5), `size_m` 0.05 |
//! | `spiral` | Archimedean spiral from the inner to the outer radius | `turns` 3, `inner_radius_m` 0.005, `outer_radius_m` 0.03 |
//! | `zigzag` | triangle wave along +x | `length_m` 0.08, `amplitude_m` 0.01, `period_m` 0.02 |
//! | `circle` | one full circle, counter-clockwise, from angle −90° | `radius_m` 0.02 |
//!
//! The paper writes its wave as y = 10 e^{−1000x} sin(2000πx) in its own scaled units; the
//! `sine` defaults keep its character (four wavelengths, amplitude falling by e² over the
//! length) at a size a 5–10 cm print fits.

use crate::PatternError;
use crate::join::Stroke;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value, json};

/// One option of a preset, for `GET /api/presets`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PresetOption {
    /// Option key in the target spec.
    pub name: String,
    /// Default value.
    pub default: Value,
    /// What it means, with its unit.
    pub description: String,
}

/// A preset and its options.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PresetInfo {
    /// Preset name (the value of `"preset"`).
    pub name: String,
    /// One line on the shape.
    pub description: String,
    /// Its options with defaults.
    pub options: Vec<PresetOption>,
}

fn opt(name: &str, default: Value, description: &str) -> PresetOption {
    PresetOption {
        name: name.into(),
        default,
        description: description.into(),
    }
}

/// Every preset with its options and defaults.
pub fn presets() -> Vec<PresetInfo> {
    let p = |name: &str, description: &str, options: Vec<PresetOption>| PresetInfo {
        name: name.into(),
        description: description.into(),
        options,
    };
    vec![
        p(
            "line",
            "A straight line along +x.",
            vec![opt("length_m", json!(0.08), "line length, m")],
        ),
        p(
            "sine",
            "The paper's exponentially decaying sine wave y = A exp(-x/L) sin(2 pi x / lambda).",
            vec![
                opt("length_m", json!(0.08), "extent along x, m"),
                opt("amplitude_m", json!(0.01), "A: amplitude at x = 0, m"),
                opt("wavelength_m", json!(0.02), "lambda: wavelength, m"),
                opt(
                    "decay_length_m",
                    json!(0.04),
                    "L: e-folding length of the amplitude, m",
                ),
            ],
        ),
        p(
            "cursive",
            "A word in the Hershey Script Simplex single-stroke font, joined into one stroke.",
            vec![
                opt(
                    "text",
                    json!("Cambridge"),
                    "the text to write (printable ASCII)",
                ),
                opt("width_m", json!(0.10), "width of the written word, m"),
            ],
        ),
        p(
            "peano",
            "The Peano space-filling curve of order n on a square.",
            vec![
                opt("order", json!(2), "order n (1..=5): 3^n x 3^n grid"),
                opt("size_m", json!(0.05), "side of the square, m"),
            ],
        ),
        p(
            "spiral",
            "An Archimedean spiral from the inner radius outwards.",
            vec![
                opt("turns", json!(3.0), "number of turns"),
                opt("inner_radius_m", json!(0.005), "start radius, m"),
                opt("outer_radius_m", json!(0.03), "end radius, m"),
            ],
        ),
        p(
            "zigzag",
            "A triangle wave along +x.",
            vec![
                opt("length_m", json!(0.08), "extent along x, m"),
                opt("amplitude_m", json!(0.01), "peak height, m"),
                opt("period_m", json!(0.02), "period, m"),
            ],
        ),
        p(
            "circle",
            "One full circle, counter-clockwise.",
            vec![opt("radius_m", json!(0.02), "radius, m")],
        ),
    ]
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields, default)]
struct LineOpts {
    length_m: f64,
}
impl Default for LineOpts {
    fn default() -> Self {
        LineOpts { length_m: 0.08 }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields, default)]
struct SineOpts {
    length_m: f64,
    amplitude_m: f64,
    wavelength_m: f64,
    decay_length_m: f64,
}
impl Default for SineOpts {
    fn default() -> Self {
        SineOpts {
            length_m: 0.08,
            amplitude_m: 0.01,
            wavelength_m: 0.02,
            decay_length_m: 0.04,
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields, default)]
struct CursiveOpts {
    text: String,
    width_m: f64,
}
impl Default for CursiveOpts {
    fn default() -> Self {
        CursiveOpts {
            text: "Cambridge".into(),
            width_m: 0.10,
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields, default)]
struct PeanoOpts {
    order: u32,
    size_m: f64,
}
impl Default for PeanoOpts {
    fn default() -> Self {
        PeanoOpts {
            order: 2,
            size_m: 0.05,
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields, default)]
struct SpiralOpts {
    turns: f64,
    inner_radius_m: f64,
    outer_radius_m: f64,
}
impl Default for SpiralOpts {
    fn default() -> Self {
        SpiralOpts {
            turns: 3.0,
            inner_radius_m: 0.005,
            outer_radius_m: 0.03,
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields, default)]
struct ZigzagOpts {
    length_m: f64,
    amplitude_m: f64,
    period_m: f64,
}
impl Default for ZigzagOpts {
    fn default() -> Self {
        ZigzagOpts {
            length_m: 0.08,
            amplitude_m: 0.01,
            period_m: 0.02,
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields, default)]
struct CircleOpts {
    radius_m: f64,
}
impl Default for CircleOpts {
    fn default() -> Self {
        CircleOpts { radius_m: 0.02 }
    }
}

fn parse<T: for<'de> Deserialize<'de>>(
    name: &str,
    options: &Map<String, Value>,
) -> Result<T, PatternError> {
    serde_json::from_value(Value::Object(options.clone()))
        .map_err(|e| PatternError::invalid(format!("target.{name}"), e.to_string()))
}

/// A positive, finite length (metres) or a typed error naming the option.
fn positive(preset: &str, field: &str, v: f64) -> Result<f64, PatternError> {
    if !v.is_finite() {
        return Err(PatternError::NonFinite {
            field: format!("target.{preset}.{field}"),
        });
    }
    if v <= 0.0 || v > 10.0 {
        return Err(PatternError::invalid(
            format!("target.{preset}.{field}"),
            format!("must be in (0, 10] (got {v})"),
        ));
    }
    Ok(v)
}

/// The strokes of preset `name` with `options`, metres. The second value: whether the strokes
/// are in a fixed order (handwriting) that joining must keep.
pub(crate) fn preset_strokes(
    name: &str,
    options: &Map<String, Value>,
    warnings: &mut Vec<String>,
) -> Result<(Vec<Stroke>, bool), PatternError> {
    let open = |points_m: Vec<[f64; 2]>| Stroke {
        points_m,
        closed: false,
    };
    match name {
        "line" => {
            let o: LineOpts = parse(name, options)?;
            let l = positive(name, "length_m", o.length_m)?;
            Ok((vec![open(vec![[0.0, 0.0], [l, 0.0]])], true))
        }
        "sine" => {
            let o: SineOpts = parse(name, options)?;
            let l = positive(name, "length_m", o.length_m)?;
            let a = o.amplitude_m;
            if !a.is_finite() || a.abs() > 10.0 {
                return Err(PatternError::invalid(
                    "target.sine.amplitude_m",
                    "must be finite, |A| <= 10",
                ));
            }
            let lambda = positive(name, "wavelength_m", o.wavelength_m)?;
            let decay = positive(name, "decay_length_m", o.decay_length_m)?;
            // 200 samples per wavelength resolves the curvature well; at least 1000 overall.
            let n = ((l / lambda * 200.0).ceil() as usize).clamp(1000, 200_000);
            let pts = (0..=n)
                .map(|k| {
                    let x = l * k as f64 / n as f64;
                    [
                        x,
                        a * (-x / decay).exp() * (std::f64::consts::TAU * x / lambda).sin(),
                    ]
                })
                .collect();
            Ok((vec![open(pts)], true))
        }
        "cursive" => {
            let o: CursiveOpts = parse(name, options)?;
            let width = positive(name, "width_m", o.width_m)?;
            if o.text.chars().count() > 200 {
                return Err(PatternError::invalid(
                    "target.cursive.text",
                    "at most 200 characters",
                ));
            }
            let (strokes, missing) = crate::hershey_font::text_strokes(&o.text);
            if !missing.is_empty() {
                warnings.push(format!(
                    "cursive: characters without a glyph were skipped: {:?}",
                    missing.iter().collect::<String>()
                ));
            }
            if strokes.is_empty() {
                return Err(PatternError::NothingDrawable(format!(
                    "target.cursive.text {:?} has no drawable glyph",
                    o.text
                )));
            }
            let (min_x, max_x) = strokes
                .iter()
                .flat_map(|s| s.points_m.iter())
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
                    (a.min(p[0]), b.max(p[0]))
                });
            let scale = if max_x > min_x {
                width / (max_x - min_x)
            } else {
                width / 21.0
            };
            let strokes = strokes
                .into_iter()
                .map(|s| Stroke {
                    points_m: s
                        .points_m
                        .iter()
                        .map(|p| [(p[0] - min_x) * scale, p[1] * scale])
                        .collect(),
                    closed: false,
                })
                .collect();
            Ok((strokes, true))
        }
        "peano" => {
            let o: PeanoOpts = parse(name, options)?;
            if !(1..=5).contains(&o.order) {
                return Err(PatternError::invalid(
                    "target.peano.order",
                    format!("must be 1..=5 (got {})", o.order),
                ));
            }
            let size = positive(name, "size_m", o.size_m)?;
            Ok((vec![open(peano_points(o.order, size))], true))
        }
        "spiral" => {
            let o: SpiralOpts = parse(name, options)?;
            if !o.turns.is_finite() || o.turns <= 0.0 || o.turns > 100.0 {
                return Err(PatternError::invalid(
                    "target.spiral.turns",
                    "must be in (0, 100]",
                ));
            }
            let r1 = positive(name, "outer_radius_m", o.outer_radius_m)?;
            let r0 = o.inner_radius_m;
            if !r0.is_finite() || r0 < 0.0 || r0 >= r1 {
                return Err(PatternError::invalid(
                    "target.spiral.inner_radius_m",
                    "must be in [0, outer_radius_m)",
                ));
            }
            let n = ((o.turns * 360.0).ceil() as usize).max(100);
            let pts = (0..=n)
                .map(|k| {
                    let u = k as f64 / n as f64;
                    let th = std::f64::consts::TAU * o.turns * u;
                    let r = r0 + (r1 - r0) * u;
                    [r * th.cos(), r * th.sin()]
                })
                .collect();
            Ok((vec![open(pts)], true))
        }
        "zigzag" => {
            let o: ZigzagOpts = parse(name, options)?;
            let l = positive(name, "length_m", o.length_m)?;
            let a = positive(name, "amplitude_m", o.amplitude_m)?;
            let p = positive(name, "period_m", o.period_m)?;
            if l / p > 10_000.0 {
                return Err(PatternError::invalid(
                    "target.zigzag.period_m",
                    "more than 10 000 periods",
                ));
            }
            // Corners at x = p/4 + k p/2, alternating +a and -a, starting and ending on y = 0.
            let mut pts = vec![[0.0, 0.0]];
            let mut x = p / 4.0;
            let mut sign = 1.0;
            while x < l {
                pts.push([x, sign * a]);
                sign = -sign;
                x += p / 2.0;
            }
            let last = *pts.last().expect("non-empty");
            // finish on the line towards the next corner, at x = l
            let next = [x, sign * a];
            let t = (l - last[0]) / (next[0] - last[0]);
            pts.push([l, last[1] + (next[1] - last[1]) * t]);
            Ok((vec![open(pts)], true))
        }
        "circle" => {
            let o: CircleOpts = parse(name, options)?;
            let r = positive(name, "radius_m", o.radius_m)?;
            let n = 720;
            let pts = (0..=n)
                .map(|k| {
                    let th =
                        -std::f64::consts::FRAC_PI_2 + std::f64::consts::TAU * k as f64 / n as f64;
                    [r * th.cos(), r * th.sin()]
                })
                .collect();
            Ok((
                vec![Stroke {
                    points_m: pts,
                    closed: true,
                }],
                true,
            ))
        }
        other => Err(PatternError::UnknownPreset(other.to_string())),
    }
}

/// Peano curve of order n: the 3^n × 3^n cell centres of a square of side `size`, visited by
/// the L-system X → XFYFX+F+YFXFY−F−XFYFX, Y → YFXFY−F−XFYFX+F+YFXFY (90° turns).
fn peano_points(order: u32, size: f64) -> Vec<[f64; 2]> {
    let mut s = String::from("X");
    for _ in 0..order {
        let mut next = String::with_capacity(s.len() * 9);
        for c in s.chars() {
            match c {
                'X' => next.push_str("XFYFX+F+YFXFY-F-XFYFX"),
                'Y' => next.push_str("YFXFY-F-XFYFX+F+YFXFY"),
                c => next.push(c),
            }
        }
        s = next;
    }
    let cells = 3_i64.pow(order);
    let step = size / cells as f64;
    let (mut x, mut y) = (0_i64, 0_i64);
    // Start heading +y so that the curve runs up the first column from the origin corner.
    let (mut dx, mut dy) = (0_i64, 1_i64);
    let mut pts = vec![[0.5 * step, 0.5 * step]];
    for c in s.chars() {
        match c {
            'F' => {
                x += dx;
                y += dy;
                pts.push([(x as f64 + 0.5) * step, (y as f64 + 0.5) * step]);
            }
            // '+' turns clockwise here so that the first column runs up from the origin
            '+' => (dx, dy) = (dy, -dx),
            '-' => (dx, dy) = (-dy, dx),
            _ => {}
        }
    }
    pts
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peano_visits_every_cell_once_with_unit_steps() {
        for order in 1..=3 {
            let pts = peano_points(order, 1.0);
            let cells = 3_usize.pow(order);
            assert_eq!(pts.len(), cells * cells);
            let step = 1.0 / cells as f64;
            let mut seen = std::collections::HashSet::new();
            for p in &pts {
                assert!(p[0] > 0.0 && p[0] < 1.0 && p[1] > 0.0 && p[1] < 1.0);
                seen.insert(((p[0] / step) as i64, (p[1] / step) as i64));
            }
            assert_eq!(seen.len(), cells * cells);
            for w in pts.windows(2) {
                let d = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
                assert!((d - step).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn every_listed_preset_builds_with_defaults() {
        for p in presets() {
            let mut w = Vec::new();
            let (strokes, _) = preset_strokes(&p.name, &Map::new(), &mut w).unwrap();
            assert!(!strokes.is_empty(), "{}", p.name);
        }
    }

    #[test]
    fn unknown_option_is_refused_naming_it() {
        let mut m = Map::new();
        m.insert("lenght_m".into(), json!(0.1));
        let err = preset_strokes("line", &m, &mut Vec::new()).err().unwrap();
        assert!(err.to_string().contains("lenght_m"), "{err}");
    }
}
