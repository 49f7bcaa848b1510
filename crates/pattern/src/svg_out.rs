//! An SVG preview of a target (bridges dashed), optionally with the printed deposit and the
//! nozzle path, in millimetres with Y up (the document flips it for display); and several such
//! drawings side by side at one scale (a study's deposits).

use crate::Polyline;
use std::fmt::Write;

fn bounds(sets: &[&[[f64; 2]]]) -> [f64; 4] {
    let mut b = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for s in sets {
        for p in *s {
            if p[0].is_finite() && p[1].is_finite() {
                b = [
                    b[0].min(p[0]),
                    b[1].min(p[1]),
                    b[2].max(p[0]),
                    b[3].max(p[1]),
                ];
            }
        }
    }
    b
}

fn path_d(points: &[[f64; 2]]) -> String {
    let mut d = String::with_capacity(points.len() * 16);
    for (i, p) in points
        .iter()
        .filter(|p| p[0].is_finite() && p[1].is_finite())
        .enumerate()
    {
        let _ = write!(
            d,
            "{}{:.4},{:.4}",
            if i == 0 { "M" } else { " L" },
            p[0] * 1e3,
            p[1] * 1e3
        );
    }
    d
}

/// The preview as a standalone SVG document: target in black (bridges dashed grey), printed
/// deposit in red, nozzle path in blue; sized in millimetres.
pub fn pattern_svg(
    target: &Polyline,
    printed: Option<&[[f64; 2]]>,
    nozzle: Option<&[[f64; 2]]>,
) -> String {
    render(Some(target), printed, nozzle)
}

/// The same preview without a target: a deposit (red) and optionally the nozzle path (blue).
pub fn deposit_svg(printed: &[[f64; 2]], nozzle: Option<&[[f64; 2]]>) -> String {
    render(None, Some(printed), nozzle)
}

fn render(
    target: Option<&Polyline>,
    printed: Option<&[[f64; 2]]>,
    nozzle: Option<&[[f64; 2]]>,
) -> String {
    let drawing = draw(target, printed, nozzle, None);
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{:.3}mm" height="{:.3}mm" viewBox="{}">"#,
        drawing.w,
        drawing.h,
        drawing.view_box()
    );
    s.push_str(&drawing.body);
    s.push_str("</svg>\n");
    s
}

/// One panel of [`panels_svg`]: a caption, the target and a deposit.
#[derive(Debug, Clone, Copy)]
pub struct Panel<'a> {
    /// Written under the drawing.
    pub caption: &'a str,
    /// The target (black, bridges dashed).
    pub target: Option<&'a Polyline>,
    /// The deposit (red).
    pub printed: Option<&'a [[f64; 2]]>,
}

/// Panels side by side at one scale (millimetres, as the other previews), each with its
/// caption underneath: the seed paper's Fig. 3A, one target printed several ways.
pub fn panels_svg(panels: &[Panel<'_>]) -> String {
    let size_mm = panels
        .iter()
        .map(|p| {
            let mut sets: Vec<&[[f64; 2]]> = Vec::new();
            if let Some(t) = p.target {
                sets.push(&t.points_m);
            }
            if let Some(d) = p.printed {
                sets.push(d);
            }
            let b = bounds(&sets);
            if b.iter().all(|v| v.is_finite()) {
                ((b[2] - b[0]).max(b[3] - b[1]) * 1e3).max(1.0)
            } else {
                1.0
            }
        })
        .fold(1.0f64, f64::max);
    let drawings: Vec<Drawing> = panels
        .iter()
        .map(|p| draw(p.target, p.printed, None, Some(size_mm)))
        .collect();
    let gap = 0.1 * size_mm;
    let caption_h = 0.12 * size_mm;
    let font = 0.06 * size_mm;
    let width: f64 =
        drawings.iter().map(|d| d.w).sum::<f64>() + gap * (drawings.len().max(1) - 1) as f64;
    let height = drawings.iter().map(|d| d.h).fold(0.0, f64::max) + caption_h;
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.3}mm" height="{height:.3}mm" viewBox="0 0 {width:.4} {height:.4}">"#
    );
    let mut x = 0.0;
    for (panel, d) in panels.iter().zip(&drawings) {
        let _ = writeln!(
            s,
            r#"<svg class="panel" x="{x:.4}" y="0" width="{:.4}" height="{:.4}" viewBox="{}">"#,
            d.w,
            d.h,
            d.view_box()
        );
        s.push_str(&d.body);
        s.push_str("</svg>\n");
        let _ = writeln!(
            s,
            r#"<text x="{:.4}" y="{:.4}" font-family="sans-serif" font-size="{font:.4}" text-anchor="middle">{}</text>"#,
            x + d.w / 2.0,
            d.h + 0.75 * caption_h,
            xml_escape(panel.caption)
        );
        x += d.w + gap;
    }
    s.push_str("</svg>\n");
    s
}

fn xml_escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A drawing's elements (Y flipped) and its frame, in mm.
struct Drawing {
    body: String,
    x0: f64,
    y0: f64,
    w: f64,
    h: f64,
}

impl Drawing {
    /// The `viewBox` that shows the frame (the elements are drawn with Y flipped).
    fn view_box(&self) -> String {
        format!(
            "{:.4} {:.4} {:.4} {:.4}",
            self.x0,
            -(self.y0 + self.h),
            self.w,
            self.h
        )
    }
}

/// The elements of one preview; `stroke_scale_mm` fixes the stroke widths (panels share one).
fn draw(
    target: Option<&Polyline>,
    printed: Option<&[[f64; 2]]>,
    nozzle: Option<&[[f64; 2]]>,
    stroke_scale_mm: Option<f64>,
) -> Drawing {
    let mut sets: Vec<&[[f64; 2]]> = Vec::new();
    if let Some(t) = target {
        sets.push(&t.points_m);
    }
    if let Some(p) = printed {
        sets.push(p);
    }
    if let Some(n) = nozzle {
        sets.push(n);
    }
    let mut b = bounds(&sets);
    if !b.iter().all(|v| v.is_finite()) {
        b = [0.0, 0.0, 0.0, 0.0];
    }
    let size_mm = ((b[2] - b[0]).max(b[3] - b[1]) * 1e3).max(1.0);
    let margin = 0.05 * stroke_scale_mm.unwrap_or(size_mm);
    let (x0, y0) = (b[0] * 1e3 - margin, b[1] * 1e3 - margin);
    let (w, h) = (
        (b[2] - b[0]) * 1e3 + 2.0 * margin,
        (b[3] - b[1]) * 1e3 + 2.0 * margin,
    );
    let stroke = stroke_scale_mm.unwrap_or(size_mm) / 400.0;
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<g transform="scale(1,-1)" fill="none" stroke-linecap="round" stroke-linejoin="round">"#
    );
    // Target: runs of drawn segments solid, bridges dashed.
    let no_points = Vec::new();
    let no_bridges = Vec::new();
    let (pts, bridges) = match target {
        Some(t) => (&t.points_m, &t.bridge),
        None => (&no_points, &no_bridges),
    };
    let mut i = 0;
    while i + 1 < pts.len() {
        let bridge = bridges[i];
        let mut j = i;
        while j + 1 < pts.len() && bridges[j] == bridge {
            j += 1;
        }
        let style = if bridge {
            format!(
                r##"stroke="#888" stroke-dasharray="{:.3} {:.3}""##,
                4.0 * stroke,
                3.0 * stroke
            )
        } else {
            r##"stroke="#000""##.to_string()
        };
        let _ = writeln!(
            s,
            r#"<path class="target{}" {style} stroke-width="{:.4}" d="{}"/>"#,
            if bridge { " bridge" } else { "" },
            2.0 * stroke,
            path_d(&pts[i..=j])
        );
        i = j;
    }
    if let Some(p) = printed
        && p.len() >= 2
    {
        let _ = writeln!(
            s,
            r##"<path class="printed" stroke="#d62728" stroke-width="{:.4}" d="{}"/>"##,
            1.5 * stroke,
            path_d(p)
        );
    }
    if let Some(n) = nozzle
        && n.len() >= 2
    {
        let _ = writeln!(
            s,
            r##"<path class="nozzle" stroke="#1f77b4" stroke-width="{:.4}" d="{}"/>"##,
            stroke,
            path_d(n)
        );
    }
    s.push_str("</g>\n");
    Drawing {
        body: s,
        x0,
        y0,
        w,
        h,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn preview_parses_back_with_usvg_at_the_right_size() {
        let t = Polyline::with_bridges(
            vec![[0.0, 0.0], [0.05, 0.0], [0.05, 0.02]],
            vec![false, true],
        )
        .unwrap();
        let svg = pattern_svg(&t, Some(&[[0.0, 0.001], [0.05, 0.001]]), None);
        assert!(svg.contains("bridge"));
        let tree = usvg::Tree::from_str(&svg, &usvg::Options::default()).unwrap();
        // 50 mm plus 5 % margins each side, in px at 96 dpi
        let w_mm = tree.size().width() as f64 * 25.4 / 96.0;
        assert!((w_mm - 55.0).abs() < 0.01, "{w_mm}");
        let d = deposit_svg(
            &[[0.0, 0.0], [0.01, 0.0]],
            Some(&[[0.0, 0.0], [0.01, 0.001]]),
        );
        assert!(d.contains("printed") && d.contains("nozzle") && !d.contains("target"));
        assert!(usvg::Tree::from_str(&d, &usvg::Options::default()).is_ok());
        // an empty deposit still gives a valid document
        assert!(usvg::Tree::from_str(&deposit_svg(&[], None), &usvg::Options::default()).is_ok());
    }

    #[test]
    fn panels_share_one_scale() {
        let wide = Polyline::new(vec![[0.0, 0.0], [0.04, 0.0]]).unwrap();
        let narrow = Polyline::new(vec![[0.0, 0.0], [0.01, 0.0]]).unwrap();
        let svg = panels_svg(&[
            Panel {
                caption: "h = 2 cm",
                target: Some(&wide),
                printed: Some(&[[0.0, 0.001], [0.04, 0.001]]),
            },
            Panel {
                caption: "a < b & c",
                target: Some(&narrow),
                printed: None,
            },
        ]);
        assert!(svg.contains("a &lt; b &amp; c"));
        let tree = usvg::Tree::from_str(&svg, &usvg::Options::default()).unwrap();
        // 40 mm + 5 % margins, a 4 mm gap, 10 mm + margins of the same 40 mm scale (2 mm each).
        let w_mm = tree.size().width() as f64 * 25.4 / 96.0;
        assert!((w_mm - (44.0 + 4.0 + 14.0)).abs() < 0.05, "{w_mm}");
    }
}
