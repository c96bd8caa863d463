//! The plumbing the drivers share: the inbox the world's loop reads (Zenoh's callbacks fill it
//! without blocking; the agent's driver handles messages in the callbacks instead), the
//! publishers of control traffic, the declared incoming keys, the node's timeout as a tokio
//! deadline, and the reasons to stop (Ctrl-C, SIGTERM, the parent gone). No decision lives
//! here; the nodes make them.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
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

/// Which queue of the [`Inbox`] an arrival waits in. Each is bounded on its own, so that
/// garbage on one key can never cost another kind of arrival its place: a flood of forged
/// commands fills the command lane only, and a liveliness change (a robot gone, which a
/// lockstep world waits on) is never dropped for want of room behind it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Lane {
    /// Liveliness changes.
    Liveliness = 0,
    /// Commands (the control loop).
    Commands = 1,
    /// Events and counters reports.
    Reports = 2,
}

const LANES: usize = 3;
/// How many arrivals may wait in each lane; beyond that a callback drops and counts (it must
/// never block a Zenoh thread: a blocked callback stalls the whole session).
const CAPACITY: [usize; LANES] = [65_536, 8_192, 1_024];
const FULL: [&str; LANES] = ["inbox-full-liveliness", "inbox-full-commands", "inbox-full-reports"];
const TOO_LARGE: usize = LANES;

/// Where the subscribers' callbacks put what arrives, for the driver's loop, in separate
/// bounded lanes ([`Lane`]). What is dropped on the way (a full lane; a payload over the wire
/// limit, refused before it is copied) is counted, and [`Inbox::take_dropped`] hands the
/// counts to the node.
pub struct Inbox {
    tx: [mpsc::Sender<Arrival>; LANES],
    rx: [mpsc::Receiver<Arrival>; LANES],
    dropped: Arc<[AtomicU64; LANES + 1]>,
}

impl Default for Inbox {
    fn default() -> Self {
        let (tx, rx): (Vec<_>, Vec<_>) = CAPACITY.iter().map(|&c| mpsc::channel(c)).unzip();
        Inbox {
            tx: tx.try_into().unwrap_or_else(|_| unreachable!()),
            rx: rx.try_into().unwrap_or_else(|_| unreachable!()),
            dropped: Arc::new(Default::default()),
        }
    }
}

impl Inbox {
    /// Subscribes to `key` into `lane`; with `remote_only`, our own publications are not
    /// delivered.
    pub async fn subscribe(
        &self,
        session: &zenoh::Session,
        key: String,
        lane: Lane,
        remote_only: bool,
    ) -> zenoh::Result<zenoh::pubsub::Subscriber<()>> {
        let tx = self.tx[lane as usize].clone();
        let dropped = self.dropped.clone();
        let origin = if remote_only { Locality::Remote } else { Locality::Any };
        session
            .declare_subscriber(key)
            .allowed_origin(origin)
            .callback(move |s| {
                // The size first: an oversized payload is not even copied.
                if s.payload().len() > mission::wire::MAX_MESSAGE_BYTES {
                    dropped[TOO_LARGE].fetch_add(1, Ordering::Relaxed);
                    return;
                }
                let bytes = s.payload().to_bytes().into_owned();
                if tx.try_send(Arrival::Msg { key: s.key_expr().as_str().into(), bytes }).is_err() {
                    dropped[lane as usize].fetch_add(1, Ordering::Relaxed);
                }
            })
            .await
    }

    /// Subscribes to the liveliness tokens under `key`, those alive now included, into the
    /// liveliness lane.
    pub async fn liveliness(
        &self,
        session: &zenoh::Session,
        key: String,
    ) -> zenoh::Result<zenoh::pubsub::Subscriber<()>> {
        let tx = self.tx[Lane::Liveliness as usize].clone();
        let dropped = self.dropped.clone();
        session
            .liveliness()
            .declare_subscriber(key)
            .history(true)
            .callback(move |s| {
                let a = Arrival::Alive { key: s.key_expr().as_str().into(), up: s.kind() == SampleKind::Put };
                if tx.try_send(a).is_err() {
                    dropped[Lane::Liveliness as usize].fetch_add(1, Ordering::Relaxed);
                }
            })
            .await
    }

    /// The next arrival: liveliness first, then commands, then reports.
    pub async fn recv(&mut self) -> Option<Arrival> {
        let [alive, cmds, reports] = &mut self.rx;
        tokio::select! {
            biased;
            Some(a) = alive.recv() => Some(a),
            Some(a) = cmds.recv() => Some(a),
            Some(a) = reports.recv() => Some(a),
            else => None,
        }
    }

    /// What was dropped since the last call, by reason, as node inputs.
    pub fn take_dropped(&self) -> impl Iterator<Item = Input<'static>> + '_ {
        (0..=LANES).filter_map(|i| {
            let n = self.dropped[i].swap(0, Ordering::Relaxed);
            let reason = if i == TOO_LARGE { "too-large" } else { FULL[i] };
            (n > 0).then_some(Input::Dropped { reason, n })
        })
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
