//! The Hershey "Script Simplex" single-stroke font (data file `fonts/scripts.jhf`, with its
//! notice in `fonts/NOTICE`), read with the `hershey` crate, laid out left to right into strokes
//! in font units (y up).

use crate::join::Stroke;

const SCRIPT_SIMPLEX: &str = include_str!("../fonts/scripts.jhf");

/// Glyph records of the .jhf file: the coordinate string after the 5-digit id and 3-digit count,
/// one per character from ' ' upwards. A record may wrap over several lines in other .jhf files;
/// this one has one per line, and a wrapped record would fail the length check in the test.
fn records() -> Vec<&'static str> {
    SCRIPT_SIMPLEX
        .lines()
        .filter(|l| l.len() >= 8)
        .map(|l| &l[8..])
        .collect()
}

/// Strokes of `text` in font units (cap height about 21 units), y up, left to right, and the
/// characters that have no glyph (skipped).
pub(crate) fn text_strokes(text: &str) -> (Vec<Stroke>, Vec<char>) {
    let recs = records();
    let font = hershey::Font::new(&recs, ' ');
    let mut strokes = Vec::new();
    let mut missing = Vec::new();
    let mut pen_x = 0.0_f64;
    for ch in text.chars() {
        let Some(rec) = (ch as u32)
            .checked_sub(' ' as u32)
            .and_then(|i| recs.get(i as usize))
        else {
            missing.push(ch);
            continue;
        };
        let bytes = rec.as_bytes();
        let left = bytes[0] as f64 - b'R' as f64;
        let right = bytes[1] as f64 - b'R' as f64;
        let Ok(glyph) = font.glyph(ch) else {
            missing.push(ch);
            continue;
        };
        let origin = pen_x - left;
        let mut current: Vec<[f64; 2]> = Vec::new();
        for v in glyph.vectors {
            match v {
                hershey::Vector::MoveTo { x, y } => {
                    if current.len() >= 2 {
                        strokes.push(Stroke {
                            points_m: std::mem::take(&mut current),
                            closed: false,
                        });
                    }
                    current.clear();
                    current.push([origin + x as f64, -(y as f64)]);
                }
                hershey::Vector::LineTo { x, y } => {
                    current.push([origin + x as f64, -(y as f64)]);
                }
            }
        }
        if current.len() >= 2 {
            strokes.push(Stroke {
                points_m: current,
                closed: false,
            });
        }
        pen_x += right - left;
    }
    (strokes, missing)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn font_file_has_one_record_per_printable_ascii_char() {
        assert_eq!(records().len(), 96);
        for r in records() {
            // every record is pairs of characters
            assert_eq!(r.len() % 2, 0);
        }
    }

    #[test]
    fn cambridge_lays_out_left_to_right() {
        let (strokes, missing) = text_strokes("Cambridge");
        assert!(missing.is_empty());
        assert!(strokes.len() >= 9);
        let xs: Vec<f64> = strokes
            .iter()
            .flat_map(|s| s.points_m.iter().map(|p| p[0]))
            .collect();
        let width = xs.iter().cloned().fold(f64::MIN, f64::max)
            - xs.iter().cloned().fold(f64::MAX, f64::min);
        // nine letters at roughly 10-20 font units each
        assert!(width > 90.0 && width < 250.0, "width {width}");
    }
}
