//! The robot's node wired to a session: the subscribers whose callbacks feed it under a mutex
//! and the publishers of what it hands back. No decision lives here; the node makes them.

use std::sync::{Arc, Mutex};
use std::time::Instant;

use agent::node::{AgentNode, Input, Transmit};
use mission::keys::Topic;
use mission::wire;
use mission_net::driver::{control_publisher, declare_incoming};
use mission_net::tls::acl_denied;
use mission_net::Keys;
use zenoh::pubsub::Publisher;
use zenoh::qos::Priority;
use zenoh::sample::{Locality, SampleKind};
use zenoh::Wait;

/// What Zenoh's callbacks and the timer loop share: the node, which outlives sessions, and the
/// current session's publishers.
pub struct Robot {
    pub node: AgentNode,
    pubs: Option<Pubs>,
    team: String,
    clock: Instant,
    /// The deadline the timer loop sleeps until; a callback that makes the node's timeout
    /// earlier (a delayed pose, say) wakes the loop.
    pub armed: f64,
    /// Zenoh's access-control refusals already handed to the node.
    acl_seen: u64,
    wake: Arc<tokio::sync::Notify>,
}

/// The agent's publishers, one per topic it speaks on.
struct Pubs {
    cmd: Publisher<'static>,
    pose: Publisher<'static>,
    event: Publisher<'static>,
    stats: Publisher<'static>,
}

/// The subscribers and declared keys of one session (dropping them undeclares them).
pub type Subs = Vec<Box<dyn std::any::Any + Send>>;

pub fn lock(robot: &Mutex<Robot>) -> std::sync::MutexGuard<'_, Robot> {
    // A panic elsewhere must not silence the robot: the state is still consistent between
    // calls (each call runs to completion or not at all under the lock).
    robot.lock().unwrap_or_else(|e| e.into_inner())
}

impl Robot {
    /// The node, shared, with nowhere to publish yet; `wake` wakes the timer loop.
    pub fn shared(node: AgentNode, team: &str, clock: Instant, wake: Arc<tokio::sync::Notify>) -> Arc<Mutex<Robot>> {
        let team = team.to_string();
        Arc::new(Mutex::new(Robot {
            node,
            pubs: None,
            team,
            clock,
            armed: f64::INFINITY,
            acl_seen: acl_denied(),
            wake,
        }))
    }

    fn now(&self) -> f64 {
        self.clock.elapsed().as_secs_f64()
    }

    fn handle(&mut self, input: Input<'_>) {
        let now = self.now();
        self.node.handle(now, input);
        self.flush();
        if self.node.poll_timeout().is_some_and(|t| t < self.armed) {
            self.wake.notify_one();
        }
    }

    pub fn timeout(&mut self) {
        let now = self.now();
        // What Zenoh's access control refused since, counted with the node's own refusals.
        let acl = acl_denied();
        if acl > self.acl_seen {
            self.node.handle(now, Input::Dropped { reason: "acl", n: acl - self.acl_seen });
            self.acl_seen = acl;
        }
        self.node.handle_timeout(now);
        self.flush();
    }

    /// The counters' last report, published on a clean stop.
    pub fn shutdown(&mut self) {
        let last = self.node.shutdown();
        self.publish(last);
    }

    /// The session's publishers are gone (it closes): nothing is published until the next.
    pub fn unpublish(&mut self) {
        self.pubs = None;
    }

    fn flush(&mut self) {
        while let Some(t) = self.node.poll_transmit() {
            self.publish(t);
        }
    }

    fn publish(&self, t: Transmit) {
        let Some(pubs) = &self.pubs else { return };
        let publisher = match t.topic {
            Topic::Pose(_) => &pubs.pose,
            Topic::Cmd(_) => &pubs.cmd,
            Topic::Event(_) => &pubs.event,
            Topic::Stats(_) => &pubs.stats,
            // An agent node publishes only its own robot's topics.
            other => {
                tracing::error!(topic = ?other, "an agent has nothing to publish there");
                return;
            }
        };
        // A synchronous put: it only queues the bytes for Zenoh's transmit task (dropped,
        // not waited for, when the link is congested).
        if let Err(e) = publisher.put(wire::encode(&self.team, &t.body)).wait() {
            tracing::warn!(topic = ?t.topic, error = %e, "publish failed");
        }
    }
}

/// Declares the robot's publishers and subscribers on `session`.
pub async fn declare(session: &zenoh::Session, keys: &Keys, robot: &Arc<Mutex<Robot>>) -> zenoh::Result<Subs> {
    let (n, id) = {
        let r = lock(robot);
        (r.node.core().mission().n() as u32, r.node.id())
    };
    let peers = (0..n).filter(|&j| j != id).map(|j| keys.pose(j));
    let incoming = declare_incoming(session, peers.chain([keys.sense(id)])).await?;
    // The command first and at the top priority: the world waits for it; the pose broadcast
    // is for the peers' next tick.
    let pubs = Pubs {
        cmd: control_publisher(session, keys.cmd(id), Priority::RealTime).await?,
        pose: control_publisher(session, keys.pose(id), Priority::InteractiveHigh).await?,
        event: session.declare_publisher(keys.event(id)).await?,
        stats: session.declare_publisher(keys.stats(id)).await?,
    };
    lock(robot).pubs = Some(pubs);

    // What arrives is handled in Zenoh's callback, on Zenoh's thread: no channel, no wake-up
    // of another thread per message (a 100-robot team receives 99 poses per tick per robot).
    let on_message = |robot: Arc<Mutex<Robot>>| {
        move |s: zenoh::sample::Sample| {
            // The size first: an oversized payload (which may arrive in fragments) is not
            // even made contiguous.
            if s.payload().len() > wire::MAX_MESSAGE_BYTES {
                lock(&robot).handle(Input::Dropped { reason: "too-large", n: 1 });
                return;
            }
            let bytes = s.payload().to_bytes();
            lock(&robot).handle(Input::Message { key: s.key_expr().as_str(), payload: &bytes });
        }
    };
    let sense = session.declare_subscriber(keys.sense(id)).callback(on_message(robot.clone())).await?;
    let poses = session
        .declare_subscriber(keys.poses())
        .allowed_origin(Locality::Remote)
        .callback(on_message(robot.clone()))
        .await?;
    let r = robot.clone();
    let alive = session
        .liveliness()
        .declare_subscriber(keys.alive_all())
        .history(true)
        .callback(move |s| {
            lock(&r).handle(Input::Liveliness { key: s.key_expr().as_str(), up: s.kind() == SampleKind::Put })
        })
        .await?;
    Ok(vec![Box::new(sense), Box::new(poses), Box::new(alive), Box::new(incoming)])
}
