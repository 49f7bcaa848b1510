//! JobSpec parsing, defaults and range checks.

use jobs::{Configuration, Dof, JobSpec, TargetSpec};

#[test]
fn minimal_spec_gets_every_default_written_out() {
    let spec = JobSpec::from_json(r#"{"target": {"preset": "line"}}"#)
        .unwrap()
        .normalised()
        .unwrap();
    assert_eq!(spec.spec_version, 1);
    assert_eq!(spec.configuration, Configuration::Ribe2006);
    assert_eq!(spec.fluid.viscosity_pa_s, Some(97.0));
    assert_eq!(spec.fluid.density_kg_m3, Some(970.0));
    assert_eq!(spec.fluid.surface_tension_n_m, Some(0.0215));
    assert_eq!(spec.nozzle.radius_m, Some(0.34e-3));
    assert_eq!(spec.nozzle.flow_rate_m3_s, Some(2.15e-9));
    assert_eq!(spec.nozzle.dof, vec![Dof::Vx, Dof::Vy]);
    assert_eq!(spec.nozzle.control_period_s, 0.01);
    assert_eq!(spec.training.follow_speed_m_s, Some(0.005));
    // The serialised form has no missing keys: every default is explicit.
    let v = serde_json::to_value(&spec).unwrap();
    for key in ["viscosity_pa_s", "density_kg_m3", "surface_tension_n_m"] {
        assert!(v["fluid"][key].is_number(), "fluid.{key} not written: {v}");
    }
    for key in ["radius_m", "flow_rate_m3_s", "height_m", "max_speed_m_s"] {
        assert!(
            v["nozzle"][key].is_number(),
            "nozzle.{key} not written: {v}"
        );
    }
    assert_eq!(v["training"]["algorithm"], "vracer");
    assert_eq!(v["training"]["network"], "mlp");
    // Round trip and idempotence.
    let again = JobSpec::from_value(v).unwrap().normalised().unwrap();
    assert_eq!(again, spec);
}

#[test]
fn the_update_to_data_default_follows_the_action_and_the_base() {
    let ratio = |training: &str| {
        let json = format!(r#"{{"target": {{"preset": "line"}}, "training": {training}}}"#);
        let spec = JobSpec::from_json(&json).unwrap().normalised().unwrap();
        (
            spec.training.update_to_data.unwrap(),
            spec.training.collector_thread,
        )
    };
    assert_eq!(ratio("{}"), (0.5, false));
    assert_eq!(ratio(r#"{"base": "follow-tangent"}"#), (1.0, false));
    assert_eq!(ratio(r#"{"action": "absolute"}"#), (1.0, false));
    assert_eq!(
        ratio(r#"{"base": "follow-tangent", "update_to_data": 2, "collector_thread": true}"#),
        (2.0, true)
    );
}

#[test]
fn configuration_picks_fluid_and_nozzle_but_explicit_values_win() {
    let spec = JobSpec::from_json(
        r#"{"target": {"points_m": [[0,0],[0.01,0]]}, "configuration": "seed-5pas",
            "fluid": {"viscosity_pa_s": 7.5}, "nozzle": {"height_m": 0.012}}"#,
    )
    .unwrap()
    .normalised()
    .unwrap();
    assert_eq!(spec.fluid.viscosity_pa_s, Some(7.5));
    assert_eq!(spec.fluid.density_kg_m3, Some(970.0));
    assert_eq!(spec.nozzle.radius_m, Some(0.5e-3));
    assert_eq!(spec.nozzle.flow_rate_m3_s, Some(1.0e-8));
}

#[test]
fn a_nozzle_above_one_gravitational_viscous_length_is_refused_by_name() {
    // (ν²/g)^(1/3) is 10.06 cm for the reference oil and 1.39 cm for the seed fluid: above
    // it the simulator refuses its default numerics, which jobs run.
    let spec = |json: &str| JobSpec::from_json(json).unwrap().normalised();
    spec(r#"{"target": {"preset": "line"}, "nozzle": {"height_m": 0.10}}"#).unwrap();
    let err = spec(r#"{"target": {"preset": "line"}, "nozzle": {"height_m": 0.11}}"#).unwrap_err();
    assert_eq!(err.field, "nozzle.height_m");
    assert!(err.reason.contains("0.1006 m"), "{err}");
    let err = spec(r#"{"target": {"preset": "line"}, "configuration": "seed-5pas"}"#).unwrap_err();
    assert_eq!(err.field, "nozzle.height_m");
    assert!(err.reason.contains("0.0139 m"), "{err}");
    // A thicker fluid has a longer length: 200 Pa s is 16.4 cm.
    spec(r#"{"target": {"preset": "line"}, "fluid": {"viscosity_pa_s": 200}, "nozzle": {"height_m": 0.12}}"#)
        .unwrap();
}

#[test]
fn target_kinds_parse_and_preset_keeps_its_options() {
    let spec = JobSpec::from_json(r#"{"target": {"preset": "spiral", "turns": 3}}"#).unwrap();
    match &spec.target {
        TargetSpec::Preset { preset, options } => {
            assert_eq!(preset, "spiral");
            assert_eq!(options["turns"], 3);
        }
        other => panic!("wrong kind {other:?}"),
    }
    let back = serde_json::to_value(&spec.target).unwrap();
    assert_eq!(back, serde_json::json!({"preset": "spiral", "turns": 3}));
    let svg = JobSpec::from_json(r#"{"target": {"svg": "<svg/>"}}"#).unwrap();
    assert_eq!(svg.target.kind(), "svg");
}

fn field_of(json: &str) -> String {
    match JobSpec::from_json(json).and_then(|s| s.normalised()) {
        Ok(_) => panic!("accepted {json}"),
        Err(e) => e.field,
    }
}

#[test]
fn zero_episodes_is_the_pretrained_writers_zero_shot_path_alone() {
    let spec = JobSpec::from_json(r#"{"target": {"preset": "line"}, "training": {"episodes": 0}}"#)
        .unwrap()
        .normalised()
        .unwrap();
    assert_eq!(spec.training.episodes, 0);
    assert_eq!(spec.training.init, jobs::Init::Pretrained);
    assert_eq!(
        field_of(r#"{"target": {"preset": "line"}, "training": {"init": "fresh"}}"#),
        "training.init"
    );
}

#[test]
fn errors_name_the_field() {
    assert_eq!(field_of(r#"{}"#), "target");
    assert_eq!(
        field_of(r#"{"target": {"preset": "line"}, "bogus": 1}"#),
        "bogus"
    );
    assert_eq!(
        field_of(r#"{"target": {"preset": "line"}, "nozzle": {"height": 1}}"#),
        "nozzle.height"
    );
    assert_eq!(
        field_of(r#"{"target": {"preset": "line"}, "nozzle": {"height_m": "high"}}"#),
        "nozzle.height_m"
    );
    assert_eq!(
        field_of(r#"{"target": {"preset": "line"}, "nozzle": {"height_m": 5.0}}"#),
        "nozzle.height_m"
    );
    assert_eq!(
        field_of(r#"{"target": {"preset": "line"}, "nozzle": {"dof": []}}"#),
        "nozzle.dof"
    );
    assert_eq!(
        field_of(r#"{"target": {"preset": "line"}, "nozzle": {"dof": ["vx", "vw"]}}"#),
        "nozzle.dof[1]"
    );
    assert_eq!(
        field_of(r#"{"target": {"preset": "line"}, "fluid": {"viscosity_pa_s": -1}}"#),
        "fluid.viscosity_pa_s"
    );
    assert_eq!(
        field_of(
            r#"{"target": {"preset": "line"}, "training": {"episodes": 0, "init": "scratch"}}"#
        ),
        "training.episodes"
    );
    assert_eq!(
        field_of(r#"{"target": {"preset": "line"}, "training": {"gamma": 1.5}}"#),
        "training.gamma"
    );
    assert_eq!(
        field_of(r#"{"target": {"preset": "line"}, "configuration": "honey"}"#),
        "configuration"
    );
    assert_eq!(
        field_of(r#"{"target": {"points_m": [[0, 0]]}}"#),
        "target.points_m"
    );
    assert_eq!(
        field_of(r#"{"target": {"points_m": [[0, 0], [1]]}}"#),
        "target"
    );
    assert_eq!(
        field_of(r#"{"target": {"svg": "<svg/>", "preset": "x"}}"#),
        "target"
    );
    assert_eq!(
        field_of(r#"{"target": {"preset": "line"}, "spec_version": 2}"#),
        "spec_version"
    );
    assert_eq!(field_of(r#"{"target": {"preset": "line"}"#), "(body)");
}

#[test]
fn non_finite_points_are_refused_with_their_index() {
    let spec = JobSpec::new(TargetSpec::Points {
        points_m: vec![[0.0, 0.0], [f64::NAN, 1.0]],
    });
    let err = spec.normalised().unwrap_err();
    assert_eq!(err.field, "target.points_m[1]");
    assert!(err.reason.contains("finite"), "{err}");
}

#[test]
fn min_height_above_max_is_refused() {
    let err = JobSpec::from_json(
        r#"{"target": {"preset": "line"}, "nozzle": {"min_height_m": 0.2, "max_height_m": 0.1, "height_m": 0.15}}"#,
    )
    .unwrap()
    .normalised()
    .unwrap_err();
    assert_eq!(err.field, "nozzle.min_height_m");
}

#[test]
fn a_replay_start_below_one_minibatch_is_refused_by_name() {
    // The trainer draws its first minibatch at replay_start_size samples: fewer than
    // batch_size would fail the job after it was accepted, so the spec refuses it.
    let e = JobSpec::from_json(
        r#"{"target": {"preset": "line"}, "training": {"batch_size": 128, "replay_start_size": 64}}"#,
    )
    .unwrap()
    .normalised()
    .unwrap_err();
    assert_eq!(e.field, "training.replay_start_size");
    assert!(e.reason.contains("[128,"), "{}", e.reason);
}
