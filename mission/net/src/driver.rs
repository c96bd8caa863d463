//! The plumbing the drivers share: the inbox the world's loop reads (Zenoh's callbacks fill it
//! without blocking; the agent's driver handles messages in the callbacks instead), the
//! publishers of control traffic, the declared incoming keys, the node's timeout as a tokio
//! deadline, and the reasons to stop (Ctrl-C, SIGTERM, the parent gone). No decision lives
//! here; the nodes make them.

use std::time::{Duration, Instant};

use mission::node::Input;
use tokio::sync::mpsc;
use zenoh::sample::{Locality, SampleKind};

/// What arrived: bytes on a key, or a liveliness change.
pub enum Arrival {
    Msg { key: String, bytes: Vec<u8> },
    Alive { key: String, up: bool },
}

impl Arrival {
    /// As a node's input.
    pub fn input(&self) -> Input<'_> {
        match self {
            Arrival::Msg { key, bytes } => Input::Message { key, payload: bytes },
            Arrival::Alive { key, up } => Input::Liveliness { key, up: *up },
        }
    }
}

/// Where the subscribers' callbacks put what arrives, for the driver's loop.
pub struct Inbox {
    tx: mpsc::Sender<Arrival>,
    rx: mpsc::Receiver<Arrival>,
}

/// How many arrivals may wait for the loop; beyond that a callback drops (it must never
/// block a Zenoh thread: a blocked callback stalls the whole session).
const INBOX: usize = 8192;

impl Default for Inbox {
    fn default() -> Self {
        let (tx, rx) = mpsc::channel(INBOX);
        Inbox { tx, rx }
    }
}

impl Inbox {
    /// Subscribes to `key`; with `remote_only`, our own publications are not delivered.
    pub async fn subscribe(
        &self,
        session: &zenoh::Session,
        key: String,
        remote_only: bool,
    ) -> zenoh::Result<zenoh::pubsub::Subscriber<()>> {
        let tx = self.tx.clone();
        let origin = if remote_only { Locality::Remote } else { Locality::Any };
        session
            .declare_subscriber(key)
            .allowed_origin(origin)
            .callback(move |s| {
                let bytes = s.payload().to_bytes().into_owned();
                let _ = tx.try_send(Arrival::Msg { key: s.key_expr().as_str().into(), bytes });
            })
            .await
    }

    /// Subscribes to the liveliness tokens under `key`, those alive now included.
    pub async fn liveliness(
        &self,
        session: &zenoh::Session,
        key: String,
    ) -> zenoh::Result<zenoh::pubsub::Subscriber<()>> {
        let tx = self.tx.clone();
        session
            .liveliness()
            .declare_subscriber(key)
            .history(true)
            .callback(move |s| {
                let _ =
                    tx.try_send(Arrival::Alive { key: s.key_expr().as_str().into(), up: s.kind() == SampleKind::Put });
            })
            .await
    }

    pub async fn recv(&mut self) -> Option<Arrival> {
        self.rx.recv().await
    }
}

/// A publisher for control traffic (sensing, poses, commands): dropped rather than queued
/// when the link is congested (a newer value is coming), and batched by Zenoh rather than
/// written one message per syscall (`express` off: a router forwarding N poses then writes
/// them to each robot in one batch; express messages each take a batch of the link's small
/// queue and are dropped in bursts).
///
/// The key expression is declared to the network first, so that messages carry a numeric id
/// and every receiver resolves its subscribers once, not by matching the key's text on every
/// message.
pub async fn control_publisher(
    session: &zenoh::Session,
    key: String,
    priority: zenoh::qos::Priority,
) -> zenoh::Result<zenoh::pubsub::Publisher<'static>> {
    let ke = session.declare_keyexpr(key).await?;
    session
        .declare_publisher(ke)
        .congestion_control(zenoh::qos::CongestionControl::Drop)
        .priority(priority)
        .express(false)
        .await
}

/// Declares to the network the keys this process will receive on (each peer's pose, each
/// robot's command), kept for the session's life. Zenoh then delivers each message under a
/// numeric id this process chose, and resolves its route and subscribers once per key, not by
/// matching the key's text against every subscription on every message — the largest single
/// cost of a received pose before (perf, BENCHMARKS.md issue 10).
pub async fn declare_incoming(
    session: &zenoh::Session,
    keys: impl IntoIterator<Item = String>,
) -> zenoh::Result<Vec<zenoh::key_expr::KeyExpr<'static>>> {
    let mut out = Vec::new();
    for k in keys {
        out.push(session.declare_keyexpr(k).await?);
    }
    Ok(out)
}

/// The tokio deadline of a node's `poll_timeout` (seconds since `clock`); none is an hour off.
pub fn deadline(clock: Instant, timeout: Option<f64>) -> tokio::time::Instant {
    let at = match timeout {
        Some(t) => clock + Duration::from_secs_f64(t.max(0.0)),
        None => Instant::now() + Duration::from_secs(3600),
    };
    at.into()
}

/// The reasons a process stops: Ctrl-C, SIGTERM, and (with `--exit-with-parent`) its parent
/// gone.
pub struct Stop {
    sigint: tokio::signal::unix::Signal,
    sigterm: tokio::signal::unix::Signal,
    parent: Option<u32>,
    check: tokio::time::Interval,
}

impl Stop {
    pub fn new(exit_with_parent: bool) -> std::io::Result<Stop> {
        // The streams are made once: a loop that waits on a fresh `ctrl_c()` future every
        // iteration registers a signal listener per message.
        Ok(Stop {
            sigint: tokio::signal::unix::signal(tokio::signal::unix::SignalKind::interrupt())?,
            sigterm: tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?,
            parent: exit_with_parent.then(std::os::unix::process::parent_id),
            check: tokio::time::interval(Duration::from_millis(100)),
        })
    }

    /// Returns when the process should stop.
    pub async fn wait(&mut self) {
        loop {
            tokio::select! {
                _ = self.sigint.recv() => return,
                _ = self.sigterm.recv() => return,
                _ = self.check.tick(), if self.parent.is_some() => {
                    if self.parent.is_some_and(crate::parent_gone) {
                        tracing::info!("parent gone: stopping");
                        return;
                    }
                }
            }
        }
    }
}
