//! Targets: the [`TargetSpec`] a job carries (preset, points, SVG, CSV), file loading by name
//! and content, and normalisation (join strokes, fit to a width, move the start to the origin,
//! resample by arc length, drop repeated points, check limits and bed size).

use crate::join::{JoinOptions, Stroke, join_strokes};
use crate::svg_in::{SvgLimits, svg_strokes};
use crate::{PatternError, Polyline};
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

/// The target as a job spec carries it, told apart by its key:
/// `{"preset": "line", ...options}` | `{"points_m": [[x, y], ...]}` | `{"svg": "<svg ...>"}` |
/// `{"csv": "x_m,y_m\n..."}`.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum TargetSpec {
    /// A built-in shape ([`crate::presets`]) with its options.
    Preset {
        /// Preset name.
        preset: String,
        /// Options (every other key of the object).
        #[serde(flatten)]
        options: Map<String, Value>,
    },
    /// Points in metres, drawn in order.
    Points {
        /// The points.
        points_m: Vec<[f64; 2]>,
    },
    /// An SVG document (text).
    Svg {
        /// The document.
        svg: String,
    },
    /// CSV text with header `x_m,y_m` or `x_mm,y_mm`.
    Csv {
        /// The CSV text.
        csv: String,
    },
}

impl<'de> Deserialize<'de> for TargetSpec {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let mut map = Map::<String, Value>::deserialize(d)?;
        let only = |map: &Map<String, Value>, key: &str| -> Result<(), D::Error> {
            match map.keys().find(|k| k.as_str() != key) {
                Some(k) => Err(D::Error::custom(format!(
                    "target: unexpected key {k:?} beside {key:?}"
                ))),
                None => Ok(()),
            }
        };
        if let Some(name) = map.remove("preset") {
            let Value::String(preset) = name else {
                return Err(D::Error::custom("target.preset: must be a string"));
            };
            Ok(TargetSpec::Preset {
                preset,
                options: map,
            })
        } else if map.contains_key("points_m") {
            only(&map, "points_m")?;
            let points_m = serde_json::from_value(map.remove("points_m").expect("present"))
                .map_err(|e| D::Error::custom(format!("target.points_m: {e}")))?;
            Ok(TargetSpec::Points { points_m })
        } else if map.contains_key("svg") {
            only(&map, "svg")?;
            match map.remove("svg") {
                Some(Value::String(svg)) => Ok(TargetSpec::Svg { svg }),
                _ => Err(D::Error::custom(
                    "target.svg: must be a string holding the SVG document",
                )),
            }
        } else if map.contains_key("csv") {
            only(&map, "csv")?;
            match map.remove("csv") {
                Some(Value::String(csv)) => Ok(TargetSpec::Csv { csv }),
                _ => Err(D::Error::custom("target.csv: must be a string")),
            }
        } else {
            Err(D::Error::custom(
                "target: expected one of the keys \"preset\", \"points_m\", \"svg\", \"csv\"",
            ))
        }
    }
}

/// How a target is normalised.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Normalisation {
    /// Scale uniformly so the bounding box is this wide (None: keep the physical size). A curve
    /// with no width (a vertical line) is fitted by its height instead, with a warning.
    pub fit_width_m: Option<f64>,
    /// Resample at this arc-length spacing (None: keep the vertices).
    pub spacing_m: Option<f64>,
    /// Print bed size (x, y); a larger target is refused.
    pub bed_size_m: [f64; 2],
    /// Most vertices in the normalised target.
    pub max_vertices: usize,
    /// Move the curve so that it starts at (0, 0) (default true). False keeps the coordinates
    /// the input gives (after any fit, which scales about the origin), e.g. to compare a
    /// printed curve with a target in a common frame.
    pub translate_to_origin: bool,
}

impl Default for Normalisation {
    fn default() -> Self {
        Normalisation {
            fit_width_m: None,
            spacing_m: None,
            bed_size_m: [0.2, 0.2],
            max_vertices: 200_000,
            translate_to_origin: true,
        }
    }
}

/// A normalised target: one continuous curve (starting at the origin unless
/// [`Normalisation::translate_to_origin`] is off).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Target {
    /// The curve (bridges flagged).
    pub curve: Polyline,
    /// Bounding-box width, m.
    pub width_m: f64,
    /// Bounding-box height, m.
    pub height_m: f64,
    /// Arc length including bridges, m.
    pub length_m: f64,
    /// Arc length of the bridges, m.
    pub bridge_length_m: f64,
    /// Number of drawn strokes after merging touching ends (bridges + 1).
    pub strokes: usize,
    /// What was ignored or changed on the way.
    pub warnings: Vec<String>,
}

/// Load and normalise a target from its spec.
pub fn load_target(spec: &TargetSpec, norm: &Normalisation) -> Result<Target, PatternError> {
    let mut warnings = Vec::new();
    let (strokes, keep_order) = match spec {
        TargetSpec::Preset { preset, options } => {
            crate::presets::preset_strokes(preset, options, &mut warnings)?
        }
        TargetSpec::Points { points_m } => (vec![points_stroke(points_m, "points_m", norm)?], true),
        TargetSpec::Svg { svg } => {
            let s = svg_strokes(svg.as_bytes(), &svg_limits(norm))?;
            warnings.extend(s.warnings);
            (s.strokes, false)
        }
        TargetSpec::Csv { csv } => (vec![csv_stroke(csv.as_bytes(), norm)?], true),
    };
    normalise(strokes, keep_order, norm, warnings)
}

/// Load and normalise a target from CSV text (header `x_m,y_m` or `x_mm,y_mm`).
pub fn target_from_csv(csv: &[u8], norm: &Normalisation) -> Result<Target, PatternError> {
    normalise(vec![csv_stroke(csv, norm)?], true, norm, Vec::new())
}

/// Load and normalise a target file: `.svg`, `.csv` or `.json` (points JSON or a target spec)
/// by extension, else by sniffing the content.
pub fn target_from_file_bytes(
    bytes: &[u8],
    file_name: &str,
    norm: &Normalisation,
) -> Result<Target, PatternError> {
    let lower = file_name.to_ascii_lowercase();
    let head = String::from_utf8_lossy(&bytes[..bytes.len().min(512)]);
    let trimmed = head.trim_start_matches('\u{feff}').trim_start();
    let kind = if lower.ends_with(".svg") {
        "svg"
    } else if lower.ends_with(".csv") {
        "csv"
    } else if lower.ends_with(".json") {
        "json"
    } else if trimmed.starts_with('<') {
        "svg"
    } else if trimmed.starts_with('{') {
        "json"
    } else if trimmed.starts_with("x_m") || trimmed.starts_with("x_mm") {
        "csv"
    } else {
        return Err(PatternError::UnknownFormat(file_name.to_string()));
    };
    match kind {
        "svg" => {
            let s = svg_strokes(bytes, &svg_limits(norm))?;
            normalise(s.strokes, false, norm, s.warnings)
        }
        "csv" => target_from_csv(bytes, norm),
        _ => {
            let spec: TargetSpec = serde_json::from_slice(bytes).map_err(|e| {
                // A bare list of points names no unit: say what to wrap it in.
                let hint = if trimmed.starts_with('[') {
                    "; a list of points needs its unit: write {\"points_m\": [[x, y], ...]} \
                     (metres), or a CSV with the header x_mm,y_mm"
                } else {
                    ""
                };
                PatternError::invalid(file_name, format!("not a target JSON: {e}{hint}"))
            })?;
            load_target(&spec, norm)
        }
    }
}

/// A curve from a file in the coordinates the file gives (no fit, no translation, no
/// resampling; repeated points dropped), e.g. a printed curve for the metrics. Accepts what
/// [`target_from_file_bytes`] accepts, and also JSON holding `"curve"` (a [`Target`]) or
/// `"deposited"` (a `ropetrick simulate` result or a trainer rollout: objects with `x_m`, `y_m`
/// or rows `[x, y, ...]`).
pub fn curve_from_file_bytes(bytes: &[u8], file_name: &str) -> Result<Polyline, PatternError> {
    let norm = Normalisation {
        translate_to_origin: false,
        bed_size_m: [f64::MAX, f64::MAX],
        max_vertices: 10_000_000,
        ..Normalisation::default()
    };
    let lower = file_name.to_ascii_lowercase();
    let head = String::from_utf8_lossy(&bytes[..bytes.len().min(512)]);
    let is_json = lower.ends_with(".json")
        || (!lower.ends_with(".svg")
            && !lower.ends_with(".csv")
            && head.trim_start().starts_with('{'));
    if is_json {
        let v: Value = serde_json::from_slice(bytes)
            .map_err(|e| PatternError::invalid(file_name, format!("not JSON: {e}")))?;
        if let Some(curve) = v.get("curve") {
            return serde_json::from_value(curve.clone())
                .map_err(|e| PatternError::invalid(format!("{file_name}: curve"), e.to_string()));
        }
        if let Some(dep) = v.get("deposited").and_then(Value::as_array) {
            let mut pts = Vec::with_capacity(dep.len());
            for (i, d) in dep.iter().enumerate() {
                let xy = match d {
                    Value::Object(o) => (
                        o.get("x_m").and_then(Value::as_f64),
                        o.get("y_m").and_then(Value::as_f64),
                    ),
                    Value::Array(a) => (
                        a.first().and_then(Value::as_f64),
                        a.get(1).and_then(Value::as_f64),
                    ),
                    _ => (None, None),
                };
                match xy {
                    (Some(x), Some(y)) => pts.push([x, y]),
                    _ => {
                        return Err(PatternError::invalid(
                            format!("{file_name}: deposited[{i}]"),
                            "needs x_m and y_m (or a row [x, y, ...])",
                        ));
                    }
                }
            }
            let line = Polyline::new(pts)?;
            return Ok(line.deduplicated(0.0));
        }
    }
    Ok(target_from_file_bytes(bytes, file_name, &norm)?.curve)
}

fn svg_limits(norm: &Normalisation) -> SvgLimits {
    SvgLimits {
        // flattening may exceed the final limit before resampling thins it; allow headroom
        max_vertices: norm.max_vertices.saturating_mul(5).max(10_000),
        ..SvgLimits::default()
    }
}

fn points_stroke(
    points: &[[f64; 2]],
    field: &str,
    norm: &Normalisation,
) -> Result<Stroke, PatternError> {
    if let Some(i) = points
        .iter()
        .position(|p| !p[0].is_finite() || !p[1].is_finite())
    {
        return Err(PatternError::NonFinite {
            field: format!("{field}[{i}]"),
        });
    }
    if points.len() > norm.max_vertices {
        return Err(PatternError::TooManyVertices {
            field: field.into(),
            count: points.len(),
            limit: norm.max_vertices,
        });
    }
    if points.len() < 2 {
        return Err(PatternError::TooFewPoints {
            field: field.into(),
            count: points.len(),
        });
    }
    Ok(Stroke {
        points_m: points.to_vec(),
        closed: false,
    })
}

/// The field separator of a CSV target: `;` or a tab where the header line has one and no
/// comma (spreadsheets in locales with a decimal comma export `x_mm;y_mm` and `1,5`), else `,`.
fn csv_delimiter(csv: &[u8]) -> u8 {
    let text = String::from_utf8_lossy(&csv[..csv.len().min(4096)]);
    let header = text
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with('#'))
        .unwrap_or("");
    if header.contains(',') {
        b','
    } else if header.contains(';') {
        b';'
    } else if header.contains('\t') {
        b'\t'
    } else {
        b','
    }
}

fn csv_stroke(csv: &[u8], norm: &Normalisation) -> Result<Stroke, PatternError> {
    let delimiter = csv_delimiter(csv);
    let mut reader = csv::ReaderBuilder::new()
        .delimiter(delimiter)
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .from_reader(csv);
    let headers = reader
        .headers()
        .map_err(|e| PatternError::invalid("csv", format!("cannot read the header: {e}")))?
        .clone();
    let find = |name: &str| {
        headers
            .iter()
            .position(|h| h.trim_start_matches('\u{feff}') == name)
    };
    let (ix, iy, scale) = match (find("x_m"), find("y_m"), find("x_mm"), find("y_mm")) {
        (Some(x), Some(y), _, _) => (x, y, 1.0),
        (_, _, Some(x), Some(y)) => (x, y, 1e-3),
        _ => {
            return Err(PatternError::invalid(
                "csv",
                format!(
                    "header must name columns x_m,y_m or x_mm,y_mm, the unit in the name \
                     (got {:?})",
                    headers.iter().collect::<Vec<_>>()
                ),
            ));
        }
    };
    let mut points = Vec::new();
    for (row, rec) in reader.records().enumerate() {
        let line = row + 2;
        let rec =
            rec.map_err(|e| PatternError::invalid(format!("csv line {line}"), e.to_string()))?;
        let get = |i: usize, name: &str| -> Result<f64, PatternError> {
            let s = rec.get(i).unwrap_or("");
            // With `;` or tabs between fields, a comma can only be a decimal comma.
            let v: f64 = if delimiter == b',' {
                s.parse()
            } else {
                s.replace(',', ".").parse()
            }
            .map_err(|_| {
                PatternError::invalid(
                    format!("csv line {line} {name}"),
                    format!("not a number: {s:?}"),
                )
            })?;
            if !v.is_finite() {
                return Err(PatternError::NonFinite {
                    field: format!("csv line {line} {name}"),
                });
            }
            Ok(v * scale)
        };
        points.push([get(ix, "x")?, get(iy, "y")?]);
        if points.len() > norm.max_vertices {
            return Err(PatternError::TooManyVertices {
                field: "csv".into(),
                count: points.len(),
                limit: norm.max_vertices,
            });
        }
    }
    points_stroke(&points, "csv", norm)
}

fn check_norm(norm: &Normalisation) -> Result<(), PatternError> {
    if let Some(w) = norm.fit_width_m
        && (!w.is_finite() || w <= 0.0)
    {
        return Err(PatternError::invalid(
            "fit.width_m",
            format!("must be positive and finite (got {w})"),
        ));
    }
    if let Some(s) = norm.spacing_m
        && (!s.is_finite() || s <= 0.0)
    {
        return Err(PatternError::invalid(
            "spacing_m",
            format!("must be positive and finite (got {s})"),
        ));
    }
    if norm.bed_size_m.iter().any(|b| !b.is_finite() || *b <= 0.0) {
        return Err(PatternError::invalid(
            "bed_size_m",
            "must be positive and finite",
        ));
    }
    if norm.max_vertices < 2 {
        return Err(PatternError::invalid("max_vertices", "must be at least 2"));
    }
    Ok(())
}

fn normalise(
    strokes: Vec<Stroke>,
    keep_order: bool,
    norm: &Normalisation,
    mut warnings: Vec<String>,
) -> Result<Target, PatternError> {
    check_norm(norm)?;
    let joined = join_strokes(
        strokes,
        &JoinOptions {
            reorder: !keep_order,
            ..JoinOptions::default()
        },
    )?;
    // strokes left after merging touching ends = bridges + 1
    let count = joined.bridge.iter().filter(|b| **b).count() + 1;
    let raw_len = joined.length_m();
    if raw_len <= 0.0 {
        return Err(PatternError::ZeroLength {
            field: "target".into(),
        });
    }
    let mut curve = joined;
    // Fit
    if let Some(w) = norm.fit_width_m {
        let b = curve.bounds_m();
        let (width, height) = (b[2] - b[0], b[3] - b[1]);
        let factor = if width > 1e-9 * height.max(width) {
            w / width
        } else {
            warnings
                .push("the target has no width; fitted its height to fit.width_m instead".into());
            w / height
        };
        if !factor.is_finite() {
            return Err(PatternError::NonFinite {
                field: "fit scale".into(),
            });
        }
        curve = curve.scaled(factor);
    }
    if norm.translate_to_origin {
        let p0 = curve.points_m[0];
        curve = curve.translated([-p0[0], -p0[1]]);
    }
    // Resample.
    if let Some(spacing) = norm.spacing_m {
        let n = (curve.length_m() / spacing).ceil();
        if n + 1.0 > norm.max_vertices as f64 {
            return Err(PatternError::TooManyVertices {
                field: "spacing_m".into(),
                count: if n.is_finite() {
                    n as usize + 1
                } else {
                    usize::MAX
                },
                limit: norm.max_vertices,
            });
        }
        curve = curve.resampled(spacing);
    }
    let tol = curve.length_m() * 1e-12;
    let before = curve.len();
    curve = curve.deduplicated(tol);
    if curve.len() < before && norm.spacing_m.is_none() {
        warnings.push(format!(
            "{} repeated point(s) dropped",
            before - curve.len()
        ));
    }
    if curve.len() < 2 {
        return Err(PatternError::TooFewPoints {
            field: "target".into(),
            count: curve.len(),
        });
    }
    if curve.length_m() <= 0.0 {
        return Err(PatternError::ZeroLength {
            field: "target".into(),
        });
    }
    if curve.len() > norm.max_vertices {
        return Err(PatternError::TooManyVertices {
            field: "target".into(),
            count: curve.len(),
            limit: norm.max_vertices,
        });
    }
    let b = curve.bounds_m();
    let (width_m, height_m) = (b[2] - b[0], b[3] - b[1]);
    if width_m > norm.bed_size_m[0] * (1.0 + 1e-9) || height_m > norm.bed_size_m[1] * (1.0 + 1e-9) {
        return Err(PatternError::LargerThanBed {
            width_m,
            height_m,
            bed_x_m: norm.bed_size_m[0],
            bed_y_m: norm.bed_size_m[1],
        });
    }
    if count > 1 {
        warnings.push(format!("{count} strokes joined into one with bridges"));
    }
    Ok(Target {
        width_m,
        height_m,
        length_m: curve.length_m(),
        bridge_length_m: curve.bridge_length_m(),
        strokes: count,
        warnings,
        curve,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spec_is_told_apart_by_key() {
        let p: TargetSpec =
            serde_json::from_str(r#"{"preset":"sine","wavelength_m":0.01}"#).unwrap();
        assert!(
            matches!(p, TargetSpec::Preset { ref preset, ref options } if preset == "sine" && options.len() == 1)
        );
        let q: TargetSpec = serde_json::from_str(r#"{"points_m":[[0,0],[1,1]]}"#).unwrap();
        assert!(matches!(q, TargetSpec::Points { .. }));
        let e = serde_json::from_str::<TargetSpec>(r#"{"points_m":[[0,0]],"x":1}"#).unwrap_err();
        assert!(e.to_string().contains("\"x\""));
        // round trip keeps the shape
        let j = serde_json::to_value(&p).unwrap();
        assert_eq!(j["preset"], "sine");
        assert_eq!(j["wavelength_m"], 0.01);
    }

    #[test]
    fn csv_in_mm_is_read_in_metres() {
        let t =
            target_from_csv(b"x_mm,y_mm\n0,0\n10,0\n10,5\n", &Normalisation::default()).unwrap();
        assert!((t.length_m - 0.015).abs() < 1e-12);
        assert!((t.width_m - 0.010).abs() < 1e-12);
        let e = target_from_csv(b"x,y\n0,0\n", &Normalisation::default()).unwrap_err();
        assert!(e.to_string().contains("header"));
        let e = target_from_csv(b"x_m,y_m\n0,0\n1,abc\n", &Normalisation::default()).unwrap_err();
        assert!(e.to_string().contains("line 3"), "{e}");
    }

    #[test]
    fn csv_with_semicolons_or_tabs_and_decimal_commas_is_read() {
        let n = Normalisation::default();
        let comma = target_from_csv(b"x_mm,y_mm\n0,0\n10.5,0\n10.5,5\n", &n).unwrap();
        // a spreadsheet's export where the decimal separator is a comma
        let semicolon = target_from_csv(b"x_mm;y_mm\n0;0\n10,5;0\n10,5;5\n", &n).unwrap();
        let tab = target_from_csv(b"# exported\nx_mm\ty_mm\n0\t0\n10.5\t0\n10.5\t5\n", &n).unwrap();
        assert_eq!(semicolon.curve, comma.curve);
        assert_eq!(tab.curve, comma.curve);
        assert!(
            (comma.length_m - 0.0155).abs() < 1e-12,
            "{}",
            comma.length_m
        );
    }

    #[test]
    fn a_bare_json_list_of_points_is_refused_naming_the_unit_it_lacks() {
        let e = target_from_file_bytes(
            b"[[0, 0], [0.01, 0]]",
            "points.json",
            &Normalisation::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("points.json"), "{e}");
        assert!(e.contains("\"points_m\""), "{e}");
        assert!(e.contains("x_mm,y_mm"), "{e}");
    }

    #[test]
    fn typed_refusals() {
        let n = Normalisation::default();
        let one = TargetSpec::Points {
            points_m: vec![[0.0, 0.0]],
        };
        assert!(matches!(
            load_target(&one, &n),
            Err(PatternError::TooFewPoints { .. })
        ));
        let same = TargetSpec::Points {
            points_m: vec![[0.01, 0.0], [0.01, 0.0]],
        };
        assert!(matches!(
            load_target(&same, &n),
            Err(PatternError::ZeroLength { .. })
        ));
        let big = TargetSpec::Points {
            points_m: vec![[0.0, 0.0], [1.0, 0.0]],
        };
        assert!(matches!(
            load_target(&big, &n),
            Err(PatternError::LargerThanBed { .. })
        ));
        let nan = TargetSpec::Points {
            points_m: vec![[0.0, 0.0], [f64::NAN, 0.0]],
        };
        assert!(matches!(
            load_target(&nan, &n),
            Err(PatternError::NonFinite { .. })
        ));
        let many = TargetSpec::Points {
            points_m: (0..10).map(|i| [i as f64 * 1e-3, 0.0]).collect(),
        };
        let small = Normalisation {
            max_vertices: 5,
            ..n.clone()
        };
        assert!(matches!(
            load_target(&many, &small),
            Err(PatternError::TooManyVertices { .. })
        ));
        let bad = TargetSpec::Svg { svg: "<svg".into() };
        assert!(matches!(
            load_target(&bad, &n),
            Err(PatternError::MalformedSvg(_))
        ));
        let empty = TargetSpec::Svg {
            svg: r#"<svg xmlns="http://www.w3.org/2000/svg" width="10mm" height="10mm"/>"#.into(),
        };
        assert!(matches!(
            load_target(&empty, &n),
            Err(PatternError::NothingDrawable(_))
        ));
    }

    #[test]
    fn fit_and_resample() {
        let spec = TargetSpec::Preset {
            preset: "line".into(),
            options: Map::new(),
        };
        let n = Normalisation {
            fit_width_m: Some(0.05),
            spacing_m: Some(0.001),
            ..Normalisation::default()
        };
        let t = load_target(&spec, &n).unwrap();
        assert!((t.width_m - 0.05).abs() < 1e-12);
        assert_eq!(t.curve.len(), 51);
        assert_eq!(t.curve.points_m[0], [0.0, 0.0]);
    }

    #[test]
    fn curve_from_file_keeps_coordinates() {
        let c = curve_from_file_bytes(b"x_mm,y_mm\n5,5\n15,5\n", "p.csv").unwrap();
        assert_eq!(c.points_m[0], [0.005, 0.005]);
        let sim = br#"{"deposited":[{"x_m":0.01,"y_m":0.0,"t_s":0,"radius_m":1e-4},{"x_m":0.02,"y_m":0.0,"t_s":0.1,"radius_m":1e-4}],"nozzle":[]}"#;
        let c = curve_from_file_bytes(sim, "result.json").unwrap();
        assert_eq!(c.points_m, vec![[0.01, 0.0], [0.02, 0.0]]);
        let t = Target {
            curve: Polyline::new(vec![[1.0, 1.0], [2.0, 1.0]]).unwrap(),
            width_m: 1.0,
            height_m: 0.0,
            length_m: 1.0,
            bridge_length_m: 0.0,
            strokes: 1,
            warnings: vec![],
        };
        let c =
            curve_from_file_bytes(serde_json::to_string(&t).unwrap().as_bytes(), "t.json").unwrap();
        assert_eq!(c.points_m[0], [1.0, 1.0]);
        let n = Normalisation {
            translate_to_origin: false,
            ..Normalisation::default()
        };
        let t = target_from_csv(b"x_m,y_m\n0.01,0.02\n0.03,0.02\n", &n).unwrap();
        assert_eq!(t.curve.points_m[0], [0.01, 0.02]);
    }
}
