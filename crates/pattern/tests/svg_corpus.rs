//! Every file of an external SVG corpus gives a normalised target or a typed refusal: no panic
//! (caught to prove it), no hang (each file has a deadline), and accepted targets have the size
//! usvg's own bounding box gives, in metres.
//!
//! The corpus is an extra, not part of this repository: `ROPETRICK_SVG_CORPUS` names a folder
//! of SVG files (walked recursively); by default it is `../shared/data/svg-corpus` beside the
//! checkout (456 files from the resvg/usvg test suites, all of which must be there). Without
//! it the test prints that it did not run and passes; `svg_hostile.rs` proves robustness on
//! documents this project generates itself. A corpus named by the variable must exist.

use pattern::svg_in::M_PER_PX;
use pattern::{Normalisation, PatternError, target_from_file_bytes};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

/// The default corpus, beside the checkout, and how many files it holds.
const DEFAULT_CORPUS: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../../shared/data/svg-corpus"
);
const DEFAULT_CORPUS_FILES: usize = 456;

/// The corpus folder and the file count it must have (None: any, at least one); None when the
/// default corpus is absent.
fn corpus() -> Option<(PathBuf, Option<usize>)> {
    match std::env::var_os("ROPETRICK_SVG_CORPUS") {
        Some(dir) => {
            let dir = PathBuf::from(dir);
            assert!(
                dir.is_dir(),
                "ROPETRICK_SVG_CORPUS={} is not a folder",
                dir.display()
            );
            Some((dir, None))
        }
        None => {
            let dir = PathBuf::from(DEFAULT_CORPUS);
            dir.is_dir().then_some((dir, Some(DEFAULT_CORPUS_FILES)))
        }
    }
}

fn svg_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<_> = entries.flatten().map(|e| e.path()).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            svg_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "svg") {
            out.push(p);
        }
    }
}

fn reason(e: &PatternError) -> &'static str {
    match e {
        PatternError::MalformedSvg(_) => "malformed SVG",
        PatternError::NothingDrawable(_) => "nothing drawable",
        PatternError::TooFewPoints { .. } => "fewer than 2 points",
        PatternError::ZeroLength { .. } => "zero length",
        PatternError::NonFinite { .. } => "non-finite",
        PatternError::TooManyVertices { .. } => "too many vertices",
        PatternError::LargerThanBed { .. } => "larger than the bed",
        PatternError::TooLarge { .. } => "input too large",
        PatternError::InvalidField { .. } => "invalid field",
        PatternError::UnknownPreset(_) => "unknown preset",
        PatternError::UnknownFormat(_) => "unknown format",
    }
}

/// usvg's own extent of the visible paths, metres (None when it has none).
fn usvg_extent_m(bytes: &[u8]) -> Option<[f64; 2]> {
    let opts = usvg::Options {
        image_href_resolver: usvg::ImageHrefResolver {
            resolve_data: Box::new(|_, _, _| None),
            resolve_string: Box::new(|_, _| None),
        },
        max_depth: 64,
        ..usvg::Options::default()
    };
    let tree = usvg::Tree::from_data(bytes, &opts).ok()?;
    fn walk(g: &usvg::Group, b: &mut Option<[f64; 4]>) {
        for n in g.children() {
            match n {
                usvg::Node::Group(c) => walk(c, b),
                usvg::Node::Path(p) if p.is_visible() => {
                    // tight bounds of the transformed path data (not the stroke's)
                    if let Some(d) = p.data().clone().transform(p.abs_transform()) {
                        let Some(r) = d.compute_tight_bounds() else {
                            continue;
                        };
                        let v = [
                            r.left() as f64,
                            r.top() as f64,
                            r.right() as f64,
                            r.bottom() as f64,
                        ];
                        *b = Some(match b {
                            None => v,
                            Some(o) => [
                                o[0].min(v[0]),
                                o[1].min(v[1]),
                                o[2].max(v[2]),
                                o[3].max(v[3]),
                            ],
                        });
                    }
                }
                _ => {}
            }
        }
    }
    let mut b = None;
    walk(tree.root(), &mut b);
    b.map(|b| [(b[2] - b[0]) * M_PER_PX, (b[3] - b[1]) * M_PER_PX])
}

#[test]
fn every_corpus_file_gives_a_target_or_a_typed_refusal() {
    let Some((dir, expected_files)) = corpus() else {
        println!(
            "external SVG corpus: not run (no folder at {DEFAULT_CORPUS}; set \
             ROPETRICK_SVG_CORPUS to run it)"
        );
        return;
    };
    let mut files = Vec::new();
    svg_files(&dir, &mut files);
    match expected_files {
        Some(n) => assert_eq!(
            files.len(),
            n,
            "corpus at {} should hold {n} SVG files",
            dir.display()
        ),
        None => assert!(!files.is_empty(), "no SVG file under {}", dir.display()),
    }
    let norm = Normalisation {
        bed_size_m: [1.0, 1.0],
        ..Normalisation::default()
    };
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    let mut panics = Vec::new();
    let mut size_mismatch = Vec::new();
    for path in &files {
        let bytes = std::fs::read(path).unwrap();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        let (tx, rx) = mpsc::channel();
        let n = norm.clone();
        let b = bytes.clone();
        std::thread::spawn(move || {
            let r = std::panic::catch_unwind(|| target_from_file_bytes(&b, &name, &n));
            let _ = tx.send(r);
        });
        let result = rx
            .recv_timeout(Duration::from_secs(20))
            .unwrap_or_else(|_| panic!("{} did not finish within 20 s", path.display()));
        match result {
            Err(_) => panics.push(path.display().to_string()),
            Ok(Ok(t)) => {
                *counts.entry("accepted".into()).or_default() += 1;
                assert!(t.curve.len() >= 2 && t.length_m > 0.0);
                assert_eq!(t.curve.points_m[0], [0.0, 0.0]);
                if let Some([w, h]) = usvg_extent_m(&bytes) {
                    let tol = 1e-3 * w.max(h) + 1e-7;
                    if (t.width_m - w).abs() > tol || (t.height_m - h).abs() > tol {
                        size_mismatch.push(format!(
                            "{}: target {:.6} x {:.6} m, usvg {:.6} x {:.6} m",
                            path.display(),
                            t.width_m,
                            t.height_m,
                            w,
                            h
                        ));
                    }
                }
            }
            Ok(Err(e)) => {
                assert!(!e.to_string().is_empty());
                *counts
                    .entry(format!("refused: {}", reason(&e)))
                    .or_default() += 1;
            }
        }
    }
    println!("SVG corpus results over {} files:", files.len());
    for (k, v) in &counts {
        println!("  {k}: {v}");
    }
    assert!(panics.is_empty(), "panicked on: {panics:#?}");
    assert!(
        size_mismatch.is_empty(),
        "size differs from usvg's extent: {size_mismatch:#?}"
    );
    assert_eq!(counts.values().sum::<usize>(), files.len());
}
