//! SVG import: usvg (no default features, image loading disabled, nesting bounded) resolves
//! CSS, `use`, nested `svg`, units, viewBox and transforms into absolute paths; kurbo flattens
//! curves and arcs. Output strokes are in metres at the document's physical size (usvg user
//! units are CSS px at 96 dpi), with Y flipped to the printer's Y-up.

use crate::PatternError;
use crate::join::Stroke;

/// Metres per CSS px at 96 dpi.
pub const M_PER_PX: f64 = 0.0254 / 96.0;

/// Limits on SVG import.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SvgLimits {
    /// Largest accepted input, bytes.
    pub max_bytes: usize,
    /// Largest element nesting depth.
    pub max_depth: u32,
    /// Most vertices after flattening.
    pub max_vertices: usize,
    /// Flattening tolerance relative to the drawing's bounding-box diagonal.
    pub relative_tolerance: f64,
}

impl Default for SvgLimits {
    fn default() -> Self {
        SvgLimits {
            max_bytes: 8 << 20,
            max_depth: 64,
            max_vertices: 1_000_000,
            relative_tolerance: 1e-4,
        }
    }
}

/// Strokes read from an SVG, with warnings for what was ignored.
#[derive(Debug, Clone, PartialEq)]
pub struct SvgStrokes {
    /// One stroke per subpath, metres, Y up.
    pub strokes: Vec<Stroke>,
    /// Ignored content (text, images) and other notes.
    pub warnings: Vec<String>,
    /// The document's size, metres (width, height).
    pub document_size_m: [f64; 2],
}

/// Parse `data` (UTF-8 SVG) into strokes.
pub fn svg_strokes(data: &[u8], limits: &SvgLimits) -> Result<SvgStrokes, PatternError> {
    if data.len() > limits.max_bytes {
        return Err(PatternError::TooLarge {
            field: "svg".into(),
            bytes: data.len(),
            limit: limits.max_bytes,
        });
    }
    if data.starts_with(&[0x1f, 0x8b]) {
        return Err(PatternError::MalformedSvg(
            "compressed SVG (svgz) is not accepted; upload the plain SVG".into(),
        ));
    }
    let text = std::str::from_utf8(data)
        .map_err(|e| PatternError::MalformedSvg(format!("not UTF-8: {e}")))?;
    let opts = usvg::Options {
        max_depth: limits.max_depth,
        // Never read files or decode embedded data: an upload must not reach the disk.
        image_href_resolver: usvg::ImageHrefResolver {
            resolve_data: Box::new(|_, _, _| None),
            resolve_string: Box::new(|_, _| None),
        },
        resources_dir: None,
        ..usvg::Options::default()
    };
    let tree =
        usvg::Tree::from_str(text, &opts).map_err(|e| PatternError::MalformedSvg(e.to_string()))?;
    let mut warnings = Vec::new();
    // usvg without its `text` feature drops text silently; say so.
    let text_count = text.matches("<text").count() + text.matches(":text").count();
    if text_count > 0 {
        warnings.push(format!(
            "{text_count} text element(s) ignored (no fonts): convert text to paths to print \
             it, or write a word with the single-stroke `cursive` preset"
        ));
    }
    let image_count = text.matches("<image").count() + text.matches(":image").count();
    if image_count > 0 {
        warnings.push(format!("{image_count} image element(s) ignored"));
    }

    let mut paths: Vec<usvg::tiny_skia_path::Path> = Vec::new();
    collect_paths(tree.root(), &mut paths);
    // Control-point bounds (tiny-skia keeps them with each path): they contain the curve and
    // only set the scale of the flattening tolerance.
    let Some(bbox) = paths
        .iter()
        .map(|p| {
            let b = p.bounds();
            kurbo::Rect::new(
                b.left() as f64,
                b.top() as f64,
                b.right() as f64,
                b.bottom() as f64,
            )
        })
        .reduce(|a, b| a.union(b))
    else {
        // Text alone is the likeliest cause: say so rather than only "nothing".
        return Err(PatternError::NothingDrawable(if text_count > 0 {
            format!(
                "no visible path or shape in the SVG; its {text_count} text element(s) cannot \
                 be read here (no fonts): convert the text to paths, or write a word with the \
                 single-stroke `cursive` preset ({{\"preset\": \"cursive\", \"text\": \"...\"}})"
            )
        } else {
            "no visible path or shape in the SVG".into()
        }));
    };
    let diag = bbox.width().hypot(bbox.height());
    if !diag.is_finite() {
        return Err(PatternError::NonFinite {
            field: "svg coordinates".into(),
        });
    }
    let tol_px = (diag * limits.relative_tolerance).max(1e-9);

    let mut strokes: Vec<Stroke> = Vec::new();
    let mut vertices = 0usize;
    let mut too_many = false;
    for bp in &paths {
        let mut current: Vec<[f64; 2]> = Vec::new();
        let mut start = [0.0, 0.0];
        let finish = |cur: &mut Vec<[f64; 2]>, closed: bool, strokes: &mut Vec<Stroke>| {
            if cur.len() >= 2 {
                strokes.push(Stroke {
                    points_m: std::mem::take(cur),
                    closed,
                });
            } else {
                cur.clear();
            }
        };
        kurbo::flatten(elements(bp), tol_px, |el| {
            if too_many {
                return;
            }
            let to_m = |p: kurbo::Point| [p.x * M_PER_PX, -p.y * M_PER_PX];
            match el {
                kurbo::PathEl::MoveTo(p) => {
                    finish(&mut current, false, &mut strokes);
                    start = to_m(p);
                    current.push(start);
                }
                kurbo::PathEl::LineTo(p) => current.push(to_m(p)),
                kurbo::PathEl::ClosePath => {
                    if let Some(&l) = current.last()
                        && l != start
                    {
                        current.push(start);
                    }
                    finish(&mut current, true, &mut strokes);
                }
                // flatten only emits MoveTo / LineTo / ClosePath
                _ => {}
            }
            vertices += 1;
            if vertices > limits.max_vertices {
                too_many = true;
            }
        });
        finish(&mut current, false, &mut strokes);
        if too_many {
            return Err(PatternError::TooManyVertices {
                field: "svg".into(),
                count: vertices,
                limit: limits.max_vertices,
            });
        }
    }
    if let Some(i) = strokes.iter().position(|s| {
        s.points_m
            .iter()
            .any(|p| !p[0].is_finite() || !p[1].is_finite())
    }) {
        return Err(PatternError::NonFinite {
            field: format!("svg stroke {i}"),
        });
    }
    if strokes.is_empty() {
        return Err(PatternError::NothingDrawable(
            "the SVG's paths have no extent (only isolated points)".into(),
        ));
    }
    let size = tree.size();
    Ok(SvgStrokes {
        strokes,
        warnings,
        document_size_m: [
            size.width() as f64 * M_PER_PX,
            size.height() as f64 * M_PER_PX,
        ],
    })
}

/// Every visible path under `group`, in absolute user coordinates (usvg's `abs_transform`
/// already holds every ancestor transform and the viewBox mapping).
fn collect_paths(group: &usvg::Group, out: &mut Vec<usvg::tiny_skia_path::Path>) {
    for node in group.children() {
        match node {
            usvg::Node::Group(g) => collect_paths(g, out),
            usvg::Node::Path(p) => {
                if !p.is_visible() {
                    continue;
                }
                if let Some(data) = p.data().clone().transform(p.abs_transform()) {
                    out.push(data);
                }
            }
            usvg::Node::Image(_) | usvg::Node::Text(_) => {}
        }
    }
}

/// A tiny-skia path as kurbo elements, read on the fly for `kurbo::flatten` (no copy).
fn elements(path: &usvg::tiny_skia_path::Path) -> impl Iterator<Item = kurbo::PathEl> + '_ {
    use usvg::tiny_skia_path::PathSegment as S;
    let pt = |p: usvg::tiny_skia_path::Point| kurbo::Point::new(p.x as f64, p.y as f64);
    path.segments().map(move |seg| match seg {
        S::MoveTo(p) => kurbo::PathEl::MoveTo(pt(p)),
        S::LineTo(p) => kurbo::PathEl::LineTo(pt(p)),
        S::QuadTo(a, b) => kurbo::PathEl::QuadTo(pt(a), pt(b)),
        S::CubicTo(a, b, c) => kurbo::PathEl::CurveTo(pt(a), pt(b), pt(c)),
        S::Close => kurbo::PathEl::ClosePath,
    })
}
