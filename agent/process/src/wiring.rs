//! The robot's node wired to a session: the subscribers whose callbacks feed it under a mutex
//! and the publishers of what it hands back. No decision lives here; the node makes them.

use std::sync::{Arc, Mutex};
use std::time::Instant;

use agent::node::{AgentNode, Input, Transmit};
use agent::ros2::{RobotPort, RosTransmit};
use mission::keys::Topic;
use mission::wire::{self, Body};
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
    /// `[robots] kind = "ros2"`: the robot behind its ROS 2 topics, and the port's refusals
    /// already handed to the node.
    pub port: Option<RobotPort>,
    port_dropped: std::collections::BTreeMap<&'static str, u64>,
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
    /// ROS 2: our robot's velocity topic, and the session for the dead man's switch's zeros on
    /// other robots' topics (rare: put, not declared).
    ros_cmd: Option<Publisher<'static>>,
    session: zenoh::Session,
    ros_keys: Option<mission::ros2::Ros2Robots>,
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
    pub fn shared(
        node: AgentNode,
        port: Option<RobotPort>,
        team: &str,
        clock: Instant,
        wake: Arc<tokio::sync::Notify>,
    ) -> Arc<Mutex<Robot>> {
        let team = team.to_string();
        Arc::new(Mutex::new(Robot {
            node,
            port,
            port_dropped: Default::default(),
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
        if let (Input::Liveliness { key, up }, Some(port)) = (&input, self.port.as_mut()) {
            port.handle_liveliness(key, *up);
        }
        self.node.handle(now, input);
        self.flush();
        if self.poll_timeout().is_some_and(|t| t < self.armed) {
            self.wake.notify_one();
        }
    }

    /// A sample of our robot's pose topic: the node is given it at once (the port says when),
    /// and what it answers is published from this callback, as for the world's sensing.
    fn handle_pose(&mut self, payload: &[u8]) {
        let now = self.now();
        let Some(port) = self.port.as_mut() else { return };
        port.handle_pose(now, payload);
        self.feed_sensing(now);
        self.flush();
        if self.poll_timeout().is_some_and(|t| t < self.armed) {
            self.wake.notify_one();
        }
    }

    /// The sensing the port has for the node.
    fn feed_sensing(&mut self, now: f64) {
        let id = self.node.id();
        while let Some(body) = self.port.as_mut().and_then(RobotPort::poll_sensing) {
            self.node.handle(now, Input::Typed { topic: Topic::Sense(id), body });
        }
    }

    /// When the node or the port wants to be woken (node time).
    pub fn poll_timeout(&self) -> Option<f64> {
        let port = self.port.as_ref().map(RobotPort::poll_timeout);
        match (self.node.poll_timeout(), port) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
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
        if let Some(port) = self.port.as_mut() {
            port.handle_timeout(now);
            let dropped: Vec<(&'static str, u64)> = port.dropped_by_reason().iter().map(|(r, n)| (*r, *n)).collect();
            self.feed_sensing(now);
            for (reason, n) in dropped {
                let seen = self.port_dropped.entry(reason).or_default();
                if n > *seen {
                    self.node.handle(now, Input::Dropped { reason, n: n - *seen });
                    *seen = n;
                }
            }
        }
        self.node.handle_timeout(now);
        self.flush();
    }

    /// The counters' last report, published on a clean stop; a ROS 2 robot is sent a zero
    /// command first.
    pub fn shutdown(&mut self) {
        let now = self.now();
        if let Some(port) = self.port.as_mut() {
            port.shutdown(now);
        }
        self.flush();
        let last = self.node.shutdown();
        self.publish(last);
    }

    /// The robot continues in a new session `zid` (the port's publisher is a new one).
    pub fn new_session(&mut self, zid: &str) {
        if let Some(p) = self.port.as_mut() {
            p.new_session(zid);
        }
    }

    /// The session's publishers are gone (it closes): nothing is published until the next.
    pub fn unpublish(&mut self) {
        self.pubs = None;
    }

    fn flush(&mut self) {
        while let Some(t) = self.node.poll_transmit() {
            match (self.port.as_mut(), &t.body) {
                // A ROS 2 robot takes the command on its own topic, through the port.
                (Some(port), Body::Command { vel, .. }) => {
                    let now = self.clock.elapsed().as_secs_f64();
                    port.handle_command(now, *vel);
                }
                _ => self.publish(t),
            }
        }
        let ros: Vec<RosTransmit> = match self.port.as_mut() {
            Some(port) => std::iter::from_fn(|| port.poll_transmit()).collect(),
            None => return,
        };
        for t in ros {
            self.publish_ros(t);
        }
    }

    fn publish_ros(&self, t: RosTransmit) {
        let Some(pubs) = &self.pubs else { return };
        let (Some(own), Some(keys)) = (&pubs.ros_cmd, &pubs.ros_keys) else { return };
        let result = if t.robot == self.node.id() {
            own.put(t.payload).attachment(t.attachment.to_vec()).wait()
        } else {
            pubs.session.put(keys.cmd_key(t.robot), t.payload).attachment(t.attachment.to_vec()).wait()
        };
        if let Err(e) = result {
            tracing::warn!(robot = t.robot, error = %e, "velocity command not published");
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
    let ros = lock(robot).node.core().mission().robots.clone();
    let peers = (0..n).filter(|&j| j != id).map(|j| keys.pose(j));
    // A ROS 2 robot's sensing is its pose topic; the world's is `sense/<i>`.
    let sensing = match &ros {
        Some(r) => r.pose_key(id),
        None => keys.sense(id),
    };
    let incoming = declare_incoming(session, peers.chain([sensing.clone()])).await?;
    let ros_cmd = match &ros {
        Some(r) => Some(control_publisher(session, r.cmd_key(id), Priority::RealTime).await?),
        None => None,
    };
    // The command first and at the top priority: the world waits for it; the pose broadcast
    // is for the peers' next tick.
    let pubs = Pubs {
        cmd: control_publisher(session, keys.cmd(id), Priority::RealTime).await?,
        pose: control_publisher(session, keys.pose(id), Priority::InteractiveHigh).await?,
        event: session.declare_publisher(keys.event(id)).await?,
        stats: session.declare_publisher(keys.stats(id)).await?,
        ros_cmd,
        session: session.clone(),
        ros_keys: ros.clone(),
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
    let sense = match &ros {
        None => session.declare_subscriber(keys.sense(id)).callback(on_message(robot.clone())).await?,
        Some(_) => {
            let r = robot.clone();
            session
                .declare_subscriber(sensing)
                .callback(move |s: zenoh::sample::Sample| {
                    if s.payload().len() > wire::MAX_MESSAGE_BYTES {
                        lock(&r).handle(Input::Dropped { reason: "too-large", n: 1 });
                        return;
                    }
                    lock(&r).handle_pose(&s.payload().to_bytes());
                })
                .await?
        }
    };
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
    let mut subs: Subs = vec![Box::new(sense), Box::new(poses), Box::new(alive), Box::new(incoming)];
    if let Some(r) = &ros {
        // The agent's node in the robot's namespace, the session's only node.
        for token in r.graph_tokens(&session.zid().to_string(), 0, id, mission::ros2::GraphSide::Agent) {
            subs.push(Box::new(session.liveliness().declare_token(token).await?));
        }
    }
    Ok(subs)
}
