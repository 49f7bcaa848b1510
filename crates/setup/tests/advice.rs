//! Printability advice: a drawing whose cells are smaller than the coil is warned about with
//! the feature, R(h) and a height and a scale that do work (checked by asking again with
//! them); a speed bound below the laying speed is warned about with a speed and a height that
//! work; a target with features well above the coil radius gets no warning; nothing refuses.

use jobs::JobSpec;
use serde_json::json;
use setup::advice::{FEATURE_MARGIN, PrintabilityAdvice, printability};
use setup::load_spec_target;

fn advise(spec: serde_json::Value) -> PrintabilityAdvice {
    let spec = JobSpec::from_value(spec).expect("a valid spec");
    let target = load_spec_target(&spec).expect("a loadable target");
    printability(&spec, &target).expect("advice")
}

/// A serpentine 40 mm wide with its rows `pitch_m` apart, as a plotter drawing's hatching.
fn serpentine(pitch_m: f64, rows: usize) -> serde_json::Value {
    let mut points = Vec::new();
    for k in 0..rows {
        let y = k as f64 * pitch_m;
        let (a, b) = if k % 2 == 0 { (0.0, 0.04) } else { (0.04, 0.0) };
        points.push([a, y]);
        points.push([b, y]);
    }
    json!({ "points_m": points })
}

#[test]
fn cells_smaller_than_the_coil_are_warned_about_with_a_height_and_a_scale_that_work() {
    let spec = json!({ "target": serpentine(1.5e-3, 8), "nozzle": { "height_m": 0.05 } });
    let advice = advise(spec.clone());
    let thread = advice.thread.expect("the oil coils at 5 cm");
    assert!(thread.coil_radius_m > 1.5e-3, "R(5 cm) = {thread:?}");
    let w = advice
        .warnings
        .iter()
        .find(|w| w.code == "feature-smaller-than-coil")
        .unwrap_or_else(|| panic!("a feature warning: {advice:?}"));
    assert_eq!(w.field, "target");
    assert!(
        w.message.contains("1.5 mm across"),
        "names the gap: {}",
        w.message
    );
    assert!(
        w.message
            .contains(&format!("R = {:.1} mm", thread.coil_radius_m * 1e3)),
        "names R: {}",
        w.message
    );

    // The suggested height lays a coil small enough, and asking again there gives no warning.
    let h = w.suggested_height_m.expect("a lower height works");
    assert!(h < 0.05);
    let mut lower = spec.clone();
    lower["nozzle"]["height_m"] = json!(h);
    let again = advise(lower);
    let r = again.thread.expect("measured").coil_radius_m;
    assert!(FEATURE_MARGIN * r <= 1.5e-3 + 1e-9, "R({h}) = {r}");
    assert!(
        !again
            .warnings
            .iter()
            .any(|w| w.code == "feature-smaller-than-coil"),
        "{again:?}"
    );

    // So does the suggested scale at the original height.
    let width = w.suggested_fit_width_m.expect("a scale");
    assert!(width > 0.04);
    let mut larger = spec;
    larger["fit"] = json!({ "width_m": width });
    let scaled = advise(larger);
    assert!(
        !scaled
            .warnings
            .iter()
            .any(|w| w.code == "feature-smaller-than-coil"),
        "{scaled:?}"
    );
}

#[test]
fn a_speed_bound_below_the_laying_speed_is_warned_about() {
    // A straight 5 cm line at 1 cm/s from 7 cm, where the thread lays at about 2.9 cm/s.
    let spec = json!({
        "target": { "preset": "line", "length_m": 0.05 },
        "nozzle": { "height_m": 0.07, "max_speed_m_s": 0.01 }
    });
    let advice = advise(spec.clone());
    let thread = advice.thread.expect("the oil coils at 7 cm");
    let w = advice
        .warnings
        .iter()
        .find(|w| w.code == "speed-below-laying-speed")
        .unwrap_or_else(|| panic!("a speed warning: {advice:?}"));
    assert_eq!(w.field, "nozzle.max_speed_m_s");
    let speed = w.suggested_max_speed_m_s.expect("a speed");
    assert!(
        speed > thread.laying_speed_m_s,
        "{speed} against {thread:?}"
    );
    // Laid at the bound, not at U_c: the print takes length / bound.
    let t = advice.expected_print_time_s.expect("a time");
    assert!((t - 0.05 / 0.01).abs() < 1e-9, "{t}");

    let mut faster = spec.clone();
    faster["nozzle"]["max_speed_m_s"] = json!(speed);
    assert!(advise(faster).warnings.is_empty());

    let h = w.suggested_height_m.expect("a lower height lays slower");
    let mut lower = spec;
    lower["nozzle"]["height_m"] = json!(h);
    assert!(
        !advise(lower)
            .warnings
            .iter()
            .any(|w| w.code == "speed-below-laying-speed")
    );
}

#[test]
fn a_figure_eight_three_centimetres_wide_is_printable_at_five() {
    // Lemniscate of Bernoulli 3 cm wide: its tightest bend is a/3 = 5 mm, three coil radii.
    let a = 0.015;
    let points: Vec<[f64; 2]> = (0..=400)
        .map(|i| {
            let t = std::f64::consts::FRAC_PI_2 + std::f64::consts::TAU * i as f64 / 400.0;
            let d = 1.0 + t.sin().powi(2);
            [a * t.cos() / d, a * t.sin() * t.cos() / d]
        })
        .collect();
    let advice = advise(json!({ "target": { "points_m": points } }));
    assert!(advice.warnings.is_empty(), "{:?}", advice.warnings);
    assert!(
        (advice.features.smallest_radius_m.unwrap() - a / 3.0).abs() < 0.05 * a / 3.0,
        "{:?}",
        advice.features
    );
    let thread = advice.thread.expect("measured");
    let t = advice.expected_print_time_s.expect("a time");
    let length: f64 = points
        .windows(2)
        .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
        .sum();
    assert!((t - length / thread.laying_speed_m_s).abs() < 0.02 * t);
}

#[test]
fn a_letter_whose_bridge_retraces_a_stroke_has_no_gap_smaller_than_the_coil() {
    // An "A" of two strokes: the bridge from the right leg's foot to the crossbar runs back up
    // along the leg (laid over ink already there), which the single-precision SVG reader leaves
    // some nanometres off it. That is a retrace, a full reversal, not a 0 mm gap to scale up.
    let svg = r#"<svg xmlns="http://www.w3.org/2000/svg" width="60mm" height="60mm" viewBox="0 0 60 60">
        <path d="M5 55 L30 5 L55 55" fill="none" stroke="black"/>
        <path d="M15 35 L45 35" fill="none" stroke="black"/></svg>"#;
    let advice = advise(json!({ "target": { "svg": svg }, "nozzle": { "height_m": 0.03 } }));
    assert!(
        !advice
            .warnings
            .iter()
            .any(|w| w.code == "feature-smaller-than-coil"),
        "{:?}",
        advice.warnings
    );
    assert!(
        advice.warnings.iter().any(|w| w.code == "sharp-corner"),
        "the retrace is reported as the reversal it is: {:?}",
        advice.warnings
    );
    // Straight strokes have no bend to report (not a radius of 10^11 m from rounding).
    assert!(
        advice.features.smallest_radius_m.is_none(),
        "{:?}",
        advice.features
    );
}

#[test]
fn a_gap_no_scale_on_the_bed_can_widen_gets_no_scale_suggested() {
    // Hatching 0.05 mm apart at 3 cm: widening it to 1.1 R would take a drawing over a metre
    // wide, more than the default 220 mm bed; the warning says so instead of suggesting it.
    let advice = advise(json!({ "target": serpentine(5e-5, 8), "nozzle": { "height_m": 0.03 } }));
    let w = advice
        .warnings
        .iter()
        .find(|w| w.code == "feature-smaller-than-coil")
        .unwrap_or_else(|| panic!("a feature warning: {advice:?}"));
    assert_eq!(w.suggested_fit_width_m, None, "{w:?}");
    assert!(!w.message.contains("fit.width_m"), "{}", w.message);
    // Named to two digits (not "0.0 mm"), measured on the resampled curve within 5 %.
    let across: f64 = w
        .message
        .split("gap (")
        .nth(1)
        .and_then(|t| t.split(" mm").next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("names the gap: {}", w.message));
    assert!(
        (across - 0.05).abs() <= 0.0025,
        "names the gap: {}",
        w.message
    );
    if w.suggested_height_m.is_none() {
        assert!(w.message.contains("220 mm bed"), "{}", w.message);
    }
}
