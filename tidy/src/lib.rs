//! Workspace invariants that no compiler checks: which crate may depend on which.
//!
//! The rules are the "Dependency rules (Architecture Invariants)" of the design: the physics and
//! pattern crates stay pure leaves, the printing task (`printing`) links no libtorch, only
//! `trainer` (and what builds on it) links libtorch, the
//! server never reaches the trainer, the simulator or tch, even transitively, so that the service
//! builds and tests without libtorch. The rules are read from the `Cargo.toml` files themselves,
//! so a new dependency that breaks them fails `cargo test`.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::{Path, PathBuf};

/// One workspace package as its manifest declares it.
#[derive(Debug, Clone)]
pub struct Package {
    /// The package name (`[package] name`).
    pub name: String,
    /// Every dependency name in `[dependencies]`, `[dev-dependencies]` and `[build-dependencies]`,
    /// including target-specific tables, with the table it came from.
    pub dependencies: Vec<(String, DependencyKind)>,
}

/// Which dependency table an entry came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum DependencyKind {
    /// `[dependencies]`: part of the library and its binaries.
    Normal,
    /// `[dev-dependencies]`: only the package's own tests, benches and examples.
    Dev,
    /// `[build-dependencies]`: the build script.
    Build,
}

/// A manifest that cannot be read or understood.
#[derive(Debug)]
pub struct ManifestError {
    /// The manifest's path.
    pub path: PathBuf,
    /// What went wrong.
    pub reason: String,
}

impl fmt::Display for ManifestError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.path.display(), self.reason)
    }
}

impl std::error::Error for ManifestError {}

fn read_toml(path: &Path) -> Result<toml::Table, ManifestError> {
    let text = std::fs::read_to_string(path).map_err(|e| ManifestError {
        path: path.to_owned(),
        reason: e.to_string(),
    })?;
    text.parse::<toml::Table>().map_err(|e| ManifestError {
        path: path.to_owned(),
        reason: e.to_string(),
    })
}

fn collect_tables(table: &toml::Table, out: &mut Vec<(String, DependencyKind)>) {
    for (key, kind) in [
        ("dependencies", DependencyKind::Normal),
        ("dev-dependencies", DependencyKind::Dev),
        ("build-dependencies", DependencyKind::Build),
    ] {
        if let Some(deps) = table.get(key).and_then(|v| v.as_table()) {
            for (name, spec) in deps {
                // `foo = { package = "bar" }` renames: the rule is about the real package.
                let real = spec.get("package").and_then(|p| p.as_str()).unwrap_or(name);
                out.push((real.to_owned(), kind));
            }
        }
    }
}

/// Reads every member of the workspace whose root manifest is `workspace_manifest`.
pub fn read_workspace(workspace_manifest: &Path) -> Result<Vec<Package>, ManifestError> {
    let root = read_toml(workspace_manifest)?;
    let dir = workspace_manifest.parent().unwrap_or(Path::new("."));
    let members = root
        .get("workspace")
        .and_then(|w| w.get("members"))
        .and_then(|m| m.as_array())
        .ok_or_else(|| ManifestError {
            path: workspace_manifest.to_owned(),
            reason: "no [workspace] members list".into(),
        })?;
    let mut packages = Vec::new();
    for member in members {
        let member = member.as_str().ok_or_else(|| ManifestError {
            path: workspace_manifest.to_owned(),
            reason: "a workspace member is not a string".into(),
        })?;
        let path = dir.join(member).join("Cargo.toml");
        let manifest = read_toml(&path)?;
        let name = manifest
            .get("package")
            .and_then(|p| p.get("name"))
            .and_then(|n| n.as_str())
            .ok_or_else(|| ManifestError {
                path: path.clone(),
                reason: "no [package] name".into(),
            })?
            .to_owned();
        let mut dependencies = Vec::new();
        collect_tables(&manifest, &mut dependencies);
        if let Some(targets) = manifest.get("target").and_then(|t| t.as_table()) {
            for target in targets.values().filter_map(|t| t.as_table()) {
                collect_tables(target, &mut dependencies);
            }
        }
        packages.push(Package { name, dependencies });
    }
    Ok(packages)
}

/// What one package may not reach.
#[derive(Debug, Clone)]
pub struct Rule {
    /// The package the rule is about.
    pub package: &'static str,
    /// Workspace packages it may depend on directly (any other workspace package is refused).
    pub allowed_internal: &'static [&'static str],
    /// Crates it may not depend on directly, nor through any workspace package it depends on.
    pub forbidden: &'static [&'static str],
    /// Whether `forbidden` also covers dev-dependencies (true where "its tests build without X").
    pub forbid_in_dev: bool,
}

/// The dependency rules of the design, one per package.
pub const RULES: &[Rule] = &[
    Rule {
        package: "viscous-thread",
        allowed_internal: &[],
        forbidden: &[
            "tch",
            "torch-sys",
            "sqlx",
            "tokio",
            "axum",
            "hyper",
            "reqwest",
            "futures",
        ],
        forbid_in_dev: true,
    },
    Rule {
        package: "pattern",
        allowed_internal: &[],
        forbidden: &[
            "tch",
            "torch-sys",
            "sqlx",
            "tokio",
            "axum",
            "hyper",
            "reqwest",
            "futures",
            "nalgebra",
        ],
        forbid_in_dev: true,
    },
    Rule {
        package: "printing",
        allowed_internal: &["viscous-thread", "pattern"],
        forbidden: &[
            "tch",
            "torch-sys",
            "trainer",
            "sqlx",
            "tokio",
            "axum",
            "hyper",
            "jobs",
        ],
        forbid_in_dev: true,
    },
    Rule {
        // From a job spec to the printing task: shared by the worker and the Python package.
        package: "setup",
        allowed_internal: &["jobs", "printing", "pattern", "viscous-thread"],
        forbidden: &["tch", "torch-sys", "trainer", "worker", "axum", "server"],
        forbid_in_dev: true,
    },
    Rule {
        // The Python package: the printing task without libtorch (its wheel links none).
        package: "ropetrick-py",
        allowed_internal: &["setup", "jobs", "printing", "pattern", "viscous-thread"],
        forbidden: &["tch", "torch-sys", "trainer", "worker", "axum", "server"],
        forbid_in_dev: true,
    },
    Rule {
        package: "trainer",
        allowed_internal: &["viscous-thread", "pattern", "printing"],
        forbidden: &["sqlx", "tokio", "axum", "hyper", "jobs"],
        forbid_in_dev: true,
    },
    Rule {
        package: "jobs",
        allowed_internal: &[],
        forbidden: &["tch", "torch-sys", "nalgebra", "axum"],
        forbid_in_dev: true,
    },
    Rule {
        // The API: printability advice runs the simulator (setup), never libtorch.
        package: "server",
        allowed_internal: &["jobs", "pattern", "setup", "printing", "viscous-thread"],
        forbidden: &["tch", "torch-sys", "trainer", "worker"],
        forbid_in_dev: true,
    },
    Rule {
        package: "worker",
        allowed_internal: &[
            "jobs",
            "setup",
            "trainer",
            "printing",
            "viscous-thread",
            "pattern",
        ],
        forbidden: &["axum", "server"],
        forbid_in_dev: false,
    },
    Rule {
        // The user-facing binary: `serve` and the non-learning commands never load libtorch;
        // `train` and `worker` hand over to `ropetrick-learn`.
        package: "ropetrick",
        allowed_internal: &[
            "server",
            "jobs",
            "setup",
            "printing",
            "pattern",
            "viscous-thread",
        ],
        forbidden: &["tch", "torch-sys", "trainer", "worker"],
        forbid_in_dev: true,
    },
    Rule {
        package: "ropetrick-learn",
        allowed_internal: &["worker", "jobs", "trainer"],
        forbidden: &["axum", "server"],
        forbid_in_dev: false,
    },
];

/// A broken rule, in words a developer can act on.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct Violation(pub String);

/// Checks `packages` against `rules`; an empty result means every rule holds.
pub fn check(packages: &[Package], rules: &[Rule]) -> Vec<Violation> {
    let by_name: BTreeMap<&str, &Package> = packages.iter().map(|p| (p.name.as_str(), p)).collect();
    let mut violations = BTreeSet::new();
    for rule in rules {
        let Some(package) = by_name.get(rule.package) else {
            violations.insert(Violation(format!(
                "rule for `{}`: no such workspace package",
                rule.package
            )));
            continue;
        };
        for (dep, kind) in &package.dependencies {
            if by_name.contains_key(dep.as_str())
                && *kind == DependencyKind::Normal
                && !rule.allowed_internal.contains(&dep.as_str())
            {
                violations.insert(Violation(format!(
                    "`{}` depends on workspace package `{dep}`, which the design does not allow",
                    rule.package
                )));
            }
        }
        // Walk the closure of normal dependencies through workspace packages; the package's own
        // dev-dependencies join the walk where the rule says its tests must stay clean too.
        let mut stack: Vec<(&str, Vec<String>)> = package
            .dependencies
            .iter()
            .filter(|(_, kind)| *kind != DependencyKind::Dev || rule.forbid_in_dev)
            .map(|(dep, _)| (dep.as_str(), vec![rule.package.to_owned()]))
            .collect();
        let mut seen = BTreeSet::new();
        while let Some((dep, path)) = stack.pop() {
            if !seen.insert(dep) {
                continue;
            }
            if rule.forbidden.contains(&dep) {
                violations.insert(Violation(format!(
                    "`{}` reaches forbidden crate `{dep}` via {}",
                    rule.package,
                    path.join(" -> ")
                )));
            }
            if let Some(inner) = by_name.get(dep) {
                let mut next_path = path.clone();
                next_path.push(dep.to_owned());
                for (d, kind) in &inner.dependencies {
                    if *kind == DependencyKind::Normal {
                        stack.push((d.as_str(), next_path.clone()));
                    }
                }
            }
        }
    }
    violations.into_iter().collect()
}
