//! Joining separate strokes into the one continuous curve a thread can lay: merge strokes whose
//! ends touch, order the rest (nearest neighbour with reversal, then 2-opt over the stroke
//! sequence), and bridge the gaps with straight segments flagged as bridges.
//!
//! Hand-written on top of the `rstar` R-tree (nearest-end queries): no maintained crate orders
//! open strokes with reversal (svg2gcode's `tsp.rs` is not published as a library and is tied
//! to its turtle types).

use crate::{PatternError, Polyline};
use rstar::RTree;
use rstar::primitives::GeomWithData;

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
    // not hypot: libm's is several times slower, and metre-scale values cannot overflow
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    (dx * dx + dy * dy).sqrt()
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

/// R-tree entry: a point and (stroke index, which point: [`START`], [`END`] or a vertex index
/// of a closed loop).
type Entry = GeomWithData<[f64; 2], (usize, u32)>;
const START: u32 = u32::MAX - 1;
const END: u32 = u32::MAX;

fn end_entries(strokes: &[Stroke], k: usize) -> [Entry; 2] {
    [
        Entry::new(first(&strokes[k].points_m), (k, START)),
        Entry::new(last(&strokes[k].points_m), (k, END)),
    ]
}

/// Chain open strokes whose ends touch (within `tol`), reversing where needed. Nearest-end
/// queries go through an R-tree, so this is O(k log k) in the number of strokes.
fn merge_touching(strokes: Vec<Stroke>, tol: f64) -> Vec<Stroke> {
    let (mut out, open): (Vec<Stroke>, Vec<Stroke>) = strokes.into_iter().partition(|s| s.closed);
    let tree: RTree<Entry> = RTree::bulk_load(
        (0..open.len())
            .flat_map(|k| end_entries(&open, k))
            .collect(),
    );
    let mut open: Vec<Option<Stroke>> = open.into_iter().map(Some).collect();
    let tol2 = tol * tol;
    for i in 0..open.len() {
        let Some(s) = open[i].take() else { continue };
        let mut chain = s.points_m;
        // grow at the tail, then at the head; taken strokes are skipped (only ends within
        // `tol` are visited, so the skipped ones stay few)
        for at_tail in [true, false] {
            loop {
                let here = if at_tail { last(&chain) } else { first(&chain) };
                let Some(&(j, which)) = tree
                    .locate_within_distance(here, tol2)
                    .map(|e| &e.data)
                    .find(|(j, _)| open[*j].is_some())
                else {
                    break;
                };
                let mut other = open[j].take().expect("found unused").points_m;
                // at the tail we need `other` to start at `here`; at the head, to end there
                if (at_tail && which == END) || (!at_tail && which == START) {
                    other.reverse();
                }
                if at_tail {
                    chain.extend_from_slice(&other[1..]);
                } else {
                    other.extend_from_slice(&chain[1..]);
                    chain = other;
                }
            }
        }
        let closed = chain.len() > 2 && dist(first(&chain), last(&chain)) <= tol;
        out.push(Stroke {
            points_m: chain,
            closed,
        });
    }
    out
}

/// Entry vertices per closed loop (evenly spread) put into the index: many for a few loops,
/// one for thousands (each costs an R-tree removal: the 1 MB benchmark drawing of 7 600 loops
/// orders in 13 ms with one, 26 ms with four). The loop is then entered at its vertex nearest
/// the current end, whichever entry found it.
fn loop_entries(loops: usize) -> usize {
    if loops <= 1000 { 32 } else { 1 }
}

/// The vertex of a closed loop (last point = first) nearest `here`.
fn nearest_vertex(ring: &[[f64; 2]], here: [f64; 2]) -> usize {
    let d2 = |p: &[f64; 2]| (p[0] - here[0]).powi(2) + (p[1] - here[1]).powi(2);
    (0..ring.len() - 1)
        .min_by(|&a, &b| d2(&ring[a]).total_cmp(&d2(&ring[b])))
        .unwrap_or(0)
}

fn entries_of(strokes: &[Stroke], k: usize, per_loop: usize) -> Vec<Entry> {
    let s = &strokes[k];
    if s.closed {
        let ring = s.points_m.len() - 1;
        let step = ring.div_ceil(per_loop).max(1);
        (0..ring)
            .step_by(step)
            .map(|v| Entry::new(s.points_m[v], (k, v as u32)))
            .collect()
    } else {
        end_entries(strokes, k).to_vec()
    }
}

/// Nearest neighbour from the stroke whose start is leftmost-lowest; each next stroke is the
/// one with an end (or, for a loop, one of its entry vertices) nearest to the current end.
fn order_nearest_neighbour(pool: Vec<Stroke>) -> Vec<Stroke> {
    let start = (0..pool.len())
        .min_by(|&a, &b| {
            let pa = first(&pool[a].points_m);
            let pb = first(&pool[b].points_m);
            (pa[0], pa[1]).partial_cmp(&(pb[0], pb[1])).expect("finite")
        })
        .expect("non-empty");
    let per_loop = loop_entries(pool.iter().filter(|s| s.closed).count());
    let mut tree: RTree<Entry> = RTree::bulk_load(
        (0..pool.len())
            .flat_map(|k| entries_of(&pool, k, per_loop))
            .collect(),
    );
    let own: Vec<Vec<Entry>> = (0..pool.len())
        .map(|k| entries_of(&pool, k, per_loop))
        .collect();
    let mut taken: Vec<Option<Stroke>> = pool.into_iter().map(Some).collect();
    let mut out = Vec::with_capacity(taken.len());
    let mut next = (start, START);
    let mut here = first(&taken[start].as_ref().expect("not taken yet").points_m);
    loop {
        let (k, which) = next;
        for e in &own[k] {
            tree.remove(e);
        }
        let mut s = taken[k].take().expect("each stroke is taken once");
        match which {
            START => {}
            END => s.points_m.reverse(),
            _ => {
                // Closed: points[0] == points[n-1]; enter at the vertex nearest the current
                // end and come back to it.
                let n = s.points_m.len();
                let v = nearest_vertex(&s.points_m, here);
                s.points_m.pop();
                s.points_m.rotate_left(v % (n - 1));
                s.points_m.push(s.points_m[0]);
            }
        }
        here = last(&s.points_m);
        out.push(s);
        match tree.nearest_neighbor(here) {
            Some(e) => next = e.data,
            None => break,
        }
    }
    out
}

/// 2-opt on the open sequence of strokes: reversing the run i..=j (each stroke reversed too)
/// replaces the gaps end(i-1)→start(i) and end(j)→start(j+1) by end(i-1)→end(j) and
/// start(i)→start(j+1). The first stroke stays first.
fn two_opt(seq: &mut [Stroke], max_passes: usize) {
    let n = seq.len();
    if n < 3 {
        return;
    }
    // O(n²) per pass: beyond 1500 strokes (a drawing, not a print path) it is skipped and the
    // nearest-neighbour order stands.
    if n > 1500 {
        return;
    }
    let passes = max_passes;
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
