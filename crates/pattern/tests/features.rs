//! A target's smallest features against exact geometry: a circle's radius, a square's corners,
//! the width of a hairpin and of parallel hatching, crossings that are not gaps, and a
//! straight line with none.

use std::f64::consts::PI;

use pattern::Polyline;
use pattern::features::target_features;

fn circle(radius_m: f64, turns: f64, points: usize) -> Polyline {
    let pts = (0..=points)
        .map(|i| {
            let a = 2.0 * PI * turns * i as f64 / points as f64;
            [radius_m * a.cos(), radius_m * a.sin()]
        })
        .collect();
    Polyline::new(pts).unwrap()
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * b.abs()
}

#[test]
fn a_circle_has_its_radius_and_no_corner_or_gap() {
    // Sparse input (40 points a turn): the measure resamples, so it sees the circle.
    let f = target_features(&circle(3e-3, 1.0, 40), 1.7e-3);
    assert!(close(f.smallest_radius_m.unwrap(), 3e-3, 0.02), "{f:?}");
    assert_eq!(f.corners, 0, "{f:?}");
    // Opposite sides are a diameter apart but only π r along: a bend, not a gap.
    assert!(f.narrowest_gap_m.is_none(), "{f:?}");
}

#[test]
fn a_square_has_four_right_angle_corners_and_straight_sides() {
    let s = 10e-3;
    let sq = Polyline::new(vec![[0.0, 0.0], [s, 0.0], [s, s], [0.0, s], [0.0, 0.0]]).unwrap();
    let f = target_features(&sq, 1.0e-3);
    assert_eq!(
        f.corners, 3,
        "three corners inside the curve (it starts at the fourth): {f:?}"
    );
    assert!(close(f.sharpest_corner_rad, PI / 2.0, 0.01), "{f:?}");
    assert!(f.smallest_radius_m.is_none(), "straight sides: {f:?}");
    // Opposite sides are 10 mm apart with at least 10 mm of curve between.
    assert!(close(f.narrowest_gap_m.unwrap(), s, 0.01), "{f:?}");
}

#[test]
fn a_hairpin_and_hatching_have_their_widths_as_gaps() {
    // Down 20 mm, a semicircle of 0.75 mm radius, back up: 1.5 mm across.
    let w = 1.5e-3;
    let mut pts = vec![[0.0, 20e-3], [0.0, 0.0]];
    for i in 1..=16 {
        let a = PI - PI * i as f64 / 16.0;
        pts.push([w / 2.0 + w / 2.0 * a.cos(), -w / 2.0 * a.sin()]);
    }
    pts.push([w, 20e-3]);
    let f = target_features(&Polyline::new(pts).unwrap(), 1.7e-3);
    assert!(close(f.narrowest_gap_m.unwrap(), w, 0.01), "{f:?}");
    assert!(f.smallest_feature_m().unwrap() <= w * 1.01);

    // Hatching: five 10 mm lines 0.8 mm apart, joined at alternate ends.
    let pitch = 0.8e-3;
    let mut hatch = Vec::new();
    for k in 0..5 {
        let y = k as f64 * pitch;
        let (a, b) = if k % 2 == 0 {
            (0.0, 10e-3)
        } else {
            (10e-3, 0.0)
        };
        hatch.push([a, y]);
        hatch.push([b, y]);
    }
    let f = target_features(&Polyline::new(hatch).unwrap(), 1.0e-3);
    assert!(close(f.narrowest_gap_m.unwrap(), pitch, 0.01), "{f:?}");
}

#[test]
fn a_figure_eight_crossing_is_not_a_gap() {
    // Lemniscate of Gerono, 20 mm wide: it crosses itself at the centre at right angles.
    let pts = (0..=400)
        .map(|i| {
            let t = 2.0 * PI * i as f64 / 400.0;
            [10e-3 * t.sin(), 5e-3 * (2.0 * t).sin()]
        })
        .collect();
    let f = target_features(&Polyline::new(pts).unwrap(), 1.7e-3);
    // Its narrowest double normal is across a lobe (several mm), not the 0 of the crossing.
    assert!(f.narrowest_gap_m.unwrap() > 3e-3, "{f:?}");
    assert_eq!(f.corners, 0, "{f:?}");
}

#[test]
fn a_straight_line_has_no_feature() {
    let line = Polyline::new(vec![[0.0, 0.0], [0.05, 0.0]]).unwrap();
    let f = target_features(&line, 1.7e-3);
    assert!(f.smallest_feature_m().is_none(), "{f:?}");
    assert_eq!(f.corners, 0);
}

#[test]
fn a_long_curve_is_measured_on_a_bounded_number_of_points() {
    // 200 turns of a 2 mm circle (2.5 m of curve): resampled coarser than a quarter of the
    // scale, so the quadratic gap search stays bounded, and the radius is still right.
    let f = target_features(&circle(2e-3, 200.0, 200 * 64), 1.0e-3);
    assert!(f.spacing_m > 0.25e-3, "{f:?}");
    assert!(close(f.smallest_radius_m.unwrap(), 2e-3, 0.05), "{f:?}");
}

#[test]
fn a_retrace_off_by_rounding_is_a_reversal_not_a_gap() {
    // 30 mm out and back along the same line, the way back 10 nm to the side (the rounding of
    // single-precision input coordinates): a full-reversal corner, no gap and no bend.
    let pts = vec![[0.0, 0.0], [0.03, 0.0], [0.0, 1e-8]];
    let f = target_features(&Polyline::new(pts).unwrap(), 1.4e-3);
    assert!(f.narrowest_gap_m.is_none(), "{f:?}");
    assert!(f.smallest_radius_m.is_none(), "{f:?}");
    assert!(close(f.sharpest_corner_rad, PI, 0.01), "{f:?}");
    // A real gap a thousand times wider is still one.
    let pts = vec![[0.0, 0.0], [0.03, 0.0], [0.03, 1e-5], [0.0, 1e-5]];
    let f = target_features(&Polyline::new(pts).unwrap(), 1.4e-3);
    assert!(close(f.narrowest_gap_m.unwrap(), 1e-5, 0.01), "{f:?}");
}

#[test]
fn a_corner_between_two_samples_is_still_one_corner_and_no_bend() {
    // A 60° turn 10.1 mm along, at a spacing of 0.25 mm: resampled straight through, it would
    // fall between two samples and read as two 30° turns (no corner) and a 0.3 mm bend.
    let pts = vec![
        [0.0, 0.0],
        [10.1e-3, 0.0],
        [10.1e-3 + 5e-3, 5e-3 * 3f64.sqrt()],
    ];
    let f = target_features(&Polyline::new(pts).unwrap(), 1.0e-3);
    assert_eq!(f.corners, 1, "{f:?}");
    assert!(close(f.sharpest_corner_rad, PI / 3.0, 1e-6), "{f:?}");
    assert!(close(f.sharpest_corner_at_m, 10.1e-3, 1e-6), "{f:?}");
    assert!(f.smallest_radius_m.is_none(), "{f:?}");

    // A five-pointed star: ten corners (the first vertex is its start), straight sides.
    let star: Vec<[f64; 2]> = (0..=10)
        .map(|k| {
            let r = if k % 2 == 0 { 20e-3 } else { 8e-3 };
            let a = PI / 2.0 + PI * k as f64 / 5.0;
            [r * a.cos(), r * a.sin()]
        })
        .collect();
    let f = target_features(&Polyline::new(star).unwrap(), 1.4e-3);
    assert_eq!(f.corners, 9, "{f:?}");
    assert!(f.smallest_radius_m.is_none(), "{f:?}");
}

#[test]
fn the_sides_of_one_sharp_corner_are_a_corner_not_a_gap() {
    // A spike: 20 mm out, back at 10° to the way out. Its sides close to nothing at the tip;
    // that is the 170° corner, not a gap of a few micrometres.
    let back = 170f64.to_radians();
    let tip = [20e-3, 0.0];
    let pts = vec![
        [0.0, 0.0],
        tip,
        [tip[0] + 20e-3 * back.cos(), 20e-3 * back.sin()],
    ];
    let f = target_features(&Polyline::new(pts).unwrap(), 1.4e-3);
    assert!(f.narrowest_gap_m.is_none(), "{f:?}");
    assert_eq!(f.corners, 1, "{f:?}");
    assert!(close(f.sharpest_corner_rad, back, 1e-6), "{f:?}");
}

#[test]
fn a_stroke_laid_back_nearly_over_itself_is_a_retrace_not_a_gap() {
    // Out 5 mm at a slight angle to the way in, then straight back to the vertex (as a bridge
    // of the cursive preset does): near the vertex the return runs micrometres from the way in.
    let pts = vec![[-5e-3, 0.0], [0.0, 0.0], [5e-3, 2e-5], [0.0, 0.0]];
    let f = target_features(&Polyline::new(pts).unwrap(), 1.4e-3);
    assert!(f.narrowest_gap_m.is_none(), "{f:?}");
    assert!(close(f.sharpest_corner_rad, PI, 1e-3), "{f:?}");
}
