//! Joining separate strokes into the one continuous curve a thread can lay: merge strokes whose
//! ends touch, order the rest (nearest neighbour with reversal, then 2-opt over the stroke
//! sequence), and bridge the gaps with straight segments flagged as bridges.
//!
//! Hand-written: no maintained crate orders open strokes with reversal (svg2gcode's `tsp.rs` is
//! not published as a library and is tied to its turtle types).

use crate::{PatternError, Polyline};

/// One stroke: a run of points drawn without lifting, and whether it is a closed loop (a closed
/// loop may be entered at any vertex).
#[derive(Debug, Clone, PartialEq)]
pub struct Stroke {
    /// Vertices, metres.
    pub points_m: Vec<[f64; 2]>,
    /// Closed loop (first point repeated at the end).
    pub closed: bool,
}

/// How to join.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JoinOptions {
    /// Ends closer than this are merged without a bridge, metres.
    pub merge_tolerance_m: f64,
    /// Reorder strokes (false keeps the given order, e.g. handwriting, but still merges).
    pub reorder: bool,
    /// Upper bound on 2-opt improvement passes.
    pub max_two_opt_passes: usize,
}

impl Default for JoinOptions {
    fn default() -> Self {
        JoinOptions {
            merge_tolerance_m: 1e-6,
            reorder: true,
            max_two_opt_passes: 50,
        }
    }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (b[0] - a[0]).hypot(b[1] - a[1])
}

fn first(s: &[[f64; 2]]) -> [f64; 2] {
    s[0]
}
fn last(s: &[[f64; 2]]) -> [f64; 2] {
    s[s.len() - 1]
}

/// Join strokes into one polyline. Strokes with fewer than 2 points are dropped; an empty set
/// is [`PatternError::NothingDrawable`].
pub fn join_strokes(strokes: Vec<Stroke>, opts: &JoinOptions) -> Result<Polyline, PatternError> {
    let mut strokes: Vec<Stroke> = strokes
        .into_iter()
        .filter(|s| s.points_m.len() >= 2)
        .collect();
    if strokes.is_empty() {
        return Err(PatternError::NothingDrawable(
            "no stroke with two or more points".into(),
        ));
    }
    if opts.reorder {
        strokes = merge_touching(strokes, opts.merge_tolerance_m);
        strokes = order_nearest_neighbour(strokes);
        two_opt(&mut strokes, opts.max_two_opt_passes);
    }
    let mut points: Vec<[f64; 2]> = Vec::new();
    let mut bridge: Vec<bool> = Vec::new();
    for s in strokes {
        if let Some(&end) = points.last() {
            if dist(end, first(&s.points_m)) > opts.merge_tolerance_m {
                points.push(first(&s.points_m));
                bridge.push(true);
            }
            for &p in &s.points_m[1..] {
                points.push(p);
                bridge.push(false);
            }
        } else {
            points.extend_from_slice(&s.points_m);
            bridge.extend(std::iter::repeat_n(false, s.points_m.len() - 1));
        }
    }
    Polyline::with_bridges(points, bridge)
}

/// Greedily chain open strokes whose ends touch (within `tol`), reversing where needed.
fn merge_touching(strokes: Vec<Stroke>, tol: f64) -> Vec<Stroke> {
    let (closed, mut open): (Vec<Stroke>, Vec<Stroke>) =
        strokes.into_iter().partition(|s| s.closed);
    let mut out = closed;
    // Quadratic in the number of open strokes, bounded: beyond this many, merging is skipped
    // (the ordering step still puts touching ends next to each other at zero bridge cost).
    if open.len() > 4000 {
        out.append(&mut open);
        return out;
    }
    while let Some(mut cur) = open.pop() {
        loop {
            let tail = last(&cur.points_m);
            let head = first(&cur.points_m);
            let found = open.iter().enumerate().find_map(|(k, s)| {
                if dist(tail, first(&s.points_m)) <= tol {
                    Some((k, false, true))
                } else if dist(tail, last(&s.points_m)) <= tol {
                    Some((k, true, true))
                } else if dist(head, last(&s.points_m)) <= tol {
                    Some((k, false, false))
                } else if dist(head, first(&s.points_m)) <= tol {
                    Some((k, true, false))
                } else {
                    None
                }
            });
            let Some((k, reverse, at_tail)) = found else {
                break;
            };
            let mut other = open.swap_remove(k).points_m;
            if reverse {
                other.reverse();
            }
            if at_tail {
                cur.points_m.extend_from_slice(&other[1..]);
            } else {
                other.extend_from_slice(&cur.points_m[1..]);
                cur.points_m = other;
            }
        }
        if dist(first(&cur.points_m), last(&cur.points_m)) <= tol {
            cur.closed = true;
        }
        out.push(cur);
    }
    out
}

/// Nearest neighbour from the stroke whose start is leftmost-lowest; each next stroke is the
/// one with an end (or, for a loop, any vertex) nearest to the current end.
fn order_nearest_neighbour(mut pool: Vec<Stroke>) -> Vec<Stroke> {
    let start = (0..pool.len())
        .min_by(|&a, &b| {
            let pa = first(&pool[a].points_m);
            let pb = first(&pool[b].points_m);
            (pa[0], pa[1]).partial_cmp(&(pb[0], pb[1])).expect("finite")
        })
        .expect("non-empty");
    let mut out = vec![pool.swap_remove(start)];
    while !pool.is_empty() {
        let here = last(&out.last().expect("non-empty").points_m);
        let mut best = (f64::INFINITY, 0usize, Entry::Forward);
        for (k, s) in pool.iter().enumerate() {
            let d0 = dist(here, first(&s.points_m));
            if d0 < best.0 {
                best = (d0, k, Entry::Forward);
            }
            if s.closed {
                for (v, &p) in s.points_m.iter().enumerate() {
                    let d = dist(here, p);
                    if d < best.0 {
                        best = (d, k, Entry::Rotate(v));
                    }
                }
            } else {
                let d1 = dist(here, last(&s.points_m));
                if d1 < best.0 {
                    best = (d1, k, Entry::Reverse);
                }
            }
        }
        let mut s = pool.swap_remove(best.1);
        match best.2 {
            Entry::Forward => {}
            Entry::Reverse => s.points_m.reverse(),
            Entry::Rotate(v) => {
                // Closed: points[0] == points[n-1]; enter at v and come back to v.
                let n = s.points_m.len();
                let mut ring: Vec<[f64; 2]> = s.points_m[..n - 1].to_vec();
                ring.rotate_left(v % (n - 1));
                ring.push(ring[0]);
                s.points_m = ring;
            }
        }
        out.push(s);
    }
    out
}

#[derive(Clone, Copy)]
enum Entry {
    Forward,
    Reverse,
    Rotate(usize),
}

/// 2-opt on the open sequence of strokes: reversing the run i..=j (each stroke reversed too)
/// replaces the gaps end(i-1)→start(i) and end(j)→start(j+1) by end(i-1)→end(j) and
/// start(i)→start(j+1). The first stroke stays first.
fn two_opt(seq: &mut [Stroke], max_passes: usize) {
    let n = seq.len();
    if n < 3 {
        return;
    }
    // O(n²) per pass; large sets get fewer passes so the import stays fast.
    let passes = if n > 1500 { 1 } else { max_passes };
    for _ in 0..passes {
        let mut improved = false;
        for i in 1..n {
            for j in i..n {
                let a = last(&seq[i - 1].points_m);
                let b = first(&seq[i].points_m);
                let c = last(&seq[j].points_m);
                let before = dist(a, b)
                    + if j + 1 < n {
                        dist(c, first(&seq[j + 1].points_m))
                    } else {
                        0.0
                    };
                let after = dist(a, c)
                    + if j + 1 < n {
                        dist(b, first(&seq[j + 1].points_m))
                    } else {
                        0.0
                    };
                if after + 1e-12 < before {
                    seq[i..=j].reverse();
                    for s in &mut seq[i..=j] {
                        s.points_m.reverse();
                    }
                    improved = true;
                }
            }
        }
        if !improved {
            break;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn open(p: &[[f64; 2]]) -> Stroke {
        Stroke {
            points_m: p.to_vec(),
            closed: false,
        }
    }

    #[test]
    fn touching_strokes_merge_without_bridge() {
        let s = vec![
            open(&[[1.0, 0.0], [2.0, 0.0]]),
            open(&[[0.0, 0.0], [1.0, 0.0]]),
        ];
        let p = join_strokes(s, &JoinOptions::default()).unwrap();
        assert_eq!(p.len(), 3);
        assert!(p.bridge.iter().all(|b| !b));
        assert_eq!(p.length_m(), 2.0);
    }

    #[test]
    fn gaps_are_bridged_and_ordering_is_short() {
        // Three parallel strokes; a good order snakes through with reversals.
        let s = vec![
            open(&[[0.0, 2.0], [1.0, 2.0]]),
            open(&[[0.0, 0.0], [1.0, 0.0]]),
            open(&[[0.0, 1.0], [1.0, 1.0]]),
        ];
        let p = join_strokes(s, &JoinOptions::default()).unwrap();
        assert_eq!(p.bridge.iter().filter(|b| **b).count(), 2);
        assert!((p.bridge_length_m() - 2.0).abs() < 1e-12);
    }
}
