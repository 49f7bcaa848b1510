//! Pictures shared by the learning benches: a target and deposits to scale, one panel each,
//! side by side, as a PNG (resvg).

/// Target (grey, drawn 1 mm wide) and each deposit (its colour, 0.3 mm), one panel per
/// deposit side by side at the same scale (8 px a millimetre), written as a PNG to `path`.
pub fn panels_png(
    target: &pattern::Polyline,
    panels: &[(&str, Vec<[f64; 2]>)],
    path: &std::path::Path,
) {
    let [x0, y0, x1, y1] = target.bounds_m();
    let margin = 0.006;
    let (w, h) = (x1 - x0 + 2.0 * margin, y1 - y0 + 2.0 * margin);
    let points = |pts: &mut dyn Iterator<Item = [f64; 2]>| {
        pts.map(|p| format!("{:.6},{:.6}", p[0], p[1]))
            .collect::<Vec<_>>()
            .join(" ")
    };
    let target_points = points(&mut target.points_m.iter().copied());
    let mut body = String::new();
    for (i, (colour, deposit)) in panels.iter().enumerate() {
        let dx = i as f64 * w - x0 + margin;
        let dy = y1 + margin;
        body.push_str(&format!(
            "<clipPath id=\"p{i}\"><rect x=\"{}\" y=\"0\" width=\"{w}\" height=\"{h}\"/></clipPath><g clip-path=\"url(#p{i})\"><g transform=\"translate({dx} {dy}) scale(1 -1)\"><polyline points=\"{target_points}\" fill=\"none\" stroke=\"#c8c8c8\" stroke-width=\"0.001\" stroke-linejoin=\"round\"/><polyline points=\"{}\" fill=\"none\" stroke=\"{colour}\" stroke-width=\"0.0003\"/></g></g><rect x=\"{}\" y=\"0\" width=\"{w}\" height=\"{h}\" fill=\"none\" stroke=\"#888\" stroke-width=\"0.0002\"/>",
            i as f64 * w,
            points(&mut deposit.iter().copied()),
            i as f64 * w
        ));
    }
    let total_w = w * panels.len() as f64;
    let px_per_m = 8000.0;
    let svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{}\" height=\"{}\" viewBox=\"0 0 {total_w} {h}\"><rect width=\"{total_w}\" height=\"{h}\" fill=\"white\"/>{body}</svg>",
        (total_w * px_per_m).round(),
        (h * px_per_m).round()
    );
    let tree = resvg::usvg::Tree::from_str(&svg, &resvg::usvg::Options::default()).unwrap();
    let size = tree.size().to_int_size();
    let mut pixmap = resvg::tiny_skia::Pixmap::new(size.width(), size.height()).unwrap();
    resvg::render(
        &tree,
        resvg::tiny_skia::Transform::default(),
        &mut pixmap.as_mut(),
    );
    pixmap.save_png(path).unwrap();
}
