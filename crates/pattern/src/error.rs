//! The one error type of target loading, normalisation and metrics. Every variant names the
//! reason (and the field, where one is to blame) so a CLI or an HTTP 422 can show it as is.

use thiserror::Error;

/// Why a target or a metric computation was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PatternError {
    /// The SVG could not be parsed (XML or SVG structure error).
    #[error("malformed SVG: {0}")]
    MalformedSvg(String),
    /// The input parsed but holds no path, shape or point that could be drawn.
    #[error("nothing drawable: {0}")]
    NothingDrawable(String),
    /// A curve needs at least two distinct points.
    #[error("{field}: fewer than 2 points (got {count})")]
    TooFewPoints {
        /// Which input held the points.
        field: String,
        /// How many usable points there were.
        count: usize,
    },
    /// The curve has zero arc length (all points coincide).
    #[error("{field}: the curve has zero length")]
    ZeroLength {
        /// Which input is degenerate.
        field: String,
    },
    /// A coordinate or option is NaN or infinite.
    #[error("{field}: non-finite number")]
    NonFinite {
        /// Where the bad number is, e.g. `points_m[3]`.
        field: String,
    },
    /// More vertices than the configured limit.
    #[error("{field}: too many vertices ({count} > limit {limit})")]
    TooManyVertices {
        /// Which input.
        field: String,
        /// Vertices found (or that would be produced).
        count: usize,
        /// The limit in force.
        limit: usize,
    },
    /// The normalised target does not fit on the print bed.
    #[error(
        "target is {width_m:.4} m x {height_m:.4} m, larger than the print bed {bed_x_m:.4} m x {bed_y_m:.4} m"
    )]
    LargerThanBed {
        /// Target width.
        width_m: f64,
        /// Target height.
        height_m: f64,
        /// Bed size in x.
        bed_x_m: f64,
        /// Bed size in y.
        bed_y_m: f64,
    },
    /// The input is larger than the byte limit.
    #[error("{field}: input too large ({bytes} bytes > limit {limit})")]
    TooLarge {
        /// Which input.
        field: String,
        /// Its size.
        bytes: usize,
        /// The limit.
        limit: usize,
    },
    /// A field holds a value outside its allowed range, or is malformed.
    #[error("{field}: {reason}")]
    InvalidField {
        /// The offending field, e.g. `preset.order`.
        field: String,
        /// Why it is refused.
        reason: String,
    },
    /// The preset name is not known.
    #[error("unknown preset {0:?} (known: line, sine, cursive, peano, spiral, zigzag, circle)")]
    UnknownPreset(String),
    /// The file kind could not be told from name or content.
    #[error("{0}: unknown target file format (expected .svg, .csv or .json)")]
    UnknownFormat(String),
}

impl PatternError {
    /// Shorthand for [`PatternError::InvalidField`].
    pub fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        PatternError::InvalidField {
            field: field.into(),
            reason: reason.into(),
        }
    }
}
