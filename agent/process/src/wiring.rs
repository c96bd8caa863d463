//! The robot's machine (`agent::robot::Robot`) wired to a session: the subscribers whose
//! callbacks feed it under a mutex, and the publishers of what it hands back. The machine
//! decides; this moves bytes.

use std::sync::{Arc, Mutex};
use std::time::Instant;

use agent::node::{AgentNode, Input};
use agent::robot::{self, Transmit};
use agent::ros2::RobotPort;
use mission::keys::Topic;
use mission::wire;
use mission_net::driver::{control_publisher, declare_incoming};
use mission_net::tls::acl_denied;
use mission_net::Keys;
use zenoh::pubsub::Publisher;
use zenoh::qos::Priority;
use zenoh::sample::{Locality, SampleKind};
use zenoh::Wait;

/// What Zenoh's callbacks and the timer loop share: the machine, which outlives sessions, and
/// the current session's publishers.
pub struct Robot {
    pub machine: robot::Robot,
    /// The current session's publishers (`None` between sessions: nothing is published).
    pub pubs: Option<Pubs>,
    team: String,
    clock: Instant,
    /// The deadline the timer loop sleeps until; a callback that makes the machine's timeout
    /// earlier (a delayed pose, say) wakes the loop.
    pub armed: f64,
    wake: Arc<tokio::sync::Notify>,
}

/// The agent's publishers, one per topic it speaks on.
pub struct Pubs {
    cmd: Publisher<'static>,
    pose: Publisher<'static>,
    event: Publisher<'static>,
    stats: Publisher<'static>,
    /// ROS 2: our robot's velocity topic, and the session for the dead man's switch's zeros on
    /// other robots' topics (rare: put, not declared).
    ros_cmd: Option<Publisher<'static>>,
    session: zenoh::Session,
}

/// The subscribers and declared keys of one session (dropping them undeclares them).
pub type Subs = Vec<Box<dyn std::any::Any + Send>>;

pub fn lock(robot: &Mutex<Robot>) -> std::sync::MutexGuard<'_, Robot> {
    // A panic elsewhere must not silence the robot: the state is still consistent between
    // calls (each call runs to completion or not at all under the lock).
    robot.lock().unwrap_or_else(|e| e.into_inner())
}

impl Robot {
    /// The machine, shared, with nowhere to publish yet; `wake` wakes the timer loop.
    pub fn shared(
        node: AgentNode,
        port: Option<RobotPort>,
        team: &str,
        clock: Instant,
        wake: Arc<tokio::sync::Notify>,
    ) -> Arc<Mutex<Robot>> {
        let machine = robot::Robot::new(node, port, acl_denied());
        Arc::new(Mutex::new(Robot { machine, pubs: None, team: team.to_string(), clock, armed: f64::INFINITY, wake }))
    }

    /// Gives the machine one event at the driver's clock, publishes what it answers (a
    /// sensing's command at once) and wakes the timer loop if its timeout came earlier.
    pub fn with(&mut self, event: impl FnOnce(&mut robot::Robot, f64)) {
        event(&mut self.machine, self.clock.elapsed().as_secs_f64());
        self.flush();
        if self.machine.poll_timeout().is_some_and(|t| t < self.armed) {
            self.wake.notify_one();
        }
    }

    pub fn timeout(&mut self) {
        self.with(|m, now| m.handle_timeout(now, acl_denied()));
    }

    /// Publishes what the machine hands back (nothing while no session has publishers).
    fn flush(&mut self) {
        while let Some(t) = self.machine.poll_transmit() {
            let Some(pubs) = &self.pubs else { continue };
            let (what, result) = match t {
                Transmit::Ros(t) => {
                    let attachment = t.attachment.to_vec();
                    let result = match (&t.key, &pubs.ros_cmd) {
                        (None, Some(own)) => own.put(t.payload).attachment(attachment).wait(),
                        (Some(key), _) => pubs.session.put(key, t.payload).attachment(attachment).wait(),
                        (None, None) => continue,
                    };
                    ("velocity command", result)
                }
                Transmit::Team(t) => {
                    let publisher = match t.topic {
                        Topic::Pose(_) => &pubs.pose,
                        Topic::Cmd(_) => &pubs.cmd,
                        Topic::Event(_) => &pubs.event,
                        Topic::Stats(_) => &pubs.stats,
                        // An agent node publishes only its own robot's topics.
                        other => {
                            tracing::error!(topic = ?other, "an agent has nothing to publish there");
                            continue;
                        }
                    };
                    // A synchronous put: it only queues the bytes for Zenoh's transmit task
                    // (dropped, not waited for, when the link is congested).
                    ("message", publisher.put(wire::encode(&self.team, &t.body)).wait())
                }
            };
            if let Err(e) = result {
                tracing::warn!(error = %e, "{what} not published");
            }
        }
    }
}

/// Declares the robot's publishers and subscribers on `session`.
pub async fn declare(session: &zenoh::Session, keys: &Keys, robot: &Arc<Mutex<Robot>>) -> zenoh::Result<Subs> {
    let (n, id, listen, ros) = {
        let r = lock(robot);
        let m = r.machine.node().core().mission();
        (m.n() as u32, r.machine.id(), r.machine.listen_keys(), m.robots.clone())
    };
    let peers = (0..n).filter(|&j| j != id).map(|j| keys.pose(j));
    let incoming = declare_incoming(session, peers.chain(listen.iter().cloned())).await?;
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
    };
    lock(robot).pubs = Some(pubs);

    // What arrives is handled in Zenoh's callback, on Zenoh's thread: no channel, no wake-up
    // of another thread per message (a 100-robot team receives 99 poses per tick per robot).
    let on_message = |robot: Arc<Mutex<Robot>>| {
        move |s: zenoh::sample::Sample| {
            // The size first: an oversized payload (which may arrive in fragments) is not
            // even made contiguous.
            if s.payload().len() > wire::MAX_MESSAGE_BYTES {
                lock(&robot).with(|m, now| m.handle(now, Input::Dropped { reason: "too-large", n: 1 }));
                return;
            }
            let bytes = s.payload().to_bytes();
            lock(&robot).with(|m, now| m.handle_sample(now, s.key_expr().as_str(), &bytes));
        }
    };
    // Our robot's sensing (the world's `sense/<i>`, or a ROS 2 robot's pose topic) and a ROS 2
    // team's switches and goals.
    let mut subs: Subs = Vec::new();
    for key in listen {
        subs.push(Box::new(session.declare_subscriber(key).callback(on_message(robot.clone())).await?));
    }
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
            let up = s.kind() == SampleKind::Put;
            lock(&r).with(|m, now| m.handle(now, Input::Liveliness { key: s.key_expr().as_str(), up }))
        })
        .await?;
    subs.extend([Box::new(poses) as Box<dyn std::any::Any + Send>, Box::new(alive), Box::new(incoming)]);
    // A ROS 2 robot's agent: its node in the robot's namespace, the session's only node.
    let tokens = lock(robot).machine.graph_tokens(&session.zid().to_string());
    for token in tokens {
        subs.push(Box::new(session.liveliness().declare_token(token).await?));
    }
    Ok(subs)
}
