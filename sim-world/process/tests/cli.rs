//! The `sim-world` binary's command line as a user meets it: help is exit 0, bad input is
//! exit 2 naming what is wrong. (Being an integration test also makes `cargo test` build the
//! binary itself, which the end-to-end harness runs: see `tests/src/lib.rs::bin_dir`.)

use std::process::Command;

fn world(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_sim-world")).args(args).env_clear().output().expect("running sim-world")
}

#[test]
fn help_exits_0() {
    let out = world(&["--help"]);
    assert_eq!(out.status.code(), Some(0), "{out:?}");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.starts_with("The world of a deformo team") && !text.contains("driver"), "{text}");
}

#[test]
fn an_unknown_option_is_exit_2_naming_it() {
    let out = world(&["--no-such-option"]);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("--no-such-option"), "{out:?}");
}
