//! `agent`: one robot's process. A driver that only moves bytes and timers around
//! [`agent::AgentNode`], which owns the robot's whole protocol: it gets the mission, claims the
//! robot's id, feeds the node what arrives (sensing, peers' poses, liveliness), publishes what
//! it hands back and sleeps until it asks to be woken.
//!
//! Exit status: 0 on a clean stop (SIGTERM, Ctrl-C, parent gone), 2 bad input, 1 otherwise.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use agent::node::{AgentNode, Input, Transmit};
use agent::AgentConfig;
use anyhow::Context;
use clap::Parser;
use mission::exit::BadInput;
use mission::keys::Topic;
use mission::wire;
use mission::Mission;
use mission_net::driver::{control_publisher, deadline, declare_incoming, Stop};
use mission_net::tls::{acl_denied, Identity, Want};
use mission_net::{args, process, Keys, ZenohArgs};
use zenoh::pubsub::Publisher;
use zenoh::qos::Priority;
use zenoh::sample::{Locality, SampleKind};
use zenoh::Wait;

/// One robot of a deformo team.
#[derive(Parser, Debug)]
#[command(name = "agent", version, about)]
struct Args {
    /// Robot id: 0..N-1 in the mission's shape order, or `auto` for a free id (claimed on the network).
    #[arg(long, value_parser = parse_id)]
    id: IdChoice,
    /// Team name (the mission's `name`); required unless --mission is given.
    #[arg(long)]
    team: Option<String>,
    /// Read the mission from this file instead of fetching it from the world.
    #[arg(long, value_name = "FILE")]
    mission: Option<PathBuf>,
    /// Seconds to keep asking the network for the mission before giving up.
    #[arg(long, default_value_t = 30.0, value_parser = args::seconds_arg)]
    mission_timeout_s: f64,
    /// A peer or our own sensing older than this many ms counts as stale (default: 10 control
    /// periods, at least 250 ms).
    #[arg(long, value_parser = args::millis_arg)]
    stale_ms: Option<f64>,
    /// How long (ms) a claim of an id settles before it counts: long enough for a new peer's
    /// gossip to reach the team, so two agents claiming one id at once see each other.
    #[arg(long, default_value_t = 600)]
    claim_settle_ms: u64,
    /// Seconds to wait while another session holds the requested `--id` before refusing to
    /// run a duplicate (exit 2): a holder that goes away within this time (a restarted robot's
    /// old session, a forged token) does not stop this one.
    #[arg(long, default_value_t = 10.0, value_parser = args::seconds_arg)]
    claim_wait_s: f64,
    /// Exit when the process that started this one exits (used by `mission run`).
    #[arg(long)]
    exit_with_parent: bool,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// `--id`: a number or `auto`.
#[derive(Clone, Copy, Debug)]
enum IdChoice {
    Fixed(u32),
    Auto,
}

fn parse_id(s: &str) -> Result<IdChoice, String> {
    if s == "auto" {
        return Ok(IdChoice::Auto);
    }
    s.parse().map(IdChoice::Fixed).map_err(|_| format!("{s:?} is neither a robot id (0, 1, …) nor `auto`"))
}

fn main() -> ExitCode {
    let args = match process::parse_args::<Args>() {
        Ok(a) => a,
        Err(code) => return code,
    };
    process::lean_zenoh_runtime(args.zenoh.tls.is_some());
    process::init_tracing();
    if args.exit_with_parent {
        process::exit_with_parent();
    }
    process::block_on(async { run(args).await.map(|()| ExitCode::SUCCESS) })
}

async fn run(mut args: Args) -> anyhow::Result<()> {
    let file_mission = args.mission.as_deref().map(Mission::load).transpose()?;
    let team = match (&args.team, &file_mission) {
        (Some(t), Some(m)) if *t != m.name => {
            return Err(BadInput(format!("--team {t:?} differs from the mission's name {:?}", m.name)).into())
        }
        (Some(t), _) => t.clone(),
        (None, Some(m)) => m.name.clone(),
        (None, None) => return Err(BadInput("give --team NAME (or --mission FILE)".into()).into()),
    };
    mission::spec::validate_team_name(&team).map_err(|m| BadInput(format!("--team: {m}")))?;
    let keys = Keys::new(&team);
    // In secure mode the certificate is the robot's identity: `--id auto` takes its id, a
    // fixed `--id` must be its id.
    let want_identity = match args.id {
        IdChoice::Fixed(i) => Want::Exactly(Identity::Robot(i)),
        IdChoice::Auto => Want::AnyRobot,
    };
    let id_choice = match args.zenoh.secure(want_identity, Some(&team))? {
        Some(Identity::Robot(i)) => IdChoice::Fixed(i),
        _ => args.id,
    };
    let (session, runtime) = args.zenoh.open_with_runtime().await?;
    let mission = match file_mission {
        Some(m) => m,
        None => mission_net::fetch_mission(&session, &keys, Duration::from_secs_f64(args.mission_timeout_s)).await?,
    };
    let n = mission.n();
    let want = match id_choice {
        IdChoice::Fixed(i) if i as usize >= n => {
            let msg = format!("agent id {i} is outside the mission {:?}, whose robots are 0..{}", mission.name, n - 1);
            return Err(BadInput(msg).into());
        }
        IdChoice::Fixed(i) => Some(i),
        IdChoice::Auto => None,
    };
    let settle = Duration::from_millis(args.claim_settle_ms);
    let mut cfg = AgentConfig::for_mission(&mission);
    if let Some(ms) = args.stale_ms {
        cfg.stale_after = ms / 1000.0;
    }
    let mission = Arc::new(mission);
    // The node's clock and the wall-clock time of its origin, read together: events are
    // stamped origin + node time.
    let clock = (Instant::now(), mission_net::unix_ms());
    let wait = Duration::from_secs_f64(args.claim_wait_s);
    let mut stop = Stop::new(args.exit_with_parent).context("SIGTERM handler")?;
    let mut want = want;
    let mut node: Option<AgentNode> = None;
    let mut known = None;
    let (mut session, mut runtime) = (session, runtime);
    // One round per session: a robot whose address inside its --listen-subnet changes (its
    // radio back on another address), or whose session is deaf to a linked peer, opens a new
    // session (listening at its address), keeping its node, its id and its records; the peers
    // see a new session, with nothing stale to confuse.
    loop {
        let listening = args.zenoh.listen_endpoints().ok();
        // Claim an id, declare everything the robot receives on, and only then tell the team
        // it is up: the world sends sensing to a robot from the moment it sees its token.
        let (id, token, live) = loop {
            let claim = match mission_net::claim_id(&session, &keys, n, want, settle, wait).await {
                Ok(c) => c,
                Err(e @ mission_net::ClaimError::Taken { .. }) => return Err(BadInput(e.to_string()).into()),
                Err(e) => return Err(e.into()),
            };
            let id = claim.id();
            let fresh = || AgentNode::new(mission.clone(), id, cfg, clock.0.elapsed().as_secs_f64(), clock.1);
            let robot_node = node.take().filter(|n| n.id() == id).unwrap_or_else(fresh);
            let live = declare(&session, &keys, &team, robot_node, clock.0).await?;
            match claim.go_live(&session, &keys, settle).await {
                Ok(token) => break (id, token, live),
                // Claim again: an `--id auto` agent another id, a fixed one the same id once the
                // twin is gone (or refused, after --claim-wait-s, if it stays).
                Err(e @ mission_net::ClaimError::Twin { .. }) => {
                    tracing::info!(error = %e, "claiming again");
                    node = Some(live.take_node(mission.clone(), cfg, clock));
                }
                Err(e) => return Err(e.into()),
            }
        };
        want = Some(id);
        tracing::info!(team = %team, id, zid = %session.zid(), "agent up");
        // A peer re-dials the peers it lost (a cut longer than the lease closes links for good
        // in Zenoh 1.10): see mission_net::redial. A client's router is re-dialled by Zenoh.
        let redial = if args.zenoh.mode != Some(mission_net::Mode::Client) {
            let locators = args.zenoh.dialable_locators();
            let lease_s = args.zenoh.lease_ms.unwrap_or(mission_net::ZENOH_LEASE_MS) as f64 / 1000.0;
            let r = mission_net::redial::Redial::start(
                &session,
                runtime.clone(),
                &keys,
                locators,
                n,
                lease_s,
                known.take(),
            )
            .await;
            Some(r.map_err(|e| anyhow::anyhow!("zenoh: {e}"))?)
        } else {
            None
        };
        let mut readdress = tokio::time::interval(Duration::from_secs(1));
        readdress.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let watch_address = !args.zenoh.listen_subnet.is_empty();

        // The timers (control tick, stale peers, delayed poses, counters) run here.
        let moved = loop {
            let due = {
                let mut r = lock(&live.robot);
                let due = r.node.poll_timeout();
                r.armed = due.unwrap_or(f64::INFINITY);
                due
            };
            tokio::select! {
                _ = tokio::time::sleep_until(deadline(clock.0, due)) => lock(&live.robot).timeout(),
                _ = live.wake.notified() => {}
                // A link on which Zenoh lost one side's declarations stays deaf for good: a
                // new session makes every link new (see mission_net::redial::Directory::deaf).
                _ = async { redial.as_ref().expect("guarded").deaf().await }, if redial.is_some() => break true,
                _ = readdress.tick(), if watch_address => {
                    // While the address is gone (a cut) nothing changes; a new one moves us.
                    if let Ok(now) = args.zenoh.listen_endpoints() {
                        if Some(&now) != listening.as_ref() {
                            tracing::warn!(from = ?listening, to = ?now, "this host's address changed: opening a new session there");
                            break true;
                        }
                    }
                }
                _ = stop.wait() => break false,
            }
        };
        if !moved {
            let Live { robot, subs, .. } = live;
            drop(subs);
            {
                let mut r = lock(&robot);
                let last = r.node.shutdown();
                r.publish(last);
            }
            drop((redial, token));
            let _ = session.close().await;
            return Ok(());
        }
        known = redial.as_ref().map(|r| r.directory());
        drop((redial, token));
        node = Some(live.take_node(mission.clone(), cfg, clock));
        let _ = session.close().await;
        let _ = runtime.close().await;
        drop(runtime);
        (session, runtime) = reopen(&args.zenoh).await?;
    }
}

/// Opens the robot's next session. At the same address (a deaf link, not a move) the old
/// session's listener may take a moment to be released: "address in use" is retried for up to
/// 5 s.
async fn reopen(zenoh: &ZenohArgs) -> anyhow::Result<(zenoh::Session, zenoh::internal::runtime::Runtime)> {
    let until = Instant::now() + Duration::from_secs(5);
    loop {
        match zenoh.open_with_runtime().await {
            Err(mission_net::NetError::Bad(e)) if Instant::now() < until && e.to_string().contains("cannot listen") => {
                tracing::debug!(error = %e, "the old session's listener is not released yet");
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            r => return Ok(r?),
        }
    }
}

/// What a robot's session declared, kept while it runs: the node behind the callbacks, the
/// timer loop's wake-up, and the subscribers and keys (dropping them undeclares them).
struct Live {
    robot: Arc<Mutex<Robot>>,
    wake: Arc<tokio::sync::Notify>,
    subs: Vec<Box<dyn std::any::Any + Send>>,
}

impl Live {
    /// Undeclares everything and hands the node back (for the next session).
    fn take_node(self, mission: Arc<Mission>, cfg: AgentConfig, clock: (Instant, u64)) -> AgentNode {
        drop(self.subs);
        let mut r = lock(&self.robot);
        let id = r.node.id();
        let spare = AgentNode::new(mission, id, cfg, clock.0.elapsed().as_secs_f64(), clock.1);
        std::mem::replace(&mut r.node, spare)
    }
}

/// Declares robot `node`'s publishers and subscribers on `session`.
async fn declare(
    session: &zenoh::Session,
    keys: &Keys,
    team: &str,
    node: AgentNode,
    clock: Instant,
) -> anyhow::Result<Live> {
    let n = node.core().mission().n() as u32;
    let id = node.id();

    let z = |e: zenoh::Error| anyhow::anyhow!("zenoh: {e}");
    let peers = (0..n).filter(|&j| j != id).map(|j| keys.pose(j));
    let _incoming = declare_incoming(session, peers.chain([keys.sense(id)])).await.map_err(z)?;
    // The command first and at the top priority: the world waits for it; the pose broadcast
    // is for the peers' next tick.
    let pubs = Pubs {
        cmd: control_publisher(session, keys.cmd(id), Priority::RealTime).await.map_err(z)?,
        pose: control_publisher(session, keys.pose(id), Priority::InteractiveHigh).await.map_err(z)?,
        event: session.declare_publisher(keys.event(id)).await.map_err(z)?,
        stats: session.declare_publisher(keys.stats(id)).await.map_err(z)?,
    };
    let wake = Arc::new(tokio::sync::Notify::new());
    let robot = Arc::new(Mutex::new(Robot {
        node,
        pubs,
        team: team.to_string(),
        clock,
        armed: f64::INFINITY,
        acl_seen: acl_denied(),
    }));

    // What arrives is handled in Zenoh's callback, on Zenoh's thread: no channel, no wake-up
    // of another thread per message (a 100-robot team receives 99 poses per tick per robot).
    let on_message = |robot: Arc<Mutex<Robot>>, wake: Arc<tokio::sync::Notify>| {
        move |s: zenoh::sample::Sample| {
            // The size first: an oversized payload (which may arrive in fragments) is not
            // even made contiguous.
            if s.payload().len() > wire::MAX_MESSAGE_BYTES {
                lock(&robot).handle(Input::Dropped { reason: "too-large", n: 1 }, &wake);
                return;
            }
            let bytes = s.payload().to_bytes();
            lock(&robot).handle(Input::Message { key: s.key_expr().as_str(), payload: &bytes }, &wake);
        }
    };
    let _sense = session
        .declare_subscriber(keys.sense(id))
        .callback(on_message(robot.clone(), wake.clone()))
        .await
        .map_err(z)?;
    let _poses = session
        .declare_subscriber(keys.poses())
        .allowed_origin(Locality::Remote)
        .callback(on_message(robot.clone(), wake.clone()))
        .await
        .map_err(z)?;
    let (r, w) = (robot.clone(), wake.clone());
    let _alive = session
        .liveliness()
        .declare_subscriber(keys.alive_all())
        .history(true)
        .callback(move |s| {
            lock(&r).handle(Input::Liveliness { key: s.key_expr().as_str(), up: s.kind() == SampleKind::Put }, &w)
        })
        .await
        .map_err(z)?;
    let subs: Vec<Box<dyn std::any::Any + Send>> =
        vec![Box::new(_sense), Box::new(_poses), Box::new(_alive), Box::new(_incoming)];
    Ok(Live { robot, wake, subs })
}

/// The agent's publishers, one per topic it speaks on.
struct Pubs {
    cmd: Publisher<'static>,
    pose: Publisher<'static>,
    event: Publisher<'static>,
    stats: Publisher<'static>,
}

/// What Zenoh's callbacks and the timer loop share: the node, and where what it hands back
/// goes.
struct Robot {
    node: AgentNode,
    pubs: Pubs,
    team: String,
    clock: Instant,
    /// The deadline the timer loop sleeps until; a callback that makes the node's timeout
    /// earlier (a delayed pose, say) wakes the loop.
    armed: f64,
    /// Zenoh's access-control refusals already handed to the node.
    acl_seen: u64,
}

fn lock(robot: &Mutex<Robot>) -> std::sync::MutexGuard<'_, Robot> {
    // A panic elsewhere must not silence the robot: the state is still consistent between
    // calls (each call runs to completion or not at all under the lock).
    robot.lock().unwrap_or_else(|e| e.into_inner())
}

impl Robot {
    fn now(&self) -> f64 {
        self.clock.elapsed().as_secs_f64()
    }

    fn handle(&mut self, input: Input<'_>, wake: &tokio::sync::Notify) {
        let now = self.now();
        self.node.handle(now, input);
        self.flush();
        if self.node.poll_timeout().is_some_and(|t| t < self.armed) {
            wake.notify_one();
        }
    }

    fn timeout(&mut self) {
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

    fn flush(&mut self) {
        while let Some(t) = self.node.poll_transmit() {
            self.publish(t);
        }
    }

    fn publish(&self, t: Transmit) {
        let publisher = match t.topic {
            Topic::Pose(_) => &self.pubs.pose,
            Topic::Cmd(_) => &self.pubs.cmd,
            Topic::Event(_) => &self.pubs.event,
            Topic::Stats(_) => &self.pubs.stats,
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
