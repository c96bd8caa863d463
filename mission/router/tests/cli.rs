//! The network binaries' command lines (`deformo-router`, `deformo-zping`): help is exit 0,
//! an unknown option exit 2. (Being an integration test also makes `cargo test` build the
//! binaries themselves, which `mission run` and the end-to-end harness run.)

use std::process::Command;

fn run(exe: &str, args: &[&str]) -> std::process::Output {
    Command::new(exe).args(args).env_clear().output().expect("running the binary")
}

#[test]
fn help_exits_0_and_an_unknown_option_exits_2() {
    for exe in [env!("CARGO_BIN_EXE_deformo-router"), env!("CARGO_BIN_EXE_deformo-zping")] {
        let help = run(exe, &["--help"]);
        assert_eq!(help.status.code(), Some(0), "{exe}: {help:?}");
        // Each says what it is, not what its package or its flattened arguments are.
        let text = String::from_utf8_lossy(&help.stdout);
        assert!(!text.starts_with("Zenoh arguments") && !text.contains("(`deformo-zping`)"), "{exe}: {text}");
        let bad = run(exe, &["--no-such-option"]);
        assert_eq!(bad.status.code(), Some(2), "{exe}: {bad:?}");
    }
}
