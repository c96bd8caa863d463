//! `agent`: one robot's process. A driver that only moves bytes and timers around
//! [`agent::AgentNode`], which owns the robot's whole protocol: it gets the mission, claims the
//! robot's id, feeds the node what arrives (sensing, peers' poses, liveliness), publishes what
//! it hands back and sleeps until it asks to be woken.
//!
//! Exit status: 0 on a clean stop (SIGTERM, Ctrl-C, parent gone), 2 bad input, 1 otherwise.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use agent::node::AgentNode;
use agent::AgentConfig;
use anyhow::Context;
use clap::Parser;
use mission::exit::BadInput;
use mission::keys::Topic;
use mission::wire;
use mission::Mission;
use mission_net::driver::{deadline, Inbox, Stop};
use mission_net::{process, Keys, ZenohArgs};
use zenoh::qos::{CongestionControl, Priority};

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

async fn run(args: Args) -> anyhow::Result<()> {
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
    let session = args.zenoh.open().await?;
    let mission = match file_mission {
        Some(m) => m,
        None => mission_net::fetch_mission(&session, &keys, Duration::from_secs_f64(args.mission_timeout_s)).await?,
    };
    let n = mission.n();
    let want = match args.id {
        IdChoice::Fixed(i) if i as usize >= n => {
            let msg = format!("agent id {i} is outside the mission {:?}, whose robots are 0..{}", mission.name, n - 1);
            return Err(BadInput(msg).into());
        }
        IdChoice::Fixed(i) => Some(i),
        IdChoice::Auto => None,
    };
    let settle = Duration::from_millis(args.claim_settle_ms);
    let (id, _token) = match mission_net::claim_id(&session, &keys, n, want, settle).await {
        Ok(x) => x,
        Err(e @ mission_net::ClaimError::Taken { .. }) => return Err(BadInput(e.to_string()).into()),
        Err(e) => return Err(e.into()),
    };
    tracing::info!(team = %team, id, zid = %session.zid(), "agent up");

    let mut cfg = AgentConfig::for_mission(&mission);
    if let Some(ms) = args.stale_ms {
        cfg.stale_after = ms / 1000.0;
    }
    let clock = Instant::now();
    let now = || clock.elapsed().as_secs_f64();
    let mut node = AgentNode::new(mission, id, cfg, now(), mission_net::unix_ms());

    let z = |e: zenoh::Error| anyhow::anyhow!("zenoh: {e}");
    let mut inbox = Inbox::default();
    let _sense = inbox.subscribe(&session, keys.sense(id), false).await.map_err(z)?;
    let _poses = inbox.subscribe(&session, keys.poses(), true).await.map_err(z)?;
    let _alive = inbox.liveliness(&session, keys.alive_all()).await.map_err(z)?;
    let publisher = |key: String, express: bool| {
        let p = session.declare_publisher(key).congestion_control(CongestionControl::Drop);
        p.priority(Priority::RealTime).express(express)
    };
    // Poses go to every peer: N − 1 sends per tick per agent. Letting zenoh batch them (not
    // express) halved the loop latency of a 20-robot team at 100 Hz on a 2-core machine
    // (`mission bench`, BENCHMARKS.md); the command to the world stays express.
    let pose_pub = publisher(keys.pose(id), false).await.map_err(z)?;
    let cmd_pub = publisher(keys.cmd(id), true).await.map_err(z)?;
    let event_pub = session.declare_publisher(keys.event(id)).await.map_err(z)?;
    let stats_pub = session.declare_publisher(keys.stats(id)).await.map_err(z)?;
    let mut stop = Stop::new(args.exit_with_parent).context("SIGTERM handler")?;

    loop {
        while let Some(t) = node.poll_transmit() {
            let publisher = match t.topic {
                Topic::Pose(_) => &pose_pub,
                Topic::Cmd(_) => &cmd_pub,
                Topic::Event(_) => &event_pub,
                Topic::Stats(_) | Topic::Sense(_) => &stats_pub,
            };
            if let Err(e) = publisher.put(wire::encode(&team, &t.body)).await {
                tracing::warn!(topic = ?t.topic, error = %e, "publish failed");
            }
        }
        tokio::select! {
            Some(a) = inbox.recv() => node.handle(now(), a.input()),
            _ = tokio::time::sleep_until(deadline(clock, node.poll_timeout())) => node.handle_timeout(now()),
            _ = stop.wait() => break,
        }
    }
    let last = node.shutdown();
    let _ = stats_pub.put(wire::encode(&team, &last.body)).await;
    let _ = session.close().await;
    Ok(())
}
