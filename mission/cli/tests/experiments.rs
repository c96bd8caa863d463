//! The `experiment` subcommand as a user meets it: the real binary, a fresh directory, the exit
//! status. The experiments' claims are tested inside their modules (reduced form).

use std::path::PathBuf;
use std::process::Command;

fn mission() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_mission"));
    c.env_clear();
    c
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mission-cli-exp-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn an_experiment_writes_figures_and_numbers_into_out_name() {
    let d = temp_dir("fingertips");
    let out = mission().args(["experiment", "fingertips", "--quick", "--out"]).arg(&d).output().expect("runs");
    assert!(
        out.status.success(),
        "stdout: {}\nstderr: {}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let dir = d.join("fingertips");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("results.json")).expect("results.json")).expect("JSON");
    assert_eq!(json["runs"].as_array().map(Vec::len), Some(4));
    let svg = std::fs::read_to_string(dir.join("fingertips-errors.svg")).expect("svg");
    assert!(svg.starts_with("<svg") && svg.contains("</svg>"));
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn distributed_is_refused_as_bad_input_where_lockstep_cannot_run_the_experiment() {
    // The network sweep is about emulated delay, which the runtime's lockstep mode has not;
    // direction errors need a zero gain no mission file accepts. (The other experiments do run
    // with --distributed: tests/tests/e2e/runtime.rs checks bar gives the simulator's numbers.)
    for name in ["network", "direction-errors", "all"] {
        let d = temp_dir(&format!("distributed-{name}"));
        let out = mission().args(["experiment", name, "--distributed", "--out"]).arg(&d).output().expect("runs");
        assert_eq!(out.status.code(), Some(2), "{name}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("--distributed runs large-deformation, sheet, bar and fingertips"), "{name}: {err}");
        assert!(!d.exists(), "{name}: nothing may be written");
    }
}

#[test]
fn an_unknown_experiment_is_bad_input() {
    let out = mission().args(["experiment", "fig7", "--out", "x"]).output().expect("runs");
    assert_eq!(out.status.code(), Some(2));
}
