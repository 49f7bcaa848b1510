//! A target's smallest features at a given scale: the tightest smooth bend (radius of
//! curvature), the sharpest corner and the narrowest gap between parts of the curve that are far
//! apart along it. Printability advice compares them with the coil radius the thread lays at a
//! height (a thread coiling at radius R cannot write a loop or a cell smaller than R).
//!
//! Everything is measured on the curve resampled by arc length, each piece between two corner
//! vertices on its own so that a corner is always a sample (bridges included: the thread is
//! laid along them too), so the answer does not depend on how densely the input was sampled.
//! Offsets at the input's rounding (single-precision SVG coordinates) are not geometry.

use serde::{Deserialize, Serialize};

use crate::Polyline;

/// Most points the measures look at (the gap search is quadratic in them).
const MAX_POINTS: usize = 4000;
/// A turn this sharp between two short chords is a corner, not a bend, rad (45°).
pub const CORNER_TURN_RAD: f64 = std::f64::consts::FRAC_PI_4;
/// Two points form a gap when the curve between them is at least this many times longer
/// than their distance, times π/2: a hairpin of width g is π g / 2 long between its two sides,
/// a gentle bend is hardly longer than its chord. The 10% margin keeps bends out.
const GAP_ARC_RATIO: f64 = std::f64::consts::FRAC_PI_2 * 1.1;
/// The joining vector of a gap is square to the curve within this cosine (17°): the sampling
/// at a quarter of the scale leaves the nearest sample at most that far off square.
const DOUBLE_NORMAL_COS: f64 = 0.3;
/// Two sides within this cosine (2°) of parallel are a hairpin's, not a spike's.
const PARALLEL_SIDES_COS: f64 = 0.9994;
/// Parallel sides across one reversal closer than this share of the scale lie on one another:
/// a stroke laid back over itself (a bridge retracing it), not a hairpin.
const RETRACE_SCALE_SHARE: f64 = 0.01;
/// Offsets below this share of the resampling spacing are the input's rounding, not geometry
/// (with a floor of [`EXTENT_NOISE`] of the curve's extent): an SVG's coordinates are single
/// precision, so a bridge laid back along a stroke it retraces sits some 10 nm off it.
const SPACING_NOISE: f64 = 1e-3;
/// The same floor as a share of the bounding box's diagonal (f32 keeps 7 digits).
const EXTENT_NOISE: f64 = 1e-6;

/// The smallest features of a curve, seen at a scale.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TargetFeatures {
    /// The scale the curve was looked at: chords of this arc length measure the curvature, m.
    pub scale_m: f64,
    /// The spacing the curve was resampled at, m.
    pub spacing_m: f64,
    /// The smallest radius of curvature away from corners (the circle through three points
    /// `scale_m` apart along the curve), m; `None` on a straight curve.
    pub smallest_radius_m: Option<f64>,
    /// Where it is: arc length from the start, m.
    pub smallest_radius_at_m: f64,
    /// The sharpest corner's turning angle (0 straight on, π a full reversal), rad.
    pub sharpest_corner_rad: f64,
    /// Where it is, m along the curve.
    pub sharpest_corner_at_m: f64,
    /// Corners sharper than [`CORNER_TURN_RAD`].
    pub corners: usize,
    /// The narrowest gap between two parts of the curve far apart along it (across a hairpin,
    /// a loop, two neighbouring strokes), m; `None` when there is none.
    pub narrowest_gap_m: Option<f64>,
    /// Where its two ends are, m along the curve.
    pub narrowest_gap_at_m: [f64; 2],
}

impl TargetFeatures {
    /// The smallest feature: the smaller of the tightest smooth bend and the narrowest gap, m
    /// (`None` when the curve has neither).
    pub fn smallest_feature_m(&self) -> Option<f64> {
        match (self.smallest_radius_m, self.narrowest_gap_m) {
            (Some(r), Some(g)) => Some(r.min(g)),
            (r, g) => r.or(g),
        }
    }
}

/// Measure `curve`'s features at `scale_m` (> 0): resampled at a quarter of the scale, or
/// coarser where the curve is so long that more than 4000 points would be needed.
pub fn target_features(curve: &Polyline, scale_m: f64) -> TargetFeatures {
    let length = curve.length_m();
    let spacing = (scale_m / 4.0).max(length / MAX_POINTS as f64);
    let line = resampled_keeping_corners(curve, spacing);
    let points = &line.points_m;
    let arc = line.cumulative_m();
    let n = points.len();
    let bounds = line.bounds_m();
    let noise_m = (SPACING_NOISE * spacing)
        .max(EXTENT_NOISE * (bounds[2] - bounds[0]).hypot(bounds[3] - bounds[1]));

    // Corners: the turn between the two chords of one resampling step around each point,
    // kept where it is a local maximum above the corner threshold.
    let turn: Vec<f64> = (0..n)
        .map(|i| {
            if i == 0 || i + 1 >= n {
                0.0
            } else {
                turn_angle(points[i - 1], points[i], points[i + 1])
            }
        })
        .collect();
    let mut corner_at = Vec::new();
    for i in 1..n.saturating_sub(1) {
        if turn[i] > CORNER_TURN_RAD && turn[i] >= turn[i - 1] && turn[i] > turn[i + 1] {
            corner_at.push(i);
        }
    }
    let (sharpest_corner_rad, sharpest_corner_at_m) = corner_at
        .iter()
        .map(|&i| (turn[i], arc[i]))
        .fold((0.0, 0.0), |best, c| if c.0 > best.0 { c } else { best });

    // Bends: the circle through the points `scale` before and after, away from corners (a
    // corner is always tighter than the scale; it is reported as a corner).
    let k = ((scale_m / spacing).round() as usize).max(1);
    let near_corner = |i: usize| {
        corner_at
            .iter()
            .any(|&c| (arc[c] - arc[i]).abs() <= scale_m + spacing)
    };
    let mut smallest_radius_m = f64::INFINITY;
    let mut smallest_radius_at_m = 0.0;
    for i in k..n.saturating_sub(k) {
        if near_corner(i) {
            continue;
        }
        let r = circumradius(points[i - k], points[i], points[i + k]);
        // Straight within the input's rounding: the arc's sagitta over its chord is noise.
        let chord = distance(points[i - k], points[i + k]);
        if chord * chord / (8.0 * r) <= noise_m {
            continue;
        }
        if r < smallest_radius_m {
            smallest_radius_m = r;
            smallest_radius_at_m = arc[i];
        }
    }

    // Gaps: the shortest double normal between two parts of the curve with much more curve
    // between them than distance. From each point to the nearest point of each segment; the
    // joining vector must also be square to the curve at the point (within DOUBLE_NORMAL_COS),
    // which leaves crossings out: across a crossing at angle α the nearest points join along
    // one branch, at cos α' = sin α to it. Nor are the two sides of one corner a gap when they
    // meet at an angle: near the tip of a spike they close to nothing, and the spike is
    // reported as the corner it is (a V's sides can only pass the arc ratio when it turns by
    // more than 110°, past the sharp corners advice warns about), or when they lie on one
    // another (a retrace). Across a U of two corners, or a hairpin of parallel sides narrower
    // than the sampling but not on one another (hatching), the sides are a gap.
    let corner_arcs: Vec<f64> = corner_at.iter().map(|&c| arc[c]).collect();
    let one_corner_between = |a: f64, b: f64, wraps: bool| {
        let (lo, hi) = (a.min(b), a.max(b));
        let inside = corner_arcs.iter().filter(|&&c| lo < c && c < hi).count();
        let between = if wraps {
            corner_arcs.len() - inside
        } else {
            inside
        };
        between == 1
    };
    let closed = n > 2 && distance(points[0], points[n - 1]) <= spacing;
    let tangent: Vec<[f64; 2]> = (0..n)
        .map(|i| {
            let (a, b) = (points[i.saturating_sub(1)], points[(i + 1).min(n - 1)]);
            let len = distance(a, b).max(f64::MIN_POSITIVE);
            [(b[0] - a[0]) / len, (b[1] - a[1]) / len]
        })
        .collect();
    let mut narrowest_gap_m = f64::INFINITY;
    let mut narrowest_gap_at_m = [0.0, 0.0];
    for i in 0..n {
        let p = points[i];
        for j in 0..n.saturating_sub(1) {
            let (a, b) = (points[j], points[j + 1]);
            let seg = [b[0] - a[0], b[1] - a[1]];
            let seg_len2 = seg[0] * seg[0] + seg[1] * seg[1];
            if seg_len2 == 0.0 {
                continue;
            }
            // Only feet inside the segment: a double normal is square to this side too (an
            // end point's nearest neighbour is found square on the next segment).
            let u = ((p[0] - a[0]) * seg[0] + (p[1] - a[1]) * seg[1]) / seg_len2;
            if !(0.0..=1.0).contains(&u) {
                continue;
            }
            let foot = [a[0] + u * seg[0], a[1] + u * seg[1]];
            let d = distance(p, foot);
            // Points on the other branch itself (a crossing through a sample, a retrace) have
            // no direction between them; a retrace shows as a full-reversal corner instead.
            if d >= narrowest_gap_m || d <= noise_m {
                continue;
            }
            let foot_arc = arc[j] + u * (arc[j + 1] - arc[j]);
            let mut along = (foot_arc - arc[i]).abs();
            let wraps = closed && length - along < along;
            if wraps {
                along = length - along;
            }
            let v = [(foot[0] - p[0]) / d, (foot[1] - p[1]) / d];
            let cos_at_point = (v[0] * tangent[i][0] + v[1] * tangent[i][1]).abs();
            if along < GAP_ARC_RATIO * d || cos_at_point > DOUBLE_NORMAL_COS {
                continue;
            }
            // The sides of a spike meet at an angle; those of a hairpin narrower than the
            // sampling (hatching, one 180° corner at this scale) run parallel, a gap. Checked
            // last: it counts corners, the other tests are a few products.
            let cos_sides = (tangent[i][0] * seg[0] + tangent[i][1] * seg[1]) / seg_len2.sqrt();
            let sides_parallel = cos_sides.abs() >= PARALLEL_SIDES_COS;
            let retrace = d < RETRACE_SCALE_SHARE * scale_m;
            if (retrace || !sides_parallel) && one_corner_between(arc[i], foot_arc, wraps) {
                continue;
            }
            narrowest_gap_m = d;
            narrowest_gap_at_m = [arc[i].min(foot_arc), arc[i].max(foot_arc)];
        }
    }

    TargetFeatures {
        scale_m,
        spacing_m: spacing,
        smallest_radius_m: smallest_radius_m.is_finite().then_some(smallest_radius_m),
        smallest_radius_at_m,
        sharpest_corner_rad,
        sharpest_corner_at_m,
        corners: corner_at.len(),
        narrowest_gap_m: narrowest_gap_m.is_finite().then_some(narrowest_gap_m),
        narrowest_gap_at_m,
    }
}

/// `curve` resampled at about `spacing`, each piece between two of its corner vertices on its
/// own, so that every corner is a sample. Resampled straight through, a corner between two
/// samples would split its turn between them: a 72° star point reads as two 36° turns, below
/// the corner threshold, and then as a bend of about the spacing's radius. A corner vertex here
/// turns by more than [`CORNER_TURN_RAD`] between two segments each at least half the spacing
/// long (shorter ones are a flattened curve's own, or rounding).
fn resampled_keeping_corners(curve: &Polyline, spacing: f64) -> Polyline {
    let input = &curve.points_m;
    let arc = curve.cumulative_m();
    let mut cuts = vec![0.0];
    for i in 1..input.len().saturating_sub(1) {
        let long_sides =
            arc[i] - arc[i - 1] >= 0.5 * spacing && arc[i + 1] - arc[i] >= 0.5 * spacing;
        if long_sides && turn_angle(input[i - 1], input[i], input[i + 1]) > CORNER_TURN_RAD {
            cuts.push(arc[i]);
        }
    }
    cuts.push(curve.length_m());
    let mut points = vec![input[0]];
    for piece in cuts.windows(2) {
        let (from, to) = (piece[0], piece[1]);
        let steps = (((to - from) / spacing).ceil() as usize).max(1);
        for k in 1..=steps {
            points.push(curve.point_at_m(from + (to - from) * k as f64 / steps as f64));
        }
    }
    Polyline::new(points).unwrap_or_else(|_| curve.resampled(spacing))
}

fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (b[0] - a[0]).hypot(b[1] - a[1])
}

/// The angle between the chords a→b and b→c, rad (0 when they are in line or degenerate).
fn turn_angle(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    let u = [b[0] - a[0], b[1] - a[1]];
    let v = [c[0] - b[0], c[1] - b[1]];
    let cross = u[0] * v[1] - u[1] * v[0];
    let dot = u[0] * v[0] + u[1] * v[1];
    if cross == 0.0 && dot == 0.0 {
        0.0
    } else {
        cross.atan2(dot).abs()
    }
}

/// The radius of the circle through three points (infinite when they are in line).
fn circumradius(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    let (ab, bc, ca) = (distance(a, b), distance(b, c), distance(c, a));
    let twice_area = ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])).abs();
    if twice_area <= f64::EPSILON * (ab * bc).max(f64::MIN_POSITIVE) {
        f64::INFINITY
    } else {
        ab * bc * ca / (2.0 * twice_area)
    }
}
