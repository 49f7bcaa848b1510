//! Robustness on SVG documents this project generates itself, so that it is proven on a clone
//! of the repository alone (the external corpus of `svg_corpus.rs` is an extra). A seeded
//! generator writes odd and hostile documents of every kind an upload can be: deep nesting of
//! groups, nested `svg` and `use` chains and cycles, huge paths, entity expansion bombs and
//! entity loops, references to files and URLs outside the upload, degenerate and extreme
//! transforms, every SVG element kind with random attributes, non-finite and extreme numbers,
//! and byte-level mutations of valid documents. Each must give a normalised target or a typed
//! refusal: no panic, no hang (a deadline per document), nothing read from outside the upload.

use pattern::{Normalisation, PatternError, Target, target_from_file_bytes};
use rand::seq::IndexedRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::fmt::Write;
use std::sync::mpsc;
use std::time::Duration;

/// Documents per generator kind.
const PER_KIND: usize = 24;
/// No document may take longer than this (the whole import, in a test build).
const DEADLINE: Duration = Duration::from_secs(20);

const ELEMENT_KINDS: &[&str] = &[
    "path",
    "rect",
    "circle",
    "ellipse",
    "line",
    "polyline",
    "polygon",
    "text",
    "image",
    "use",
    "g",
    "svg",
    "symbol",
    "defs",
    "marker",
    "pattern",
    "clipPath",
    "mask",
    "filter",
    "linearGradient",
    "radialGradient",
    "switch",
    "foreignObject",
    "a",
    "style",
    "title",
    "desc",
    "metadata",
    "tspan",
    "textPath",
    "feGaussianBlur",
    "unknownElement",
];

fn number(rng: &mut ChaCha8Rng) -> String {
    match rng.random_range(0..12) {
        0 => "NaN".into(),
        1 => "inf".into(),
        2 => "-1e308".into(),
        3 => "1e308".into(),
        4 => "1e-320".into(),
        5 => "0".into(),
        6 => "-0".into(),
        7 => "".into(),
        8 => "1e999".into(),
        _ => format!("{:.3}", rng.random_range(-200.0..200.0)),
    }
}

fn transform(rng: &mut ChaCha8Rng) -> String {
    match rng.random_range(0..10) {
        0 => "matrix(0 0 0 0 0 0)".into(),
        1 => "scale(0)".into(),
        2 => "scale(1e308)".into(),
        3 => "scale(1e-308)".into(),
        4 => "rotate(NaN)".into(),
        5 => "skewX(90)".into(),
        6 => "translate(1e308 -1e308)".into(),
        7 => format!(
            "matrix({} {} {} {} {} {})",
            number(rng),
            number(rng),
            number(rng),
            number(rng),
            number(rng),
            number(rng)
        ),
        8 => "scale(-1 1e-9) rotate(720) skewY(89.9999)".into(),
        _ => format!(
            "translate({} {}) rotate({})",
            number(rng),
            number(rng),
            number(rng)
        ),
    }
}

fn path_data(rng: &mut ChaCha8Rng, commands: usize) -> String {
    let mut d = format!("M{} {}", rng.random_range(0..100), rng.random_range(0..100));
    for _ in 0..commands {
        let c = *["L", "l", "H", "v", "C", "s", "Q", "t", "A", "Z", "m", "X"]
            .choose(rng)
            .unwrap();
        let args = match c {
            "H" | "v" => 1,
            "C" => 6,
            "s" | "Q" => 4,
            "A" => 7,
            "Z" | "X" => 0,
            _ => 2,
        };
        d.push_str(c);
        for _ in 0..args {
            if rng.random_bool(0.05) {
                write!(d, " {}", number(rng)).unwrap();
            } else {
                write!(d, " {:.2}", rng.random_range(-50.0..50.0)).unwrap();
            }
        }
    }
    d
}

fn wrap(body: &str) -> String {
    format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" xmlns:xlink=\"http://www.w3.org/1999/xlink\" \
         width=\"100mm\" height=\"100mm\" viewBox=\"0 0 100 100\">{body}</svg>"
    )
}

/// Groups, nested `svg` or `a` elements nested 1 to 5000 deep around one path.
fn deep_nesting(rng: &mut ChaCha8Rng) -> String {
    let depth = *[1usize, 10, 63, 64, 65, 200, 5000].choose(rng).unwrap();
    let tag = *["g", "svg", "a", "switch"].choose(rng).unwrap();
    let mut body = String::new();
    for _ in 0..depth {
        write!(body, "<{tag}>").unwrap();
    }
    body.push_str("<path d=\"M10 10 L90 90\" stroke=\"black\"/>");
    for _ in 0..depth {
        write!(body, "</{tag}>").unwrap();
    }
    wrap(&body)
}

/// `use` chains (up to 300 long), self-references and mutual cycles.
fn use_chains(rng: &mut ChaCha8Rng) -> String {
    let mut body = String::from("<defs><path id=\"u0\" d=\"M0 0 L10 10\" stroke=\"black\"/>");
    let n = rng.random_range(1..300);
    for i in 1..n {
        write!(body, "<use id=\"u{i}\" href=\"#u{}\" x=\"0.1\"/>", i - 1).unwrap();
    }
    match rng.random_range(0..3) {
        0 => body.push_str("<use id=\"self\" href=\"#self\"/>"),
        1 => body.push_str("<g id=\"a\"><use href=\"#b\"/></g><g id=\"b\"><use href=\"#a\"/></g>"),
        _ => {}
    }
    write!(
        body,
        "</defs><use href=\"#u{}\"/><use href=\"#self\"/><use href=\"#a\"/>",
        n - 1
    )
    .unwrap();
    wrap(&body)
}

/// One path of 1 to 400 000 commands (some beyond the vertex limit).
fn huge_path(rng: &mut ChaCha8Rng) -> String {
    let commands = *[1usize, 1000, 50_000, 400_000].choose(rng).unwrap();
    wrap(&format!(
        "<path d=\"{}\" fill=\"none\" stroke=\"black\"/>",
        path_data(rng, commands)
    ))
}

/// Entity expansion bombs ("billion laughs"), recursive entities, external entities.
fn entities(rng: &mut ChaCha8Rng) -> String {
    let doctype = match rng.random_range(0..4) {
        0 => {
            let mut d = String::from(
                "<!DOCTYPE svg [<!ENTITY e0 \"<path d='M0 0 L1 1' stroke='black'/>\">",
            );
            for i in 1..10 {
                let p = i - 1;
                write!(d, "<!ENTITY e{i} \"&e{p};&e{p};&e{p};&e{p};&e{p};&e{p};&e{p};&e{p};&e{p};&e{p};\">").unwrap();
            }
            d.push_str("]>");
            return format!("<?xml version=\"1.0\"?>{d}{}", wrap("&e9;"));
        }
        1 => "<!DOCTYPE svg [<!ENTITY a \"&b;\"><!ENTITY b \"&a;\">]>",
        2 => "<!DOCTYPE svg [<!ENTITY x SYSTEM \"file:///etc/passwd\">]>",
        _ => {
            "<!DOCTYPE svg PUBLIC \"-//W3C//DTD SVG 1.1//EN\" \"http://www.w3.org/Graphics/SVG/1.1/DTD/svg11.dtd\">"
        }
    };
    format!(
        "{doctype}{}",
        wrap("<path d=\"M0 0 L50 50\" stroke=\"black\"/>&a;&x;")
    )
}

/// References to files and URLs outside the upload: the only drawable content is behind them,
/// so a document that reads them would come back with a target.
fn external_references(rng: &mut ChaCha8Rng, canary: &str) -> String {
    let body = match rng.random_range(0..6) {
        0 => format!("<use href=\"file://{canary}#p\"/>"),
        1 => format!("<use xlink:href=\"{canary}#p\"/>"),
        2 => format!("<image href=\"file://{canary}\" width=\"100\" height=\"100\"/>"),
        3 => format!("<style>@import url(\"file://{canary}\");</style><use href=\"#p\"/>"),
        4 => "<use href=\"http://example.invalid/a.svg#p\"/>".to_string(),
        _ => format!(
            "<rect width=\"10\" height=\"10\" fill=\"url(file://{canary}#g)\" stroke=\"url({canary}#g)\" style=\"display:none\"/>"
        ),
    };
    wrap(&body)
}

fn random_element(rng: &mut ChaCha8Rng, depth: usize, out: &mut String) {
    let tag = *ELEMENT_KINDS.choose(rng).unwrap();
    write!(out, "<{tag} id=\"e{}\"", rng.random_range(0..20)).unwrap();
    let attributes = [
        "d",
        "x",
        "y",
        "width",
        "height",
        "r",
        "rx",
        "ry",
        "cx",
        "cy",
        "x1",
        "y1",
        "x2",
        "y2",
        "points",
        "transform",
        "href",
        "stroke-width",
        "visibility",
        "display",
        "opacity",
        "viewBox",
        "preserveAspectRatio",
        "clip-path",
        "mask",
        "filter",
        "marker-start",
        "fill",
        "stroke",
        "style",
    ];
    for _ in 0..rng.random_range(0..8) {
        let name = *attributes.choose(rng).unwrap();
        let value = match name {
            "d" => {
                let commands = rng.random_range(0..20);
                path_data(rng, commands)
            }
            "transform" => transform(rng),
            "points" => (0..rng.random_range(0..8))
                .map(|_| number(rng))
                .collect::<Vec<_>>()
                .join(" "),
            "href" | "clip-path" | "mask" | "filter" | "marker-start" | "fill" => {
                format!("url(#e{})", rng.random_range(0..20))
            }
            "visibility" => ["hidden", "visible", "collapse"]
                .choose(rng)
                .unwrap()
                .to_string(),
            "display" => ["none", "inline", "bogus"].choose(rng).unwrap().to_string(),
            "viewBox" => format!(
                "{} {} {} {}",
                number(rng),
                number(rng),
                number(rng),
                number(rng)
            ),
            "style" => format!("stroke:black;stroke-width:{}", number(rng)),
            "stroke" => "black".into(),
            _ => number(rng),
        };
        write!(out, " {name}=\"{}\"", value.replace('"', "")).unwrap();
    }
    if depth < 6 && rng.random_bool(0.5) {
        out.push('>');
        for _ in 0..rng.random_range(0..4) {
            random_element(rng, depth + 1, out);
        }
        if tag == "text" || tag == "style" {
            out.push_str("x{}");
        }
        write!(out, "</{tag}>").unwrap();
    } else {
        out.push_str("/>");
    }
}

/// Every element kind, nested at random, with random (often invalid) attributes.
fn every_element(rng: &mut ChaCha8Rng) -> String {
    let mut body = String::new();
    for _ in 0..rng.random_range(1..12) {
        random_element(rng, 0, &mut body);
    }
    wrap(&body)
}

/// Extreme and degenerate root geometry: sizes, viewBoxes and transforms.
fn degenerate_geometry(rng: &mut ChaCha8Rng) -> String {
    format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{}\" height=\"{}mm\" viewBox=\"{} {} {} {}\">\
         <g transform=\"{}\"><path d=\"M0 0 C 10 {} 20 -10 {} 0\" stroke=\"black\" transform=\"{}\"/>\
         <rect width=\"{}\" height=\"{}\" transform=\"{}\"/></g></svg>",
        number(rng),
        number(rng),
        number(rng),
        number(rng),
        number(rng),
        number(rng),
        transform(rng),
        number(rng),
        number(rng),
        transform(rng),
        number(rng),
        number(rng),
        transform(rng)
    )
}

/// A valid document, then cut short, with bytes flipped, or with invalid UTF-8 or a gzip head.
fn mutated(rng: &mut ChaCha8Rng) -> Vec<u8> {
    let mut bytes = wrap("<path d=\"M10 10 C 20 80 60 80 90 10\" stroke=\"black\"/><circle r=\"5\" cx=\"50\" cy=\"50\"/>").into_bytes();
    match rng.random_range(0..4) {
        0 => {
            let cut = rng.random_range(0..bytes.len());
            bytes.truncate(cut);
        }
        1 => {
            for _ in 0..rng.random_range(1..10) {
                let i = rng.random_range(0..bytes.len());
                bytes[i] = rng.random();
            }
        }
        2 => bytes.splice(0..0, [0x1f, 0x8b, 0x08]).for_each(drop),
        _ => {
            let i = rng.random_range(0..bytes.len());
            bytes.insert(i, 0xff);
        }
    }
    bytes
}

/// The generated documents, by kind: the same seed gives the same documents.
fn documents(seed: u64, canary: &str) -> Vec<(String, Vec<u8>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut docs = Vec::new();
    for i in 0..PER_KIND {
        docs.push((
            format!("deep-nesting-{i}"),
            deep_nesting(&mut rng).into_bytes(),
        ));
        docs.push((format!("use-chains-{i}"), use_chains(&mut rng).into_bytes()));
        docs.push((format!("huge-path-{i}"), huge_path(&mut rng).into_bytes()));
        docs.push((format!("entities-{i}"), entities(&mut rng).into_bytes()));
        docs.push((
            format!("external-{i}"),
            external_references(&mut rng, canary).into_bytes(),
        ));
        docs.push((
            format!("every-element-{i}"),
            every_element(&mut rng).into_bytes(),
        ));
        docs.push((
            format!("degenerate-{i}"),
            degenerate_geometry(&mut rng).into_bytes(),
        ));
        docs.push((format!("mutated-{i}"), mutated(&mut rng)));
    }
    docs
}

/// Imports one document on its own thread with a deadline; Err(reason) on a panic or a hang.
fn import(name: &str, bytes: &[u8]) -> Result<Result<Target, PatternError>, String> {
    let (tx, rx) = mpsc::channel();
    let (bytes, file) = (bytes.to_vec(), format!("{name}.svg"));
    let norm = Normalisation {
        bed_size_m: [1.0, 1.0],
        ..Normalisation::default()
    };
    std::thread::spawn(move || {
        let result = std::panic::catch_unwind(|| target_from_file_bytes(&bytes, &file, &norm));
        let _ = tx.send(result);
    });
    match rx.recv_timeout(DEADLINE) {
        Ok(Ok(result)) => Ok(result),
        Ok(Err(_)) => Err(format!("{name}: panicked")),
        Err(_) => Err(format!("{name}: no answer within {DEADLINE:?}")),
    }
}

#[test]
fn generated_hostile_documents_give_a_target_or_a_typed_refusal() {
    // A real file with a drawable path: a document that reached it would print it.
    let dir = tempfile_dir();
    let canary = dir.join("canary.svg");
    std::fs::write(
        &canary,
        wrap("<path id=\"p\" d=\"M0 0 L90 90\" stroke=\"black\"/><linearGradient id=\"g\"/>"),
    )
    .unwrap();
    let canary = canary.to_string_lossy().into_owned();
    let docs = documents(20_261_216, &canary);
    assert_eq!(docs.len(), 8 * PER_KIND);
    let mut failures = Vec::new();
    let (mut accepted, mut refused) = (0, 0);
    for (name, bytes) in &docs {
        match import(name, bytes) {
            Err(failure) => failures.push(failure),
            Ok(Ok(target)) => {
                accepted += 1;
                let finite = target
                    .curve
                    .points_m
                    .iter()
                    .flatten()
                    .all(|v| v.is_finite());
                if !(finite && target.curve.len() >= 2 && target.length_m > 0.0)
                    || target.curve.points_m[0] != [0.0, 0.0]
                {
                    failures.push(format!(
                        "{name}: accepted a degenerate or non-finite target"
                    ));
                }
                if name.starts_with("external") {
                    failures.push(format!("{name}: drew content from outside the upload"));
                }
            }
            Ok(Err(error)) => {
                refused += 1;
                if error.to_string().is_empty() {
                    failures.push(format!("{name}: refused without a reason"));
                }
            }
        }
    }
    println!("generated SVG documents: {accepted} accepted, {refused} refused");
    assert!(failures.is_empty(), "{failures:#?}");
    // The generator is not vacuous: both outcomes occur.
    assert!(
        accepted > 0 && refused > 0,
        "{accepted} accepted, {refused} refused"
    );
}

#[test]
fn the_generator_is_deterministic() {
    assert_eq!(documents(7, "/x"), documents(7, "/x"));
    assert_ne!(documents(7, "/x"), documents(8, "/x"));
}

#[test]
fn bombs_and_limits_are_refused_by_name() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    // The billion-laughs document expands past any sane size: refused, not expanded.
    let bomb = loop {
        let doc = entities(&mut rng);
        if doc.contains("e9") {
            break doc;
        }
    };
    assert!(matches!(
        import("bomb", bomb.as_bytes()).unwrap(),
        Err(PatternError::MalformedSvg(_))
    ));
    // More vertices than the limit once flattened (20 000 full circles as arcs, 0.8 MB):
    // TooManyVertices, never a target.
    let arcs = "A50 50 0 1 1 100 50 A50 50 0 1 1 0 50 ".repeat(20_000);
    let many = wrap(&format!(
        "<path d=\"M0 50 {arcs}\" fill=\"none\" stroke=\"black\"/>"
    ));
    match import("many-vertices", many.as_bytes()).unwrap() {
        Err(PatternError::TooManyVertices { .. }) => {}
        other => panic!("20 000 circles gave {other:?}"),
    }
    // A file over the byte limit is refused before it is parsed.
    let line = "L1 2 L3 4 ".repeat(900_000);
    let big = wrap(&format!("<path d=\"M0 0 {line}\" stroke=\"black\"/>"));
    match import("too-large", big.as_bytes()).unwrap() {
        Err(PatternError::TooLarge { .. }) => {}
        other => panic!("a 9 MB file gave {other:?}"),
    }
    // 5000 nested groups exceed the nesting limit.
    let deep = format!(
        "{}<path d=\"M0 0 L1 1\" stroke=\"black\"/>{}",
        "<g>".repeat(5000),
        "</g>".repeat(5000)
    );
    assert!(import("deep", wrap(&deep).as_bytes()).unwrap().is_err());
}

fn tempfile_dir() -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("ropetrick-svg-hostile-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}
