//! docs/contracts.md documents every field of the job spec: each key of a fully defaulted,
//! normalised spec must appear in it as `name` (backticked). A field added to the spec without
//! a line in the contracts fails here, naming the field.

use std::collections::BTreeSet;

use jobs::JobSpec;
use serde_json::Value;

/// Keys whose contents are free-form (not fields of the spec): the target (its keys depend on
/// its kind and the preset's options) and the G-code machine profile, passed as is to
/// `pattern::gcode` (documented in its own section, and empty in a defaulted spec).
const FREE_FORM: [&str; 2] = ["target", "machine"];

fn contracts_doc() -> String {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/contracts.md");
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {path}: {e}"))
}

/// Every object key under `value`, as dotted paths (`nozzle.height_m`); the contents of the
/// free-form keys are skipped, the keys themselves kept.
fn collect_keys(value: &Value, prefix: &str, out: &mut BTreeSet<String>) {
    match value {
        Value::Object(map) => {
            for (key, child) in map {
                let path = if prefix.is_empty() {
                    key.clone()
                } else {
                    format!("{prefix}.{key}")
                };
                out.insert(path.clone());
                if !FREE_FORM.contains(&path.as_str()) {
                    collect_keys(child, &path, out);
                }
            }
        }
        Value::Array(items) => {
            for item in items {
                collect_keys(item, prefix, out);
            }
        }
        _ => {}
    }
}

fn leaf(path: &str) -> &str {
    path.rsplit('.').next().unwrap_or(path)
}

#[test]
fn every_field_of_the_normalised_job_spec_is_documented() {
    let spec = JobSpec::from_json(r#"{"target": {"preset": "line"}}"#)
        .expect("a minimal spec parses")
        .normalised()
        .expect("a minimal spec normalises");
    let value = serde_json::to_value(&spec).expect("the spec serialises");
    let mut keys = BTreeSet::new();
    collect_keys(&value, "", &mut keys);
    // The walk must have seen the spec's sections and their fields, or it proves nothing.
    for expected in [
        "spec_version",
        "target",
        "fluid.viscosity_pa_s",
        "nozzle.height_m",
        "training.decision_period_s",
        "machine",
    ] {
        assert!(
            keys.contains(expected),
            "the walk missed `{expected}`: {keys:?}"
        );
    }

    let doc = contracts_doc();
    let undocumented: Vec<&String> = keys
        .iter()
        .filter(|path| !doc.contains(&format!("`{}`", leaf(path))))
        .collect();
    assert!(
        undocumented.is_empty(),
        "docs/contracts.md does not document these job spec fields (each must appear \
         backticked, as `name`): {}",
        undocumented
            .iter()
            .map(|p| p.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    );
}
