//! ARCHITECTURE.md's invariants that a command can check: what each pure crate links. The
//! dependency graph comes from `cargo tree` (normal dependencies only, for the host), so a
//! dependency added to a pure crate, directly or through another crate, fails here.

use std::collections::BTreeSet;
use std::process::Command;

use deformo_tests::workspace;

/// The package names in `package`'s normal dependency tree (itself included).
fn linked(package: &str) -> BTreeSet<String> {
    tree(package, &[])
}

/// `package`'s own normal dependencies (and itself).
fn direct(package: &str) -> BTreeSet<String> {
    tree(package, &["--depth", "1"])
}

fn tree(package: &str, extra: &[&str]) -> BTreeSet<String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .current_dir(workspace())
        .args(["tree", "--offline", "-e", "normal", "--prefix", "none", "--format", "{p}", "-p", package])
        .args(extra)
        .output()
        .expect("running cargo tree");
    assert!(out.status.success(), "cargo tree -p {package} failed:\n{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).expect("cargo tree prints UTF-8");
    let names: BTreeSet<String> =
        text.lines().filter_map(|l| l.split_whitespace().next()).map(str::to_string).collect();
    assert!(names.contains(package), "cargo tree -p {package} did not list {package} itself:\n{text}");
    names
}

/// What no pure crate may link: the network, the async runtime, the command line, the
/// process-level error type and logging set-up.
const IO: [&str; 6] = ["zenoh", "tokio", "clap", "anyhow", "tracing-subscriber", "nix"];

fn assert_links_none(package: &str, forbidden: &[&str]) {
    let names = linked(package);
    let found: Vec<&&str> = forbidden.iter().filter(|f| names.contains(**f)).collect();
    assert!(found.is_empty(), "{package} links {found:?}; its dependency tree: {names:?}");
}

#[test]
fn mission_agent_and_sim_world_link_no_network_runtime_or_command_line() {
    for package in ["mission", "agent", "sim-world"] {
        assert_links_none(package, &IO);
    }
}

#[test]
fn the_agent_does_not_link_the_physics() {
    assert_links_none("agent", &["sim-world"]);
}

#[test]
fn the_experiments_link_no_network() {
    assert_links_none("deformo-experiments", &["zenoh", "tokio", "mission-net"]);
}

/// Issue 21: the team's network library sets up no logging and carries no process-level error
/// type, nor binaries; those live in `mission-process` and `deformo-router`. (Zenoh itself
/// links both crates: what is checked is what the library itself depends on.)
#[test]
fn the_network_library_depends_on_no_logging_set_up_or_anyhow() {
    let names = direct("mission-net");
    for f in ["tracing-subscriber", "anyhow"] {
        assert!(!names.contains(f), "mission-net depends on {f}: {names:?}");
    }
    assert!(names.contains("zenoh"), "the depth-1 tree is not what it seems: {names:?}");
}

/// Serde traits are derived only by the typed contracts ARCHITECTURE.md lists (issue 33: it said
/// "only mission::wire" while six more files derived them): a derive anywhere else in the
/// library crates fails here, so that a new contract is a deliberate, documented one.
#[test]
fn serde_is_derived_only_by_the_listed_contracts() {
    const ALLOWED: &[&str] = &[
        "mission/src/event.rs",
        "mission/src/goal.rs",
        "mission/src/rng.rs",
        "mission/src/ros2/msg.rs",
        "mission/src/ros2/team.rs",
        "mission/src/spec/fault.rs",
        "mission/src/spec/object.rs",
        "mission/src/spec/raw.rs",
        "mission/src/wire.rs",
        "mission/net/src/tls.rs",
        "mission/cli/src/procstat.rs",
        "sim-world/src/contact.rs",
        "sim-world/src/faults.rs",
        "sim-world/src/node/checkpoint.rs",
        "sim-world/src/physics.rs",
        "sim-world/src/reach.rs",
        "sim-world/src/records/write.rs",
        "sim-world/src/summary.rs",
        "sim-world/src/world.rs",
    ];
    let mut found = Vec::new();
    for (rel, text) in library_sources() {
        let derives = text.lines().any(|l| {
            let l = l.trim_start();
            l.starts_with("#[derive(") && (l.contains("Serialize") || l.contains("Deserialize"))
        });
        if derives {
            found.push(rel);
        }
    }
    assert!(found.len() >= 15, "the scan found too few files to mean anything: {found:?}");
    let stray: Vec<&String> = found.iter().filter(|f| !ALLOWED.contains(&f.as_str())).collect();
    assert!(stray.is_empty(), "serde derived outside the contracts ARCHITECTURE.md lists: {stray:?}");
}

/// Every Rust file of the library and process crates under `mission/`, `sim-world/` and
/// `agent/` (workspace-relative path and text): tests, benches and the experiments aside.
fn library_sources() -> Vec<(String, String)> {
    let root = deformo_tests::workspace();
    let mut files = Vec::new();
    let mut stack = vec![root.join("mission"), root.join("sim-world"), root.join("agent")];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap().flatten() {
            let path = entry.path();
            let rel = path.strip_prefix(&root).unwrap().to_string_lossy().to_string();
            if path.is_dir() {
                // Tests, benches and the experiments (results.json, their own records) aside.
                if !["tests", "benches", "target", "experiments", "fixtures"]
                    .contains(&entry.file_name().to_str().unwrap_or(""))
                {
                    stack.push(path);
                }
            } else if rel.ends_with(".rs") && !rel.ends_with("/tests.rs") {
                files.push((rel, std::fs::read_to_string(&path).unwrap()));
            }
        }
    }
    files.sort();
    files
}

/// The drivers stay drivers and the core files stay readable (ARCHITECTURE.md, issue 33): the
/// agent's wiring at most 200 lines, every other file of the two process crates at most 300,
/// and no library file over 800. A driver that grows is usually one that started deciding.
#[test]
fn the_drivers_and_the_core_files_stay_small() {
    let files = library_sources();
    assert!(files.len() >= 60, "the scan found too few files to mean anything: {}", files.len());
    let mut over = Vec::new();
    for (rel, text) in &files {
        let limit = if rel == "agent/process/src/wiring.rs" {
            200
        } else if rel.starts_with("agent/process/src/") || rel.starts_with("sim-world/process/src/") {
            300
        } else {
            800
        };
        let lines = text.lines().count();
        if lines > limit {
            over.push(format!("{rel}: {lines} lines (at most {limit})"));
        }
    }
    assert!(
        files.iter().any(|(rel, _)| rel == "agent/process/src/wiring.rs"),
        "the agent's wiring is not where ARCHITECTURE.md says"
    );
    assert!(over.is_empty(), "{over:#?}");
}
