//! What the two network binaries (`agent`, `sim-world`) share around their `run`: argument
//! parsing, logging, the tokio runtime, and the mapping of errors to exit statuses
//! (0 success, 2 bad input, 1 anything else).

use std::future::Future;
use std::process::ExitCode;

pub use mission::exit::BadInput;

/// Parses the command line; on `--help`/`--version` or an error, the exit code to return.
pub fn parse_args<A: clap::Parser>() -> Result<A, ExitCode> {
    A::try_parse().map_err(|e| {
        let _ = e.print();
        if e.use_stderr() {
            ExitCode::from(2)
        } else {
            ExitCode::SUCCESS
        }
    })
}

/// Logs to stderr (`RUST_LOG` filters; default `info,zenoh=warn`), coloured only on a terminal
/// so that log files stay plain text.
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .try_init();
}

/// Runs `main` on a two-worker tokio runtime (zenoh refuses the current-thread one) and turns
/// its error into a one-line message and an exit status.
pub fn block_on(main: impl Future<Output = anyhow::Result<ExitCode>>) -> ExitCode {
    let rt = match tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: starting the runtime: {e}");
            return ExitCode::from(1);
        }
    };
    match rt.block_on(main) {
        Ok(code) => code,
        Err(e) => exit_with(&e),
    }
}

/// Ends this process if the one that started it goes away, in every phase of its life (also
/// while it is still waiting for a mission or claiming an id). The normal loops notice within a
/// control tick and stop cleanly; this watchdog thread only forces the exit if they have not
/// done so 2 s later.
pub fn exit_with_parent() {
    let parent = std::os::unix::process::parent_id();
    let spawned = std::thread::Builder::new().name("parent-watch".into()).spawn(move || loop {
        std::thread::park_timeout(std::time::Duration::from_millis(100));
        if crate::parent_gone(parent) {
            std::thread::park_timeout(std::time::Duration::from_secs(2));
            eprintln!("parent process {parent} is gone: exiting");
            std::process::exit(0);
        }
    });
    if let Err(e) = spawned {
        eprintln!("warning: cannot watch the parent process: {e}");
    }
}

/// Prints an error on one line and returns its exit status ([`mission::exit::describe`]).
pub fn exit_with(e: &anyhow::Error) -> ExitCode {
    let (status, msg) = mission::exit::describe(e.as_ref());
    eprintln!("error: {msg}");
    ExitCode::from(status)
}
