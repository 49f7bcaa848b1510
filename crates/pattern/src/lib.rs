//! ropetrick `pattern`: targets, metrics and G-code for any planar curve.
//!
//! - [`polyline`]: the arc-length [`Polyline`] every other part works on.
//! - [`target`]: loading a target (points JSON, CSV, SVG, preset) and normalising it.
//! - [`presets`]: the built-in targets (line, sine, cursive, peano, spiral, zigzag, circle).
//! - [`svg_in`]: SVG import (usvg + kurbo flattening) into strokes.
//! - [`join`]: ordering and bridging strokes into one continuous curve.
//! - [`metrics`]: printed-versus-target metrics (reward, distances, curvature, coherence,
//!   elastic alignment).
//! - [`align`]: a rigid fit of one curve onto another (a traced print onto its target).
//! - [`features`]: a target's smallest features at a scale (bend, corner, gap), for
//!   printability advice.
//! - [`gcode`]: G-code from a nozzle trajectory.
//! - [`svg_out`]: an SVG preview of target, deposit and nozzle path; panels side by side at one scale.
//!
//! It knows nothing of the simulator or learning: it scores any polyline.

// `!(x > 0.0)` is used on purpose throughout: it rejects NaN together with the bad range.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod align;
mod error;
pub mod features;
pub mod gcode;
mod hershey_font;
pub mod join;
pub mod metrics;
pub mod polyline;
pub mod presets;
pub mod svg_in;
pub mod svg_out;
pub mod target;

pub use error::PatternError;
pub use polyline::{Cursor, Polyline};
pub use presets::{PresetInfo, PresetOption, presets};
pub use target::{
    Normalisation, Target, TargetSpec, curve_from_file_bytes, load_target, target_from_csv,
    target_from_file_bytes,
};
