//! What the binaries (`agent`, `sim-world`, `mission`, `deformo-router`, `deformo-zping`) share
//! around their `run`: argument parsing, logging, the tokio runtime, and the mapping of errors
//! to exit statuses (0 success, 2 bad input, 1 anything else); [`args`], the command-line value
//! parsers. Out of `mission-net`, so that the team's network library carries no logging set-up
//! or process helpers (issue 21).

pub mod args;

use std::error::Error;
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
/// so that log files stay plain text; and counts the messages Zenoh's access control refuses
/// ([`mission_net::tls::AclCounter`]: its own filter, so `RUST_LOG` does not switch it off).
pub fn init_tracing() {
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;
    use tracing_subscriber::Layer;
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn"));
    let log = tracing_subscriber::fmt::layer()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_filter(filter);
    let acl = AclLayer::default().with_filter(
        tracing_subscriber::filter::Targets::new().with_target(mission_net::tls::ACL_TARGET, tracing::Level::TRACE),
    );
    let _ = tracing_subscriber::registry().with(log).with(acl).try_init();
}

/// The Zenoh runtime this process uses unless `ZENOH_RUNTIME` says otherwise: one worker
/// thread for all of zenoh's pools (application, accept, transmit, receive, network) instead
/// of six. A team of many processes on a few cores spends its time switching between threads,
/// not in any of them: with 100 agents on 2 cores every extra thread is a context switch per
/// message (BENCHMARKS.md, issue 10). Call before the first Zenoh call.
pub const LEAN_ZENOH_RUNTIME: &str =
    "(app: (worker_threads: 1), acc: (handover: app), tx: (handover: app), rx: (handover: app), net: (handover: app))";

/// Sets `ZENOH_RUNTIME` to [`LEAN_ZENOH_RUNTIME`] unless the user set it; in secure mode
/// (`secure`: `--tls` given) always, overriding the user's with a warning. Zenoh 1.10's TLS link
/// reads and writes one rustls stream from two tasks without a lock (eclipse-zenoh/zenoh#2557):
/// on several threads a write that meets a read in progress fails ("handshake not complete")
/// and the link closes — measured here, the team lost its links within seconds in half the
/// runs. On one worker thread the two never run at once. Must run while the process has one
/// thread (first thing in `main`).
pub fn lean_zenoh_runtime(secure: bool) {
    zenoh_runtime(LEAN_ZENOH_RUNTIME, secure);
}

/// The router's Zenoh runtime in open mode: receiving, routing and the rest on one thread,
/// transmitting on another. On one thread a large message's fragments wait to be forwarded for
/// a transmit task that cannot run while they wait, and are dropped (BENCHMARKS.md, issue 24);
/// agents and the world never forward.
pub const ROUTER_ZENOH_RUNTIME: &str =
    "(app: (worker_threads: 1), acc: (handover: app), rx: (handover: app), net: (handover: app), tx: (worker_threads: 1))";

/// Sets `ZENOH_RUNTIME` to `open` unless the user set it; in secure mode to
/// [`LEAN_ZENOH_RUNTIME`] always (see [`lean_zenoh_runtime`]). Must run while the process has
/// one thread.
pub fn zenoh_runtime(open: &str, secure: bool) {
    match std::env::var("ZENOH_RUNTIME") {
        Ok(v) if secure && v != LEAN_ZENOH_RUNTIME => {
            eprintln!(
                "warning: ZENOH_RUNTIME={v:?} replaced by one worker thread: zenoh's TLS link is unsafe on several (eclipse-zenoh/zenoh#2557)"
            );
            std::env::set_var("ZENOH_RUNTIME", LEAN_ZENOH_RUNTIME);
        }
        Ok(_) => {}
        Err(_) => std::env::set_var("ZENOH_RUNTIME", if secure { LEAN_ZENOH_RUNTIME } else { open }),
    }
}

/// Runs `main` on a one-worker tokio runtime (zenoh refuses the current-thread one) and turns
/// its error into a one-line message and an exit status. Any error that can be seen as a
/// standard error will do: a binary's `anyhow::Error`, or a boxed typed error. Seen, not
/// converted: `anyhow::Error` boxed into a `Box<dyn Error>` hides its root error's type (the
/// box is anyhow's wrapper, whose `source()` skips the root), so a `BadInput` came out as
/// exit 1 instead of 2; its `as_ref()` is the root itself.
pub fn block_on<E>(main: impl Future<Output = Result<ExitCode, E>>) -> ExitCode
where
    E: AsRef<dyn Error + Send + Sync + 'static>,
{
    let rt = match tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: starting the runtime: {e}");
            return ExitCode::from(1);
        }
    };
    match rt.block_on(main) {
        Ok(code) => code,
        Err(e) => exit_with(e.as_ref()),
    }
}

/// Runs `main` as a task on Zenoh's own runtime, the one thread that also runs Zenoh's
/// callbacks, links and timers (with [`LEAN_ZENOH_RUNTIME`]; call [`lean_zenoh_runtime`]
/// first), and maps its result as [`block_on`] does. A driver whose callbacks hand work to its
/// loop then wakes a task on the same thread, not another thread: no futex, no context switch
/// per message (issue 24). The calling thread only waits for the task. The driver must not
/// block that thread: file writes go to a thread of their own, and so does any push that may
/// block on a full transmit queue, since the transmit task that would drain it runs on this
/// same thread. Zenoh gives up on such a push after `wait_before_close` (5 s) and closes the
/// link: a query's reply inherits the query's blocking congestion control (the world answers
/// its mission queries from a thread of its own); our publications are droppable.
pub fn run_on_zenoh<E>(main: impl Future<Output = Result<ExitCode, E>> + Send + 'static) -> ExitCode
where
    E: AsRef<dyn Error + Send + Sync + 'static> + Send + 'static,
{
    use zenoh::internal::runtime::ZRuntime;
    let task = ZRuntime::Application.spawn(main);
    match ZRuntime::Application.block_on(task) {
        Ok(Ok(code)) => code,
        Ok(Err(e)) => exit_with(e.as_ref()),
        // A panic stays a panic (its message is already printed), as on the main thread.
        Err(e) if e.is_panic() => std::panic::resume_unwind(e.into_panic()),
        Err(e) => {
            eprintln!("error: the main task ended: {e}");
            ExitCode::from(1)
        }
    }
}

/// Ends this process if the one that started it goes away, in every phase of its life (also
/// while it is still waiting for a mission or claiming an id). The normal loops notice within a
/// control tick and stop cleanly; this chore (on the chores thread, [`mission_net::chores`])
/// only forces the exit if they have not done so 2 s later.
pub fn exit_with_parent() {
    let parent = std::os::unix::process::parent_id();
    let mut gone_at: Option<std::time::Instant> = None;
    let watch = move || {
        if !mission_net::parent_gone(parent) {
            return;
        }
        let since = *gone_at.get_or_insert_with(std::time::Instant::now);
        if since.elapsed() >= std::time::Duration::from_secs(2) {
            eprintln!("parent process {parent} is gone: exiting");
            std::process::exit(0);
        }
    };
    if let Err(e) = mission_net::chores::every(std::time::Duration::from_millis(100), watch) {
        eprintln!("warning: cannot watch the parent process: {e}");
    }
}

/// Prints an error on one line and returns its exit status ([`mission::exit::describe`]).
pub fn exit_with(e: &(dyn Error + 'static)) -> ExitCode {
    let (status, msg) = mission::exit::describe(e);
    eprintln!("error: {msg}");
    ExitCode::from(status)
}

/// [`mission_net::tls::AclCounter`] as a tracing layer.
#[derive(Default)]
pub struct AclLayer(mission_net::tls::AclCounter);

impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for AclLayer {
    fn on_event(&self, event: &tracing::Event<'_>, _: tracing_subscriber::layer::Context<'_, S>) {
        self.0.observe(event);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mission_net::tls::acl_denied;

    #[test]
    fn the_counter_counts_refused_messages_not_cache_fills() {
        use tracing_subscriber::layer::SubscriberExt;
        let sub = tracing_subscriber::registry().with(AclLayer::default());
        let before = acl_denied();
        tracing::subscriber::with_default(sub, || {
            // Zenoh's sequence when it meets a new key: the cache fill, nine decisions.
            for _ in 0..2 {
                tracing::trace!(target: "acl", "ACL (ingress): caching permissions for `{}` ...", "k/1");
                for deny in [true, false, true, true, false, true, true, true, false] {
                    if deny {
                        tracing::trace!(target: "acl", "{} on {} is unauthorized to {} on {}", "z", "s", "Put", "k/1");
                    } else {
                        tracing::trace!(target: "acl", "{} on {} is authorized to {} on {}", "z", "s", "Put", "k/1");
                    }
                }
            }
            assert_eq!(acl_denied(), before, "cache fills are no refusals");
            tracing::trace!(target: "acl", "Using cached result: {} is unauthorized to {} on {}", "z", "Put", "k/1");
            tracing::trace!(target: "acl", "Using cached result: {} is authorized to {} on {}", "z", "Put", "k/1");
            assert_eq!(acl_denied(), before + 1);
            // A message on a key without a cache: one decision.
            tracing::trace!(target: "acl", "{} on {} is unauthorized to {} on {}", "z", "s", "Put", "k/2");
            assert_eq!(acl_denied(), before + 2);
        });
    }

    #[derive(Debug, thiserror::Error)]
    #[error("opening")]
    struct Outer(#[source] mission_net::NetError);

    #[test]
    fn an_error_from_any_layer_keeps_its_exit_status() {
        type Boxed = Box<dyn Error + Send + Sync>;
        let bad = Outer(mission_net::NetError::AddressInUse(BadInput("port 7448 in use".into())));
        assert_eq!(block_on(async { Err::<ExitCode, Boxed>(Box::new(bad)) }), ExitCode::from(2));
        let other = Outer(mission_net::NetError::Zenoh("boom".into()));
        assert_eq!(block_on(async { Err::<ExitCode, Boxed>(Box::new(other)) }), ExitCode::from(1));
        assert_eq!(block_on(async { Ok::<_, Boxed>(ExitCode::SUCCESS) }), ExitCode::SUCCESS);
    }
}
