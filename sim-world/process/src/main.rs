//! `sim-world`: the networked world process. A driver that only moves bytes, timers and files
//! around [`sim_world::node::WorldNode`], which owns the whole protocol: it opens the run
//! directory, the Zenoh session, the subscribers and publishers, feeds the node what arrives,
//! publishes what it hands back, writes its records and sleeps until it asks to be woken.
//!
//! Exit status: 0 every target reached, 2 bad input, 1 anything else (including a run that
//! ended without reaching every target).

mod disk;
mod pipe;

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use clap::Parser;
use mission::event::Source;
use mission::exit::BadInput;
use mission::keys::Topic;
use mission::wire::{self, Body};
use mission_net::driver::{control_publisher, deadline, declare_incoming, Arrival, Inbox, Lane, Stop};
use mission_net::tls::{acl_denied, Identity, Want};
use mission_net::{Keys, ZenohArgs};
use mission_process::{self as process, args};
use sim_world::faults::Stamp;
use sim_world::fleet::{Fleet, FleetInput};
use sim_world::node::{Output, WorldConfig, WorldNode};
use sim_world::rundir::RunDir;
use sim_world::summary::Security;

use crate::disk::Disk;
use zenoh::qos::Priority;

/// The world of a deformo team: true positions, kinematics, perturbations, records.
#[derive(Parser, Debug)]
#[command(name = "sim-world", version, about)]
struct Args {
    /// The mission file (TOML). Not needed with --resume (the run directory keeps a copy).
    #[arg(required_unless_present = "resume")]
    mission: Option<PathBuf>,
    /// Directory for trajectory.csv, metrics.csv, events.jsonl, summary.json and checkpoints.
    #[arg(long, required_unless_present = "resume")]
    out: Option<PathBuf>,
    /// Continue the run recorded in DIR from its last checkpoint, appending to its records.
    /// Given with a mission and `--out DIR` (the same DIR), a DIR without a checkpoint starts
    /// the mission afresh there: one command line for a container's first start and restarts.
    #[arg(long, value_name = "DIR")]
    resume: Option<PathBuf>,
    /// With a mission, `--out DIR` and `--resume DIR`: start afresh even if DIR holds a
    /// checkpoint (its records are replaced). Without it, a DIR whose run is of another mission
    /// file is refused (exit 2), not silently resumed.
    #[arg(long, requires = "mission")]
    fresh: bool,
    /// Simulated seconds between checkpoints (each one syncs the records to disk first).
    #[arg(long, default_value_t = 0.25, value_parser = args::seconds_arg)]
    checkpoint_every_s: f64,
    /// Deterministic mode: integrate tick k only once every live robot's tick-k command is in.
    #[arg(long)]
    lockstep: bool,
    /// Seconds to wait for every robot's agent before starting with those present.
    #[arg(long, default_value_t = 30.0, value_parser = args::seconds_arg)]
    wait_agents_s: f64,
    /// How many robots' agents to wait for before stepping (at most `--wait-agents-s`).
    /// Default: every robot of the mission, or a resumed run's robots live at its checkpoint;
    /// `mission run` says how many it has running when it resumes a world it crashed.
    #[arg(long, value_name = "N")]
    expect_agents: Option<usize>,
    /// Keep running until the mission's duration even after every target is reached.
    #[arg(long)]
    full_duration: bool,
    /// Print a JSON status line (prefixed `STATUS `) on stdout twice a second.
    #[arg(long)]
    status: bool,
    /// The parent applies the mission's fault schedule (`mission run`): each fault is handed
    /// out on stdout when due in simulated time (`FAULT {json}`) and reported back on stdin
    /// (`APPLIED {json}`); a lockstep tick waits for its faults; summary.json reports them.
    #[arg(long)]
    supervised: bool,
    /// Record real ROS 2 robots instead of simulating them (`[robots] kind = "ros2"`; `mission
    /// run --real-robots`): the positions come from the robots' own pose topics, the records
    /// are written as for a simulated run, and nothing is sent to the robots or the agents
    /// (they read their robots themselves).
    #[arg(long)]
    real_robots: bool,
    /// Exit when the process that started this one exits (used by `mission run`).
    #[arg(long)]
    exit_with_parent: bool,
    #[command(flatten)]
    zenoh: ZenohArgs,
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
    process::block_on(run(args))
}

fn open(args: &Args) -> anyhow::Result<RunDir> {
    if !(args.checkpoint_every_s.is_finite() && args.checkpoint_every_s > 0.0) {
        return Err(
            BadInput(format!("--checkpoint-every-s {}: must be a positive number", args.checkpoint_every_s)).into()
        );
    }
    match (&args.mission, &args.out, &args.resume) {
        (Some(_), out, Some(dir)) if out.as_ref() != Some(dir) => {
            Err(BadInput("--resume DIR with a mission file needs --out DIR, the same DIR".into()).into())
        }
        (Some(file), Some(out), resume) if resume.is_none() || args.fresh || !RunDir::has_checkpoint(out) => {
            Ok(RunDir::create(file, out)?)
        }
        (Some(file), Some(out), Some(_)) => {
            // Resuming with a mission given: only the run of that same mission file.
            RunDir::check_same_mission(file, out)?;
            Ok(RunDir::resume(out)?)
        }
        (_, _, Some(dir)) => Ok(RunDir::resume(dir)?),
        _ => Err(BadInput("give a mission file and --out DIR, or --resume DIR".into()).into()),
    }
}

async fn run(mut args: Args) -> anyhow::Result<ExitCode> {
    let dir = open(&args)?;
    let mission = dir.mission.clone();
    let clock = Instant::now();
    let now = || clock.elapsed().as_secs_f64();
    let cfg = WorldConfig {
        lockstep: args.lockstep,
        paced: false,
        full_duration: args.full_duration,
        wait_agents_s: args.wait_agents_s,
        checkpoint_every_s: Some(args.checkpoint_every_s),
        status_every_s: args.status.then_some(0.5),
        unix_origin_ms: mission_net::unix_ms(),
        frame_every_s: Some(sim_world::node::FRAME_EVERY_S),
        faults: args.supervised.then_some(Source::MissionRun),
        observed: args.real_robots,
    };
    let mut node = match &dir.checkpoint {
        Some(ck) => WorldNode::resume(mission.clone(), cfg, ck, now()),
        None => WorldNode::new(mission.clone(), cfg, now()),
    }
    .map_err(|e| BadInput(e.to_string()))?;
    if let Some(n) = args.expect_agents {
        node.expect_agents(n.min(mission.n()));
    }
    node.adopt_history(&dir.history);
    let mut lines = pipe::Lines::start().context("starting the stdout writer")?;
    let mut stdin = match args.supervised {
        true => Some(pipe::stdin_lines()),
        false => None,
    };

    let keys = Keys::new(&mission.name);
    if args.real_robots && mission.robots.is_none() {
        return Err(BadInput(
            "--real-robots: the mission has no [robots] kind = \"ros2\": there are no real robots to record".into(),
        )
        .into());
    }
    if mission.robots.is_some() && args.lockstep {
        return Err(BadInput(
            "robots.kind: a ROS 2 fleet runs on its own clock and cannot be run in lockstep (drop --lockstep)".into(),
        )
        .into());
    }
    args.zenoh.secure(Want::Exactly(Identity::World), Some(&mission.name))?;
    let session = args.zenoh.open().await?;
    tracing::info!(team = %mission.name, zid = %session.zid(), "world session open");
    let z = |e: zenoh::Error| anyhow::anyhow!("zenoh: {e}");
    let queryable = session.declare_queryable(keys.mission()).await.map_err(z)?;
    let mission_reply = wire::encode(&mission.name, &Body::Mission { toml: dir.text.clone() });
    let mut disk = Disk::start(dir)?;
    let mut inbox = Inbox::default();
    let mut subs = Vec::new();
    for (key, lane) in [
        (keys.cmds(), Lane::Commands),
        (keys.events(), Lane::Reports),
        (keys.all_stats(), Lane::Reports),
        (keys.target(), Lane::Reports),
    ] {
        subs.push(inbox.subscribe(&session, key, lane, false).await.map_err(z)?);
    }
    subs.push(inbox.liveliness(&session, keys.alive_all()).await.map_err(z)?);
    let _incoming = declare_incoming(&session, (0..mission.n() as u32).map(|i| keys.cmd(i))).await.map_err(z)?;
    let mut pubs = Vec::with_capacity(mission.n());
    for i in 0..mission.n() as u32 {
        pubs.push(control_publisher(&session, keys.sense(i), Priority::RealTime).await.map_err(z)?);
    }
    // `[robots] kind = "ros2"`: the robots are a ROS 2 fleet on rmw_zenoh's keys; the agents
    // read their poses and send their velocities there, not on the team's keys.
    let zid = session.zid().to_string();
    let mut fleet = Fleet::new(&mission, &zid, args.real_robots);
    let mut fleet_pubs = Vec::new();
    let mut fleet_tokens = Vec::new();
    let mut fleet_dropped = std::collections::BTreeMap::<&'static str, u64>::new();
    if let Some(f) = &fleet {
        for key in f.listen_keys() {
            subs.push(inbox.subscribe(&session, key, Lane::Commands, false).await.map_err(z)?);
        }
        for key in f.publish_keys() {
            fleet_pubs.push(control_publisher(&session, key.clone(), Priority::RealTime).await.map_err(z)?);
        }
        for token in f.graph_tokens(&zid, mission.n() as u32) {
            fleet_tokens.push(session.liveliness().declare_token(token).await.map_err(z)?);
        }
    }
    // For observers and operators, below the control loop's priority: frames and event lines
    // may be dropped under congestion, never the loop's sensing.
    let mut side = std::collections::HashMap::new();
    for topic in [Topic::Frame, Topic::Log, Topic::TargetNow] {
        side.insert(topic, control_publisher(&session, keys.topic(topic), Priority::DataLow).await.map_err(z)?);
    }
    // The token last: it tells the agents the world is up, and they answer at once (the events
    // they kept while it was down among the first), so everything that receives must be
    // declared before it.
    let _token = session.liveliness().declare_token(keys.alive_world(&session.zid().to_string())).await.map_err(z)?;
    let mut stop = Stop::new(args.exit_with_parent).context("SIGTERM handler")?;
    let mut acl_seen = acl_denied();

    loop {
        // What Zenoh's access control refused since the last turn, counted with the node's
        // own refusals.
        let acl = acl_denied();
        if acl > acl_seen {
            node.handle(now(), sim_world::node::Input::Dropped { reason: "acl", n: acl - acl_seen });
            acl_seen = acl;
        }
        while let Some(t) = node.poll_transmit() {
            if let (Some(f), Topic::Sense(i)) = (fleet.as_mut(), t.topic) {
                let heading = node.world().headings().get(i as usize).copied();
                if let Some(p) = f.pose(&t.body, heading, mission_net::unix_ns()) {
                    if let Err(e) = fleet_pubs[i as usize].put(p.payload).attachment(p.attachment.to_vec()).await {
                        tracing::warn!(robot = i, error = %e, "publishing a pose failed");
                    }
                }
                continue;
            }
            let publisher = match t.topic.id() {
                Some(i) => &pubs[i as usize],
                None => &side[&t.topic],
            };
            if let Err(e) = publisher.put(wire::encode(&mission.name, &t.body)).await {
                tracing::warn!(topic = ?t.topic, error = %e, "publishing failed");
            }
        }
        while let Some(o) = node.poll_output() {
            match o {
                Output::Record(r) => disk.write(disk::Write::Record(r))?,
                Output::Event(e) => disk.write(disk::Write::Event(e))?,
                Output::Checkpoint(ck) => disk.write(disk::Write::Checkpoint(ck))?,
                Output::Status(s) => lines.send(format!("STATUS {}", serde_json::to_string(&s)?)),
                Output::Fault(d) => lines.send(d.to_line()),
                Output::Done(mut s) => {
                    s.security =
                        Some(if args.zenoh.credentials.is_some() { Security::MutualTls } else { Security::Open });
                    // Every row, event and checkpoint first, then the summary.
                    disk.finish(&s)?;
                    tracing::info!(converged = s.converged, "world done");
                    let _ = session.close().await;
                    return Ok(if s.converged { ExitCode::SUCCESS } else { ExitCode::from(1) });
                }
            }
        }
        tokio::select! {
            Some(a) = inbox.recv() => {
                for d in inbox.take_dropped() {
                    node.handle(now(), d);
                }
                match (fleet.as_mut(), &a) {
                    (Some(f), Arrival::Msg { key, bytes }) if f.hears(key) => {
                        let world = node.world();
                        match f.handle(key, bytes, |i| world.headings().get(i as usize).copied()) {
                            Some(FleetInput::Command(topic, body)) => {
                                node.handle(now(), sim_world::node::Input::Typed { topic, body })
                            }
                            Some(FleetInput::Observed(i, p, heading)) => node.observe(i, p, heading),
                            None => {}
                        }
                        report_dropped(&mut node, f, &mut fleet_dropped, now());
                    }
                    _ => node.handle(now(), a.input()),
                }
            }
            Some(l) = async { stdin.as_mut()?.recv().await } => {
                if let Some(stamp) = Stamp::parse_line(&l) {
                    node.fault_applied(now(), stamp);
                }
            }
            Ok(q) = queryable.recv_async() => {
                if let Err(e) = q.reply(keys.mission(), mission_reply.clone()).await {
                    tracing::warn!(error = %e, "answering a mission query failed");
                }
            }
            _ = tokio::time::sleep_until(deadline(clock, node.poll_timeout())) => node.handle_timeout(now()),
            _ = stop.wait() => node.interrupt(now()),
        }
    }
}

/// The fleet's refusals since the last call, handed to the node to count with its own.
fn report_dropped(
    node: &mut WorldNode,
    fleet: &Fleet,
    seen: &mut std::collections::BTreeMap<&'static str, u64>,
    now: f64,
) {
    for (reason, n) in fleet.dropped_by_reason() {
        let before = seen.entry(reason).or_default();
        if *n > *before {
            node.handle(now, sim_world::node::Input::Dropped { reason, n: n - *before });
            *before = *n;
        }
    }
}
