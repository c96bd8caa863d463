//! `agent`: one robot's process. A thin tokio/Zenoh driver around [`agent::AgentCore`]: it gets
//! the mission, declares the robot's liveliness token, feeds sensing, peers' poses and
//! liveliness into the core, emulates the mission's network delay and loss on the poses it
//! receives, and publishes what the core says.
//!
//! Exit status: 0 on a clean stop (SIGTERM, Ctrl-C, parent gone), 2 bad input, 1 otherwise.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use agent::{AgentConfig, AgentCore, Input, Output};
use anyhow::Context;
use clap::Parser;
use mission::wire::{self, Body, Counters};
use mission::Mission;
use mission_net::process::{self, BadInput};
use mission_net::{Keys, Token, TokenTable, ZenohArgs};
// The agent uses the world model only for its network emulation (the `[world]` section's
// delay and loss on the poses it receives), never for physics.
use sim_world::link::{DelayQueue, LinkModel};
use sim_world::rng::Rng;
use tokio::sync::mpsc;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::{Locality, SampleKind};

/// One robot of a deformo team.
#[derive(Parser, Debug)]
#[command(name = "agent", version, about)]
struct Args {
    /// Robot id: 0..N-1 in the mission's shape order, or `auto` for the lowest free id.
    #[arg(long, value_parser = parse_id)]
    id: IdChoice,
    /// Team name (the mission's `name`); required unless --mission is given.
    #[arg(long)]
    team: Option<String>,
    /// Read the mission from this file instead of fetching it from the world.
    #[arg(long, value_name = "FILE")]
    mission: Option<PathBuf>,
    /// Seconds to keep asking the network for the mission before giving up.
    #[arg(long, default_value_t = 30.0)]
    mission_timeout_s: f64,
    /// A peer or our own sensing older than this many ms counts as stale (default: 10 control
    /// periods, at least 250 ms).
    #[arg(long)]
    stale_ms: Option<f64>,
    /// How long (ms) a claim of an id settles before it counts: long enough for a new peer's
    /// gossip to reach the team, so two agents claiming one id at once see each other.
    #[arg(long, default_value_t = 600)]
    claim_settle_ms: u64,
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
    process::init_tracing();
    if args.exit_with_parent {
        process::exit_with_parent();
    }
    process::block_on(async { run(args).await.map(|()| ExitCode::SUCCESS) })
}

/// Events kept while the world is down (a few per second at most: membership and holds).
const MAX_UNSENT_EVENTS: usize = 10_000;

enum Net {
    Sensed(Vec<u8>),
    Pose { key: String, bytes: Vec<u8> },
    Alive { key: String, up: bool },
}

/// Asks the world for the mission until `timeout`, saying in the log that it waits.
async fn fetch_mission(session: &zenoh::Session, keys: &Keys, timeout: Duration) -> anyhow::Result<Mission> {
    let deadline = Instant::now() + timeout;
    let mut said = false;
    loop {
        // With nobody serving the key, `get` ends at once with no reply: retry until the deadline.
        let replies = session
            .get(keys.mission())
            .timeout(Duration::from_secs(1))
            .await
            .map_err(|e| anyhow::anyhow!("zenoh get: {e}"))?;
        while let Ok(reply) = replies.recv_async().await {
            if let Ok(sample) = reply.result() {
                let bytes = sample.payload().to_bytes();
                // The mission's size is unknown before it is parsed: validate the team only.
                match wire::decode(&bytes, keys.team(), usize::MAX) {
                    Ok(Body::Mission { toml }) => {
                        return Mission::parse(&format!("mission from {}", keys.mission()), &toml)
                            .map_err(|e| BadInput(e.to_string()).into());
                    }
                    Ok(_) => tracing::warn!("unexpected reply on {}", keys.mission()),
                    Err(e) => tracing::warn!(error = %e, "undecodable mission reply"),
                }
            }
        }
        if Instant::now() >= deadline {
            anyhow::bail!(
                "could not fetch the mission: nobody answered on key {} within {:.0} s (is the world running and reachable?)",
                keys.mission(),
                timeout.as_secs_f64()
            );
        }
        if !said {
            tracing::info!(key = %keys.mission(), "waiting for the world to serve the mission");
            said = true;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

async fn run(args: Args) -> anyhow::Result<()> {
    let parent = std::os::unix::process::parent_id();
    let file_mission = match &args.mission {
        Some(p) => Some(Mission::load(p).map_err(|e| BadInput(e.to_string()))?),
        None => None,
    };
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
    let session = args.zenoh.open().await?;
    let mission = match file_mission {
        Some(m) => m,
        None => fetch_mission(&session, &keys, Duration::from_secs_f64(args.mission_timeout_s)).await?,
    };
    let n = mission.n();
    let want = match args.id {
        IdChoice::Fixed(i) if i as usize >= n => {
            return Err(BadInput(format!(
                "agent id {i} is outside the mission {:?}, whose robots are 0..{}",
                mission.name,
                n - 1
            ))
            .into())
        }
        IdChoice::Fixed(i) => Some(i),
        IdChoice::Auto => None,
    };
    let settle = Duration::from_millis(args.claim_settle_ms);
    let (id, _token) = match mission_net::claim_id(&session, &keys, n, want, settle).await {
        Ok(x) => x,
        Err(e @ mission_net::ClaimError::Taken { .. }) => return Err(BadInput(e.to_string()).into()),
        Err(e) => return Err(anyhow::anyhow!(e)),
    };
    tracing::info!(team = %team, id, zid = %session.zid(), "agent up");

    let mut cfg = AgentConfig::for_mission(&mission);
    if let Some(ms) = args.stale_ms {
        cfg.stale_after = ms / 1000.0;
    }
    let link = LinkModel::from_spec(&mission.world);
    let mut net_rng = Rng::stream(mission.world.seed, 1000 + id as u64);
    let dt = mission.dt();
    let mut core = AgentCore::new(mission, id, cfg);

    let (tx, mut rx) = mpsc::channel::<Net>(8192);
    let txs = tx.clone();
    let _sense = session
        .declare_subscriber(keys.sense(id))
        .callback(move |s| {
            let _ = txs.try_send(Net::Sensed(s.payload().to_bytes().into_owned()));
        })
        .await
        .map_err(anyhow_z)?;
    let txp = tx.clone();
    let _poses = session
        .declare_subscriber(keys.poses())
        .allowed_origin(Locality::Remote)
        .callback(move |s| {
            let _ = txp.try_send(Net::Pose {
                key: s.key_expr().as_str().to_string(),
                bytes: s.payload().to_bytes().into_owned(),
            });
        })
        .await
        .map_err(anyhow_z)?;
    let txa = tx.clone();
    let _alive = session
        .liveliness()
        .declare_subscriber(keys.alive_all())
        .history(true)
        .callback(move |s| {
            let _ =
                txa.try_send(Net::Alive { key: s.key_expr().as_str().to_string(), up: s.kind() == SampleKind::Put });
        })
        .await
        .map_err(anyhow_z)?;
    let publisher = |key: String, express: bool| {
        session
            .declare_publisher(key)
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::RealTime)
            .express(express)
    };
    // Poses go to every peer: N − 1 sends per tick per agent. Letting zenoh batch them (not
    // express) halved the loop latency of a 20-robot team at 100 Hz on a 2-core machine
    // (`mission bench`, BENCHMARKS.md); the command to the world stays express.
    let pose_pub = publisher(keys.pose(id), false).await.map_err(anyhow_z)?;
    let cmd_pub = publisher(keys.cmd(id), true).await.map_err(anyhow_z)?;
    let event_pub = session.declare_publisher(keys.event(id)).await.map_err(anyhow_z)?;
    let stats_pub = session.declare_publisher(keys.stats(id)).await.map_err(anyhow_z)?;

    let clock = Instant::now();
    let now = || clock.elapsed().as_secs_f64();
    let mut counters = Counters::default();
    let mut tokens = TokenTable::default();
    let mut world_up = false;
    let mut unsent: Vec<Body> = Vec::new();
    let mut delayed: DelayQueue<(u32, u64, mission::Vec3)> = DelayQueue::default();
    let mut out = Vec::new();
    let mut tick = tokio::time::interval(Duration::from_secs_f64(dt));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut stats_tick = tokio::time::interval(Duration::from_secs(1));
    let mut sigterm =
        tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).context("SIGTERM handler")?;

    loop {
        let next = delayed.next_due().map(|d| clock + Duration::from_secs_f64(d.max(0.0)));
        let far = Instant::now() + Duration::from_secs(3600);
        tokio::select! {
            Some(m) = rx.recv() => {
                counters.received += 1;
                match m {
                    Net::Sensed(bytes) => match wire::decode_for_key(&bytes, &team, n, id) {
                        Ok(Body::Sensed { tick, pos, target, lockstep, members, .. }) => {
                            let input = Input::Sensed { tick, pos: wire::from_wire(pos), target: target as usize, lockstep, members };
                            core.handle(now(), input, &mut out);
                        }
                        Ok(_) => counters.dropped += 1,
                        Err(e) => { counters.dropped += 1; tracing::debug!(error = %e, "dropped sensing"); }
                    },
                    Net::Pose { key, bytes } => {
                        let decoded = Keys::id_of(&key).ok_or(()).and_then(|kid| wire::decode_for_key(&bytes, &team, n, kid).map_err(|_| ()));
                        match decoded {
                            Ok(Body::Pose { id: pid, tick, pos }) => {
                                // The team link's emulated delay and loss, applied on reception.
                                // Lockstep is exact by definition: nothing is emulated there.
                                match link.draw_ms(&mut net_rng) {
                                    None => counters.dropped += 1,
                                    Some(ms) if ms > 0.0 => {
                                        counters.delayed += 1;
                                        delayed.push(now() + ms / 1000.0, (pid, tick, wire::from_wire(pos)));
                                    }
                                    Some(_) => core.handle(now(), Input::Pose { id: pid, tick, pos: wire::from_wire(pos) }, &mut out),
                                }
                            }
                            _ => counters.dropped += 1,
                        }
                    }
                    Net::Alive { key, up } => match keys.parse_token(&key) {
                        Some(Token::World) => core.handle(now(), Input::World(up), &mut out),
                        Some(Token::Robot { id: pid, zid }) if (pid as usize) < n => {
                            if let Some(live) = tokens.apply(pid, &zid, up) {
                                core.handle(now(), if live { Input::PeerUp(pid) } else { Input::PeerDown(pid) }, &mut out);
                            }
                        }
                        _ => {}
                    },
                }
            }
            _ = tokio::time::sleep_until(next.unwrap_or(far).into()) => {
                for (pid, tick, pos) in delayed.pop_due(now()) {
                    core.handle(now(), Input::Pose { id: pid, tick, pos }, &mut out);
                }
            }
            _ = tick.tick() => {
                core.handle(now(), Input::Tick, &mut out);
                if args.exit_with_parent && mission_net::parent_gone(parent) {
                    tracing::info!("parent gone: stopping");
                    break;
                }
            }
            _ = stats_tick.tick() => {
                let _ = stats_pub.put(wire::encode(&team, &Body::Stats { id, counters })).await;
            }
            _ = tokio::signal::ctrl_c() => break,
            _ = sigterm.recv() => break,
        }
        for o in out.drain(..) {
            let (publisher, body) = match o {
                Output::Pose { tick, pos } => (&pose_pub, Body::Pose { id, tick, pos: wire::to_wire(pos) }),
                Output::Command { tick, vel } => (&cmd_pub, Body::Command { id, tick, vel: wire::to_wire(vel) }),
                Output::Event { kind, detail } => {
                    tracing::info!(kind, %detail, "event");
                    let body = Body::Event { id, unix_ms: mission_net::unix_ms(), kind: kind.into(), detail };
                    match kind {
                        "world-up" => world_up = true,
                        "world-down" => world_up = false,
                        _ => {}
                    }
                    // Events go to the world's records: while it is down they wait here, with
                    // their original timestamps, and follow it when it comes back.
                    if !world_up {
                        if unsent.len() < MAX_UNSENT_EVENTS {
                            unsent.push(body);
                        }
                        continue;
                    }
                    for b in unsent.drain(..) {
                        let _ = event_pub.put(wire::encode(&team, &b)).await;
                    }
                    (&event_pub, body)
                }
            };
            counters.sent += 1;
            if let Err(e) = publisher.put(wire::encode(&team, &body)).await {
                tracing::warn!(error = %e, "publish failed");
            }
        }
    }
    let _ = stats_pub.put(wire::encode(&team, &Body::Stats { id, counters })).await;
    let _ = session.close().await;
    Ok(())
}

fn anyhow_z(e: zenoh::Error) -> anyhow::Error {
    anyhow::anyhow!("zenoh: {e}")
}
