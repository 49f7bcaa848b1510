//! Hausdorff and Fréchet distances between two polylines as given: every point of every segment
//! counts, not only the vertices or a resampling, so the figures do not depend on how densely
//! either curve is sampled. Both are computed to a relative tolerance of [`DISTANCE_REL_TOL`]
//! (1e-4, far inside the 0.5 % the metrics promise):
//!
//! - **Hausdorff**: the directed distance sup_{p∈A} d(p, B) is found by branch and bound over
//!   A's segments. d(·, B) is 1-Lipschitz, so on a piece of length L whose ends are at distances
//!   f0 and f1 it is at most (f0 + f1 + L)/2; pieces whose bound cannot beat the best value found
//!   are dropped, the others halved. d(p, B) itself is exact: the nearest segment of B from an
//!   R-tree (`rstar`).
//! - **Fréchet** (continuous): Alt and Godau's decision procedure over the free space of the two
//!   polylines (reachable intervals on the cell boundaries, propagated row by row and only over
//!   the band of reachable cells), inside a bisection that starts from the lower bound
//!   max(Hausdorff, end-point distances). The result is the smallest ε found feasible, at most
//!   [`DISTANCE_REL_TOL`] above the true distance.
//!
//! Hand-written: no maintained crate computes either on polylines (the `geo` crate's Fréchet is
//! the discrete one on vertices, its Hausdorff is vertex-based).

use rstar::RTree;
use rstar::primitives::Line;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Relative tolerance of both distances.
pub const DISTANCE_REL_TOL: f64 = 1e-4;

fn dist(p: [f64; 2], q: [f64; 2]) -> f64 {
    (p[0] - q[0]).hypot(p[1] - q[1])
}

fn lerp(a: [f64; 2], b: [f64; 2], t: f64) -> [f64; 2] {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t]
}

/// Exact distance from points to a polyline (its segments in an R-tree).
struct Nearest {
    tree: RTree<Line<[f64; 2]>>,
    single: Option<[f64; 2]>,
}

impl Nearest {
    fn new(points: &[[f64; 2]]) -> Self {
        let lines: Vec<_> = points.windows(2).map(|w| Line::new(w[0], w[1])).collect();
        Nearest {
            single: if lines.is_empty() {
                points.first().copied()
            } else {
                None
            },
            tree: RTree::bulk_load(lines),
        }
    }

    /// The distance from `p` to the polyline and the segment that attains it.
    fn nearest(&self, p: [f64; 2]) -> (f64, [[f64; 2]; 2]) {
        if let Some(q) = self.single {
            return (dist(p, q), [q, q]);
        }
        match self.tree.nearest_neighbor(p) {
            Some(line) => {
                let segment = [line.from, line.to];
                (point_segment_distance(p, segment), segment)
            }
            None => (f64::INFINITY, [p, p]),
        }
    }
}

/// Distance from `p` to segment a–b: to an end where the foot falls outside, else to the line
/// (a cross product), so that points on the segment are at distance 0 up to rounding of p.
fn point_segment_distance(p: [f64; 2], [a, b]: [[f64; 2]; 2]) -> f64 {
    let ab = [b[0] - a[0], b[1] - a[1]];
    let ap = [p[0] - a[0], p[1] - a[1]];
    let l2 = ab[0] * ab[0] + ab[1] * ab[1];
    let along = ap[0] * ab[0] + ap[1] * ab[1];
    if l2 <= 0.0 || along <= 0.0 {
        dist(p, a)
    } else if along >= l2 {
        dist(p, b)
    } else {
        (ab[0] * ap[1] - ab[1] * ap[0]).abs() / l2.sqrt()
    }
}

/// A piece a→b of a segment of A, the distance to B at its ends with the segments of B that
/// attain it, and an upper bound of the distance to B inside.
struct Piece {
    upper: f64,
    a: [f64; 2],
    b: [f64; 2],
    fa: (f64, [[f64; 2]; 2]),
    fb: (f64, [[f64; 2]; 2]),
}

impl Piece {
    /// Two bounds, the smaller kept: d(·, B) is 1-Lipschitz, so at most (f_a + f_b + L)/2; and
    /// it is at most the distance to either end's nearest segment, which is convex along the
    /// piece, so at most that distance's larger end value. The second is exact when both ends
    /// share their nearest segment.
    fn new(a: [f64; 2], b: [f64; 2], fa: (f64, [[f64; 2]; 2]), fb: (f64, [[f64; 2]; 2])) -> Self {
        let lipschitz = 0.5 * (fa.0 + fb.0 + dist(a, b));
        let via_a = fa.0.max(point_segment_distance(b, fa.1));
        let via_b = fb.0.max(point_segment_distance(a, fb.1));
        Piece {
            upper: lipschitz.min(via_a).min(via_b),
            a,
            b,
            fa,
            fb,
        }
    }
}

impl PartialEq for Piece {
    fn eq(&self, other: &Self) -> bool {
        self.upper == other.upper
    }
}
impl Eq for Piece {}
impl PartialOrd for Piece {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Piece {
    fn cmp(&self, other: &Self) -> Ordering {
        self.upper.total_cmp(&other.upper)
    }
}

/// sup over the points p of polyline `from` of the distance from p to polyline `to`, within
/// [`DISTANCE_REL_TOL`] (relative) or `abs_tol_m`, whichever is larger; never above the truth.
pub fn directed_hausdorff_polyline(from: &[[f64; 2]], to: &[[f64; 2]], abs_tol_m: f64) -> f64 {
    if from.is_empty() || to.is_empty() {
        return 0.0;
    }
    let nearest = Nearest::new(to);
    let vertex_distance: Vec<_> = from.iter().map(|&p| nearest.nearest(p)).collect();
    let mut best = vertex_distance.iter().map(|f| f.0).fold(0.0, f64::max);
    let mut heap: BinaryHeap<Piece> = from
        .windows(2)
        .zip(vertex_distance.windows(2))
        .map(|(w, f)| Piece::new(w[0], w[1], f[0], f[1]))
        .collect();
    while let Some(piece) = heap.pop() {
        if piece.upper <= best + (DISTANCE_REL_TOL * best).max(abs_tol_m) {
            break; // the largest bound left cannot beat `best` by more than the tolerance
        }
        let mid = lerp(piece.a, piece.b, 0.5);
        let fm = nearest.nearest(mid);
        best = best.max(fm.0);
        heap.push(Piece::new(piece.a, mid, piece.fa, fm));
        heap.push(Piece::new(mid, piece.b, fm, piece.fb));
    }
    best
}

/// Hausdorff distance between two polylines (every point of both), within [`DISTANCE_REL_TOL`].
/// A value below [`ROUNDING_REL`] of the curves' extent is rounding (the midpoint of a segment
/// is not exactly on it in floating point) and is reported as 0.
pub fn hausdorff_polyline(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    let extent = scale(a, b);
    let abs_tol = 1e-9 * extent;
    let h =
        directed_hausdorff_polyline(a, b, abs_tol).max(directed_hausdorff_polyline(b, a, abs_tol));
    if h <= ROUNDING_REL * extent { 0.0 } else { h }
}

/// Distances below this fraction of the curves' extent are rounding.
pub const ROUNDING_REL: f64 = 1e-12;

/// A length scale of the pair (their joint bounding-box diagonal), for absolute floors.
fn scale(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in a.iter().chain(b) {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let d = (hi[0] - lo[0]).hypot(hi[1] - lo[1]);
    if d.is_finite() && d > 0.0 { d } else { 1.0 }
}

/// Parameters t ∈ [0, 1] of segment p0→p1 within `eps` of `c`, or None. Computed from the
/// foot of the perpendicular and the distance to the line (a cross product), not from the
/// quadratic's discriminant, which cancels catastrophically for points on the segment.
fn free_interval(p0: [f64; 2], p1: [f64; 2], c: [f64; 2], eps: f64) -> Option<(f64, f64)> {
    let d = [p1[0] - p0[0], p1[1] - p0[1]];
    let w = [c[0] - p0[0], c[1] - p0[1]];
    let a = d[0] * d[0] + d[1] * d[1];
    if a <= 0.0 {
        return (dist(p0, c) <= eps).then_some((0.0, 1.0));
    }
    let cross = d[0] * w[1] - d[1] * w[0];
    let line_distance2 = cross * cross / a;
    let slack = eps * eps - line_distance2;
    if slack < 0.0 {
        return None;
    }
    let foot = (d[0] * w[0] + d[1] * w[1]) / a;
    let half = (slack / a).sqrt();
    let lo = (foot - half).max(0.0);
    let hi = (foot + half).min(1.0);
    (lo <= hi).then_some((lo, hi))
}

/// How far a boundary chain's interval may miss its end (0 or 1) and still continue: rounding
/// at a vertex exactly `eps` away.
const CHAIN_SLACK: f64 = 1e-12;

/// Whether the Fréchet distance of `a` and `b` (both with ≥ 2 vertices) is at most `eps`.
fn frechet_at_most(a: &[[f64; 2]], b: &[[f64; 2]], eps: f64) -> bool {
    let (p, q) = (a.len() - 1, b.len() - 1); // segments
    if dist(a[0], b[0]) > eps || dist(a[p], b[q]) > eps {
        return false;
    }
    // lr[j]: reachable part of the left boundary of cell (i, j) (vertex a_i against segment
    // b_j b_{j+1}), for the current row i. Row 0's left edge is reachable from the origin only
    // as one chain.
    let mut lr: Vec<Option<(f64, f64)>> = vec![None; q];
    let mut next: Vec<Option<(f64, f64)>> = vec![None; q];
    for j in 0..q {
        let free = free_interval(b[j], b[j + 1], a[0], eps);
        let chained = j == 0 || lr[j - 1].is_some_and(|(_, hi)| hi >= 1.0 - CHAIN_SLACK);
        match free {
            Some((lo, hi)) if chained && lo <= CHAIN_SLACK => lr[j] = Some((0.0, hi)),
            _ => break,
        }
    }
    let (mut band_lo, mut band_hi) = (0usize, lr.iter().take_while(|x| x.is_some()).count());
    // br: reachable part of the bottom boundary of cell (i, 0) (vertex b_0 against a_i a_{i+1}).
    let mut bottom_chain = true;
    for i in 0..p {
        let mut br = if bottom_chain {
            match free_interval(a[i], a[i + 1], b[0], eps) {
                Some((lo, hi)) if lo <= CHAIN_SLACK => {
                    bottom_chain = hi >= 1.0 - CHAIN_SLACK;
                    Some((0.0, hi))
                }
                _ => {
                    bottom_chain = false;
                    None
                }
            }
        } else {
            None
        };
        let start = if br.is_some() { 0 } else { band_lo };
        let (mut new_lo, mut new_hi) = (usize::MAX, 0usize);
        let mut j = start;
        while j < q {
            let left = if j < band_hi { lr[j] } else { None };
            if left.is_none() && br.is_none() && j >= band_hi {
                break; // nothing reachable enters this cell or any to its right
            }
            // right boundary of cell (i, j): vertex a_{i+1} against segment b_j b_{j+1}
            let right = if left.is_none() && br.is_none() {
                None
            } else {
                free_interval(b[j], b[j + 1], a[i + 1], eps).and_then(|(lo, hi)| {
                    if br.is_some() {
                        Some((lo, hi))
                    } else {
                        let from = left.map_or(1.0, |(l, _)| l);
                        (lo.max(from) <= hi).then_some((lo.max(from), hi))
                    }
                })
            };
            // top boundary of cell (i, j): vertex b_{j+1} against segment a_i a_{i+1}
            let top = if left.is_none() && br.is_none() {
                None
            } else {
                free_interval(a[i], a[i + 1], b[j + 1], eps).and_then(|(lo, hi)| {
                    if left.is_some() {
                        Some((lo, hi))
                    } else {
                        let from = br.map_or(1.0, |(l, _)| l);
                        (lo.max(from) <= hi).then_some((lo.max(from), hi))
                    }
                })
            };
            next[j] = right;
            if right.is_some() {
                new_lo = new_lo.min(j);
                new_hi = new_hi.max(j + 1);
            }
            if i + 1 == p && j + 1 == q {
                // the far corner: reached through the last cell's right or top boundary
                let reaches =
                    |x: Option<(f64, f64)>| x.is_some_and(|(_, hi)| hi >= 1.0 - CHAIN_SLACK);
                return reaches(right) || reaches(top);
            }
            br = top;
            j += 1;
        }
        if i + 1 == p {
            return false; // the last row never reached the last column
        }
        // clear the old band and swap in the new one
        for cell in lr.iter_mut().take(band_hi).skip(band_lo) {
            *cell = None;
        }
        std::mem::swap(&mut lr, &mut next);
        if new_lo == usize::MAX {
            if !bottom_chain {
                return false;
            }
            (band_lo, band_hi) = (0, 0);
        } else {
            (band_lo, band_hi) = (new_lo, new_hi);
        }
    }
    false
}

/// Continuous Fréchet distance between two polylines, within [`DISTANCE_REL_TOL`] above the
/// true value. `hausdorff_m` (their Hausdorff distance, a lower bound) seeds the search; pass
/// 0 when it is not known.
pub fn frechet_polyline(a: &[[f64; 2]], b: &[[f64; 2]], hausdorff_m: f64) -> f64 {
    if a.is_empty() || b.is_empty() {
        return 0.0;
    }
    // A single vertex is a degenerate segment.
    let a2: Vec<[f64; 2]>;
    let a = if a.len() == 1 {
        a2 = vec![a[0], a[0]];
        &a2[..]
    } else {
        a
    };
    let b2: Vec<[f64; 2]>;
    let b = if b.len() == 1 {
        b2 = vec![b[0], b[0]];
        &b2[..]
    } else {
        b
    };
    let floor = ROUNDING_REL * scale(a, b);
    let mut lo = hausdorff_m
        .max(dist(a[0], b[0]))
        .max(dist(a[a.len() - 1], b[b.len() - 1]));
    if frechet_at_most(a, b, lo * (1.0 + 1e-12) + floor) {
        return lo;
    }
    let mut hi = (2.0 * lo).max(floor * 2.0);
    while !frechet_at_most(a, b, hi) {
        lo = hi;
        hi *= 2.0;
        if !hi.is_finite() {
            return f64::INFINITY;
        }
    }
    while hi - lo > DISTANCE_REL_TOL * hi && hi - lo > floor {
        let mid = 0.5 * (lo + hi);
        if frechet_at_most(a, b, mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bump_between_vertices_is_seen() {
        // B's apex (1, 1) is 1 from A; A's midpoint (1, 0) is 1/√2 from B: vertex-based
        // Hausdorff from A to B sees only A's end points (distance 0).
        let a = [[0.0, 0.0], [2.0, 0.0]];
        let b = [[0.0, 0.0], [1.0, 1.0], [2.0, 0.0]];
        let ab = directed_hausdorff_polyline(&a, &b, 0.0);
        assert!((ab - 0.5f64.sqrt()).abs() < 1e-4 * ab, "{ab}");
        assert!((hausdorff_polyline(&a, &b) - 1.0).abs() < 1e-4);
    }

    #[test]
    fn parallel_segments_are_their_offset_apart() {
        let a = [[0.0, 0.0], [1.0, 0.0]];
        let b = [[0.0, 0.5], [0.3, 0.5], [1.0, 0.5]];
        assert!((hausdorff_polyline(&a, &b) - 0.5).abs() < 1e-12);
        assert!((frechet_polyline(&a, &b, 0.0) - 0.5).abs() < 0.5 * DISTANCE_REL_TOL);
    }

    #[test]
    fn frechet_sees_the_order_hausdorff_does_not() {
        // The same set of points walked there and back: Hausdorff 0, Fréchet half the length.
        let a = [[0.0, 0.0], [1.0, 0.0]];
        let b = [[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [1.0, 0.0]];
        assert!(hausdorff_polyline(&a, &b) < 1e-12);
        let f = frechet_polyline(&a, &b, 0.0);
        assert!((f - 0.5).abs() < 1e-4, "{f}");
    }

    #[test]
    fn free_interval_is_the_chord_within_eps() {
        let (lo, hi) = free_interval([0.0, 0.0], [2.0, 0.0], [1.0, 0.6], 1.0).unwrap();
        assert!((lo - 0.1).abs() < 1e-12 && (hi - 0.9).abs() < 1e-12);
        assert!(free_interval([0.0, 0.0], [2.0, 0.0], [1.0, 1.5], 1.0).is_none());
    }
}
