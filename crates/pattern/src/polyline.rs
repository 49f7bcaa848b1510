//! [`Polyline`]: an ordered 2D curve in metres with cached cumulative arc length, so that
//! `point_at_m` (called every control step by the trainer) is a binary search, not a walk.

use crate::PatternError;
use serde::{Deserialize, Serialize};

/// An arc-length polyline in metres. `bridge[i]` is true when segment i (points i..i+1) is a
/// bridge inserted to join two strokes (metrics may leave bridges out; the browser draws them
/// dashed).
///
/// The fields are public for reading; build a changed curve with [`Polyline::new`] or
/// [`Polyline::with_bridges`] so that the arc-length cache stays right.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RawPolyline")]
pub struct Polyline {
    /// Vertices, metres.
    pub points_m: Vec<[f64; 2]>,
    /// One flag per segment (`points_m.len() - 1` entries).
    pub bridge: Vec<bool>,
    /// Cumulative arc length at each vertex, `cumulative_m[0] == 0`.
    #[serde(skip)]
    cumulative_m: Vec<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPolyline {
    points_m: Vec<[f64; 2]>,
    #[serde(default)]
    bridge: Option<Vec<bool>>,
}

impl TryFrom<RawPolyline> for Polyline {
    type Error = PatternError;
    fn try_from(raw: RawPolyline) -> Result<Self, PatternError> {
        match raw.bridge {
            Some(b) => Polyline::with_bridges(raw.points_m, b),
            None => Polyline::new(raw.points_m),
        }
    }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    // not hypot: libm's is several times slower, and metre-scale values cannot overflow
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    (dx * dx + dy * dy).sqrt()
}

fn lerp(a: [f64; 2], b: [f64; 2], t: f64) -> [f64; 2] {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t]
}

impl Polyline {
    /// A polyline with no bridges. Refuses fewer than 2 points and non-finite coordinates;
    /// zero-length curves (all points equal) are allowed here (a print that has not moved yet),
    /// target normalisation refuses them.
    pub fn new(points_m: Vec<[f64; 2]>) -> Result<Self, PatternError> {
        let n = points_m.len();
        Self::with_bridges(points_m, vec![false; n.saturating_sub(1)])
    }

    /// A polyline with explicit bridge flags (`bridge.len() == points_m.len() - 1`).
    pub fn with_bridges(points_m: Vec<[f64; 2]>, bridge: Vec<bool>) -> Result<Self, PatternError> {
        if points_m.len() < 2 {
            return Err(PatternError::TooFewPoints {
                field: "points_m".into(),
                count: points_m.len(),
            });
        }
        if let Some(i) = points_m
            .iter()
            .position(|p| !p[0].is_finite() || !p[1].is_finite())
        {
            return Err(PatternError::NonFinite {
                field: format!("points_m[{i}]"),
            });
        }
        if bridge.len() != points_m.len() - 1 {
            return Err(PatternError::invalid(
                "bridge",
                format!(
                    "needs one flag per segment: {} flags for {} points",
                    bridge.len(),
                    points_m.len()
                ),
            ));
        }
        let mut cumulative_m = Vec::with_capacity(points_m.len());
        let mut s = 0.0;
        cumulative_m.push(0.0);
        for w in points_m.windows(2) {
            s += dist(w[0], w[1]);
            cumulative_m.push(s);
        }
        if !s.is_finite() {
            return Err(PatternError::NonFinite {
                field: "points_m (length overflows)".into(),
            });
        }
        Ok(Polyline {
            points_m,
            bridge,
            cumulative_m,
        })
    }

    /// Number of vertices.
    pub fn len(&self) -> usize {
        self.points_m.len()
    }

    /// Never true (a polyline has at least 2 points); here for clippy's `len_without_is_empty`.
    pub fn is_empty(&self) -> bool {
        self.points_m.is_empty()
    }

    /// Total arc length, metres.
    pub fn length_m(&self) -> f64 {
        *self.cumulative_m.last().unwrap_or(&0.0)
    }

    /// Cumulative arc length at each vertex.
    pub fn cumulative_m(&self) -> &[f64] {
        &self.cumulative_m
    }

    /// Arc length of the bridge segments only.
    pub fn bridge_length_m(&self) -> f64 {
        self.bridge
            .iter()
            .enumerate()
            .filter(|(_, b)| **b)
            .map(|(i, _)| self.cumulative_m[i + 1] - self.cumulative_m[i])
            .sum()
    }

    /// Index of the segment that holds arc length `s_m` (clamped), and the fraction along it.
    pub fn locate(&self, s_m: f64) -> (usize, f64) {
        let last_seg = self.points_m.len() - 2;
        let s = if s_m.is_nan() {
            0.0
        } else {
            s_m.clamp(0.0, self.length_m())
        };
        // First vertex with cumulative > s, minus one: the segment [i, i+1] with c[i] <= s.
        let i = self
            .cumulative_m
            .partition_point(|&c| c <= s)
            .saturating_sub(1)
            .min(last_seg);
        let seg_len = self.cumulative_m[i + 1] - self.cumulative_m[i];
        let t = if seg_len > 0.0 {
            ((s - self.cumulative_m[i]) / seg_len).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (i, t)
    }

    /// The point at arc length `s_m` from the start, linearly interpolated; `s_m` is clamped to
    /// `[0, length]` (NaN reads as 0). O(log n).
    pub fn point_at_m(&self, s_m: f64) -> [f64; 2] {
        let (i, t) = self.locate(s_m);
        lerp(self.points_m[i], self.points_m[i + 1], t)
    }

    /// Unit tangent at arc length `s_m` (of the segment holding it; zero-length segments are
    /// skipped forward, then backward). `[1, 0]` for a zero-length curve.
    pub fn tangent_at_m(&self, s_m: f64) -> [f64; 2] {
        let (i, _) = self.locate(s_m);
        let seg = |k: usize| {
            let a = self.points_m[k];
            let b = self.points_m[k + 1];
            let d = dist(a, b);
            (d > 0.0).then(|| [(b[0] - a[0]) / d, (b[1] - a[1]) / d])
        };
        (i..self.points_m.len() - 1)
            .find_map(seg)
            .or_else(|| (0..i).rev().find_map(seg))
            .unwrap_or([1.0, 0.0])
    }

    /// Whether the segment holding arc length `s_m` is a bridge.
    pub fn is_bridge_at_m(&self, s_m: f64) -> bool {
        self.bridge[self.locate(s_m).0]
    }

    /// Resampled at equal arc-length spacing (the last interval may be shorter; both ends are
    /// kept). A segment of the result is a bridge when its midpoint lies on a bridge. A
    /// non-positive or non-finite spacing, or a zero-length curve, returns a copy.
    pub fn resampled(&self, spacing_m: f64) -> Polyline {
        let length = self.length_m();
        if !(spacing_m > 0.0) || !spacing_m.is_finite() || length == 0.0 {
            return self.clone();
        }
        // Guard against absurd counts (spacing tiny compared with length): callers bound
        // vertices before resampling, this only keeps a bad call from exhausting memory.
        let segments = ((length / spacing_m).ceil() as usize).clamp(1, 50_000_000);
        self.resampled_count(segments + 1)
            .unwrap_or_else(|| self.clone())
    }

    /// Resampled to exactly `count >= 2` points at equal arc-length spacing; `None` if
    /// `count < 2`.
    pub fn resampled_count(&self, count: usize) -> Option<Polyline> {
        if count < 2 {
            return None;
        }
        let length = self.length_m();
        let step = length / (count - 1) as f64;
        let points: Vec<[f64; 2]> = (0..count)
            .map(|k| {
                if k == count - 1 {
                    *self.points_m.last().expect("len >= 2")
                } else {
                    self.point_at_m(k as f64 * step)
                }
            })
            .collect();
        let bridge = (0..count - 1)
            .map(|k| self.is_bridge_at_m((k as f64 + 0.5) * step))
            .collect();
        Polyline::with_bridges(points, bridge).ok()
    }

    /// Equally spaced arc-length samples of the curve over `[0, length_m]` at step `step_m`
    /// (the points at S = 0, h, 2h, ... <= length).
    pub fn sample_uniform(&self, step_m: f64, length_m: f64) -> Vec<[f64; 2]> {
        if !(step_m > 0.0) || !(length_m >= 0.0) {
            return vec![self.points_m[0]];
        }
        let n = (length_m / step_m + 1e-9).floor() as usize + 1;
        (0..n).map(|k| self.point_at_m(k as f64 * step_m)).collect()
    }

    /// Every point moved by `d`.
    pub fn translated(&self, d: [f64; 2]) -> Polyline {
        self.map_points(|p| [p[0] + d[0], p[1] + d[1]])
    }

    /// Rotated by `angle_rad` (counter-clockwise) about the origin.
    pub fn rotated(&self, angle_rad: f64) -> Polyline {
        let (s, c) = angle_rad.sin_cos();
        self.map_points(|p| [c * p[0] - s * p[1], s * p[0] + c * p[1]])
    }

    /// Scaled by `factor` about the origin.
    pub fn scaled(&self, factor: f64) -> Polyline {
        self.map_points(|p| [p[0] * factor, p[1] * factor])
    }

    /// The same curve traversed backwards.
    pub fn reversed(&self) -> Polyline {
        let mut pts = self.points_m.clone();
        pts.reverse();
        let mut br = self.bridge.clone();
        br.reverse();
        Polyline::with_bridges(pts, br).expect("reversal keeps validity")
    }

    /// Axis-aligned bounding box `[min_x, min_y, max_x, max_y]`.
    pub fn bounds_m(&self) -> [f64; 4] {
        self.points_m.iter().fold(
            [
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ],
            |b, p| {
                [
                    b[0].min(p[0]),
                    b[1].min(p[1]),
                    b[2].max(p[0]),
                    b[3].max(p[1]),
                ]
            },
        )
    }

    /// Consecutive repeated points removed (within `tolerance_m`); the bridge flag of a merged
    /// run of segments is kept from the segment that survives. Returns a copy when fewer than
    /// two distinct points would remain.
    pub fn deduplicated(&self, tolerance_m: f64) -> Polyline {
        let mut pts = vec![self.points_m[0]];
        let mut br: Vec<bool> = Vec::new();
        for (i, &p) in self.points_m.iter().enumerate().skip(1) {
            if dist(*pts.last().expect("non-empty"), p) > tolerance_m {
                pts.push(p);
                br.push(self.bridge[i - 1]);
            }
        }
        if pts.len() < 2 {
            return self.clone();
        }
        Polyline::with_bridges(pts, br).expect("subset of a valid polyline")
    }

    fn map_points(&self, f: impl Fn([f64; 2]) -> [f64; 2]) -> Polyline {
        let pts: Vec<[f64; 2]> = self.points_m.iter().map(|&p| f(p)).collect();
        Polyline::with_bridges(pts, self.bridge.clone()).unwrap_or_else(|_| self.clone())
    }
}

/// A forward-only reader of [`Polyline::point_at_m`] for non-decreasing arc lengths: amortised
/// O(1) per query instead of a binary search.
#[derive(Debug, Clone)]
pub struct Cursor<'a> {
    line: &'a Polyline,
    segment: usize,
}

impl<'a> Cursor<'a> {
    /// A cursor at the start of `line`.
    pub fn new(line: &'a Polyline) -> Self {
        Cursor { line, segment: 0 }
    }

    /// The point at `s_m` (clamped). Queries must not decrease; if one does, this falls back to
    /// a binary search.
    pub fn point_at_m(&mut self, s_m: f64) -> [f64; 2] {
        let c = &self.line.cumulative_m;
        let last_seg = c.len() - 2;
        let s = s_m.clamp(0.0, self.line.length_m());
        if s < c[self.segment] {
            self.segment = self.line.locate(s).0;
        }
        while self.segment < last_seg && c[self.segment + 1] <= s {
            self.segment += 1;
        }
        let i = self.segment;
        let seg_len = c[i + 1] - c[i];
        let t = if seg_len > 0.0 {
            ((s - c[i]) / seg_len).clamp(0.0, 1.0)
        } else {
            0.0
        };
        lerp(self.line.points_m[i], self.line.points_m[i + 1], t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn point_at_interpolates_and_clamps() {
        let p = Polyline::new(vec![[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]]).unwrap();
        assert_eq!(p.length_m(), 3.0);
        assert_eq!(p.point_at_m(0.5), [0.5, 0.0]);
        assert_eq!(p.point_at_m(2.0), [1.0, 1.0]);
        assert_eq!(p.point_at_m(-1.0), [0.0, 0.0]);
        assert_eq!(p.point_at_m(10.0), [1.0, 2.0]);
        assert_eq!(p.tangent_at_m(2.0), [0.0, 1.0]);
        let mut c = Cursor::new(&p);
        for k in 0..=30 {
            let s = k as f64 * 0.1;
            assert_eq!(c.point_at_m(s), p.point_at_m(s));
        }
    }

    #[test]
    fn new_refuses_bad_input() {
        assert!(matches!(
            Polyline::new(vec![[0.0, 0.0]]),
            Err(PatternError::TooFewPoints { .. })
        ));
        assert!(matches!(
            Polyline::new(vec![[0.0, 0.0], [f64::NAN, 1.0]]),
            Err(PatternError::NonFinite { .. })
        ));
    }

    #[test]
    fn resampled_has_equal_spacing_and_keeps_ends() {
        let p = Polyline::new(vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]).unwrap();
        let r = p.resampled(0.3);
        assert_eq!(r.points_m[0], [0.0, 0.0]);
        assert_eq!(*r.points_m.last().unwrap(), [1.0, 1.0]);
        let c = r.cumulative_m();
        let d0 = c[1] - c[0];
        assert!(d0 <= 0.3 + 1e-12);
        for w in r.points_m.windows(2) {
            // chords never exceed the spacing; they are shorter only across the corner.
            assert!(dist(w[0], w[1]) <= d0 + 1e-12);
        }
    }

    #[test]
    fn serde_round_trip_rebuilds_cache() {
        let p = Polyline::with_bridges(vec![[0.0, 0.0], [3.0, 4.0], [3.0, 5.0]], vec![false, true])
            .unwrap();
        let j = serde_json::to_string(&p).unwrap();
        let q: Polyline = serde_json::from_str(&j).unwrap();
        assert_eq!(q.length_m(), 6.0);
        assert_eq!(q.bridge_length_m(), 1.0);
        let bad: Result<Polyline, _> = serde_json::from_str(r#"{"points_m":[[0,0]]}"#);
        assert!(bad.is_err());
    }
}
