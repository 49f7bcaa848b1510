//! SVG import on hand-made files whose physical size is known by hand calculation.

use pattern::{Normalisation, PatternError, TargetSpec, load_target};

fn load(svg: &str) -> Result<pattern::Target, PatternError> {
    load_target(
        &TargetSpec::Svg { svg: svg.into() },
        &Normalisation::default(),
    )
}

#[test]
fn millimetre_document_with_viewbox_scales_user_units() {
    // 100 mm wide document, viewBox 200 units wide: 1 unit = 0.5 mm. A 60 x 20 unit line pair.
    let t = load(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="100mm" height="50mm" viewBox="0 0 200 100">
        <path d="M 10 10 L 70 10 L 70 30" fill="none" stroke="black"/></svg>"#,
    )
    .unwrap();
    assert!((t.width_m - 0.030).abs() < 1e-9, "{}", t.width_m);
    assert!((t.height_m - 0.010).abs() < 1e-9, "{}", t.height_m);
    assert!((t.length_m - 0.040).abs() < 1e-8);
    // Y flipped: SVG goes down from (70,10) to (70,30), the printer goes to negative y.
    let end = *t.curve.points_m.last().unwrap();
    assert!(
        (end[0] - 0.030).abs() < 1e-9 && (end[1] + 0.010).abs() < 1e-9,
        "{end:?}"
    );
}

#[test]
fn nested_transforms_and_inches() {
    // 2 in = 50.8 mm document, no viewBox: user unit = px (1/96 in). Group scale 2 then
    // translate, inner rotate 90: a 48 px line becomes 96 px = 1 in = 25.4 mm, vertical.
    let t = load(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="2in" height="2in">
        <g transform="scale(2)"><g transform="translate(24 0) rotate(90)">
        <line x1="0" y1="0" x2="48" y2="0" stroke="black"/></g></g></svg>"#,
    )
    .unwrap();
    assert!(t.width_m < 1e-9, "{}", t.width_m);
    assert!((t.height_m - 0.0254).abs() < 1e-7, "{}", t.height_m);
}

#[test]
fn circle_and_arc_are_flattened_to_the_right_size() {
    let t = load(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="100mm" height="100mm" viewBox="0 0 100 100">
        <circle cx="50" cy="50" r="20" fill="none" stroke="black"/></svg>"#,
    )
    .unwrap();
    assert!((t.width_m - 0.040).abs() < 1e-6, "{}", t.width_m);
    assert!(
        (t.length_m - std::f64::consts::TAU * 0.020).abs() < 1e-5,
        "{}",
        t.length_m
    );
    let a = load(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="100mm" height="100mm" viewBox="0 0 100 100">
        <path d="M 10 50 A 40 40 0 0 1 90 50" fill="none" stroke="black"/></svg>"#,
    )
    .unwrap();
    // half circle of radius 40 mm
    assert!(
        (a.length_m - std::f64::consts::PI * 0.040).abs() < 2e-5,
        "{}",
        a.length_m
    );
    assert!((a.height_m - 0.040).abs() < 1e-5);
}

#[test]
fn separate_subpaths_are_joined_with_marked_bridges() {
    let t = load(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="100mm" height="100mm" viewBox="0 0 100 100">
        <path d="M 0 0 L 10 0 M 30 0 L 40 0 M 10 0 L 20 0" stroke="black"/></svg>"#,
    )
    .unwrap();
    assert_eq!(
        t.strokes, 2,
        "touching subpaths merge, so two strokes remain"
    );
    // usvg holds coordinates as f32: about 1e-7 relative
    assert!(
        (t.bridge_length_m - 0.010).abs() < 1e-8,
        "{}",
        t.bridge_length_m
    );
    assert!((t.length_m - 0.040).abs() < 1e-8);
    assert!(t.curve.bridge.iter().any(|b| *b));
}

#[test]
fn text_and_images_are_ignored_with_warnings_and_no_file_is_read() {
    let t = load(
        r#"<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink" width="50mm" height="50mm">
        <image xlink:href="/etc/hostname" width="10" height="10"/>
        <image xlink:href="file:///etc/passwd" width="10" height="10"/>
        <text x="1" y="10">hello</text>
        <rect x="10" y="10" width="30" height="20" fill="black"/></svg>"#,
    )
    .unwrap();
    assert!(
        t.warnings.iter().any(|w| w.contains("text")),
        "{:?}",
        t.warnings
    );
    assert!(
        t.warnings.iter().any(|w| w.contains("image")),
        "{:?}",
        t.warnings
    );
    // only the rectangle's outline: 2*(30+20) px
    assert!(
        (t.length_m - 100.0 * 0.0254 / 96.0).abs() < 1e-9,
        "{}",
        t.length_m
    );
    let only_image = load(
        r#"<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink" width="50mm" height="50mm">
        <image xlink:href="/etc/hostname" width="10" height="10"/></svg>"#,
    );
    assert!(matches!(only_image, Err(PatternError::NothingDrawable(_))));
}

#[test]
fn an_svg_of_text_alone_is_refused_naming_the_text_and_the_way_to_write_it() {
    let only_text = load(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="50mm" height="20mm">
        <text x="2" y="15">Hi</text><text x="20" y="15">there</text></svg>"#,
    );
    let Err(PatternError::NothingDrawable(why)) = only_text else {
        panic!("text alone must be refused as nothing drawable: {only_text:?}");
    };
    assert!(why.contains("2 text element(s)"), "{why}");
    assert!(why.contains("convert the text to paths"), "{why}");
    assert!(why.contains("`cursive` preset"), "{why}");
}

#[test]
fn deep_nesting_and_huge_input_are_refused() {
    let mut s =
        String::from(r#"<svg xmlns="http://www.w3.org/2000/svg" width="10mm" height="10mm">"#);
    for _ in 0..200 {
        s.push_str("<g>");
    }
    s.push_str(r#"<line x1="0" y1="0" x2="5" y2="5" stroke="black"/>"#);
    for _ in 0..200 {
        s.push_str("</g>");
    }
    s.push_str("</svg>");
    assert!(
        matches!(load(&s), Err(PatternError::MalformedSvg(_))),
        "{:?}",
        load(&s).err()
    );
    let big = "x".repeat(9 << 20);
    assert!(matches!(
        pattern::target_from_file_bytes(big.as_bytes(), "big.svg", &Normalisation::default()),
        Err(PatternError::TooLarge { .. })
    ));
}

#[test]
fn billion_laughs_entities_do_not_hang() {
    let svg = r#"<?xml version="1.0"?>
<!DOCTYPE svg [
<!ENTITY a "aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa">
<!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">
<!ENTITY c "&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;">
<!ENTITY d "&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;">
<!ENTITY e "&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;">
]>
<svg xmlns="http://www.w3.org/2000/svg" width="10mm" height="10mm"><text>&e;&e;&e;&e;</text></svg>"#;
    // Either refused or accepted-with-nothing; the point is that it returns.
    assert!(load(svg).is_err());
}

mod fuzz {
    use pattern::{Normalisation, curve_from_file_bytes, target_from_file_bytes};
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

        /// Arbitrary bytes under every file name give a result or a typed error, never a panic.
        #[test]
        fn arbitrary_input_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..400), kind in 0usize..4) {
            let name = ["a.svg", "a.csv", "a.json", "a.bin"][kind];
            let _ = target_from_file_bytes(&bytes, name, &Normalisation::default());
            let _ = curve_from_file_bytes(&bytes, name);
        }

        /// Mangled but plausible SVG path data never panics either.
        #[test]
        fn mangled_path_data_never_panics(d in "[MLCQASZmlcqasz0-9 .,eE+-]{0,120}") {
            let svg = format!(r#"<svg xmlns="http://www.w3.org/2000/svg" width="50mm" height="50mm"><path d="{d}" stroke="black"/></svg>"#);
            let _ = target_from_file_bytes(svg.as_bytes(), "p.svg", &Normalisation::default());
        }
    }
}
