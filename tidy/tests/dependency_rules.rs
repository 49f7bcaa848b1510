//! The workspace's Cargo.toml files obey the dependency rules of ARCHITECTURE.md ("Invariants").

use std::path::Path;
use tidy::{DependencyKind, Package, RULES, check, read_workspace};

fn workspace_manifest() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../Cargo.toml")
}

#[test]
fn workspace_obeys_the_dependency_rules() {
    let packages = read_workspace(&workspace_manifest()).expect("workspace manifests parse");
    let violations = check(&packages, RULES);
    assert!(
        violations.is_empty(),
        "dependency rules broken:\n{}",
        violations
            .iter()
            .map(|v| v.0.as_str())
            .collect::<Vec<_>>()
            .join("\n")
    );
}

#[test]
fn every_rule_names_a_real_package() {
    let packages = read_workspace(&workspace_manifest()).expect("workspace manifests parse");
    for rule in RULES {
        assert!(
            packages.iter().any(|p| p.name == rule.package),
            "rule for unknown package {}",
            rule.package
        );
    }
}

fn package(name: &str, deps: &[(&str, DependencyKind)]) -> Package {
    Package {
        name: name.into(),
        dependencies: deps.iter().map(|(d, k)| (d.to_string(), *k)).collect(),
    }
}

#[test]
fn a_server_that_reaches_tch_through_pattern_is_caught() {
    // The check must see through workspace packages, not only direct entries.
    let packages = vec![
        package(
            "server",
            &[
                ("jobs", DependencyKind::Normal),
                ("pattern", DependencyKind::Normal),
            ],
        ),
        package("jobs", &[]),
        package("pattern", &[("tch", DependencyKind::Normal)]),
        package("viscous-thread", &[]),
        package("trainer", &[]),
        package("worker", &[]),
    ];
    let violations = check(&packages, RULES);
    assert!(
        violations.iter().any(|v| v
            .0
            .contains("`server` reaches forbidden crate `tch` via server -> pattern")),
        "{violations:?}"
    );
    assert!(
        violations
            .iter()
            .any(|v| v.0.contains("`pattern` reaches forbidden crate `tch`"))
    );
}

#[test]
fn an_undeclared_internal_edge_is_caught() {
    let packages = vec![
        package("server", &[("trainer", DependencyKind::Normal)]),
        package("jobs", &[]),
        package("pattern", &[]),
        package("viscous-thread", &[]),
        package("trainer", &[]),
        package("worker", &[]),
    ];
    let violations = check(&packages, RULES);
    assert!(violations.iter().any(|v| {
        v.0.contains("`server` depends on workspace package `trainer`")
    }));
    assert!(
        violations
            .iter()
            .any(|v| v.0.contains("`server` reaches forbidden crate `trainer`"))
    );
}

#[test]
fn a_dev_dependency_on_tch_in_the_server_is_caught() {
    let packages = vec![
        package("server", &[("tch", DependencyKind::Dev)]),
        package("jobs", &[]),
        package("pattern", &[]),
        package("viscous-thread", &[]),
        package("trainer", &[]),
        package("worker", &[]),
    ];
    assert!(
        check(&packages, RULES)
            .iter()
            .any(|v| v.0.contains("`server` reaches forbidden crate `tch`"))
    );
}
