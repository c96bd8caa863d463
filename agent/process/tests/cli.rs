//! The `agent` binary's command line as a user meets it: help is exit 0, bad input is exit 2
//! naming what is wrong. (Being an integration test also makes `cargo test` build the binary
//! itself, which the end-to-end harness runs: see `tests/src/lib.rs::bin_dir`.)

use std::process::Command;

fn agent(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_agent")).args(args).env_clear().output().expect("running agent")
}

#[test]
fn help_exits_0() {
    let out = agent(&["--help"]);
    assert_eq!(out.status.code(), Some(0), "{out:?}");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("--id"), "{out:?}");
    // Written for users: what the program is, not how it is built.
    assert!(text.starts_with("One robot of a deformo team") && !text.contains("driver"), "{text}");
}

#[test]
fn a_bad_id_is_exit_2_naming_it() {
    let out = agent(&["--team", "t", "--id", "seven"]);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("seven"), "{out:?}");
}
