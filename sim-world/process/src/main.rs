//! `sim-world`: the networked world process. A driver that only moves bytes, timers and files
//! around [`sim_world::node::WorldNode`], which owns the whole protocol: it opens the run
//! directory, the Zenoh session, the subscribers and publishers, feeds the node what arrives,
//! publishes what it hands back, writes its records and sleeps until it asks to be woken.
//!
//! Exit status: 0 every target reached, 2 bad input, 1 anything else (including a run that
//! ended without reaching every target).

mod cli;
mod disk;
mod pipe;
mod ros2;
mod serve;

use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use mission::event::Source;
use mission::exit::BadInput;
use mission::keys::Topic;
use mission::wire::{self, Body};
use mission_net::driver::{control_publisher, deadline, declare_incoming, Inbox, Lane, Stop};
use mission_net::tls::{acl_denied, Identity, Want};
use mission_net::Keys;
use mission_process as process;
use sim_world::faults::Stamp;
use sim_world::node::{Output, WorldConfig, WorldNode};
use sim_world::summary::Security;

use crate::cli::{open, Args};
use crate::disk::Disk;
use crate::ros2::FleetLink;
use crate::serve::MissionServer;
use zenoh::qos::Priority;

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
    process::run_on_zenoh(run(args))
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
        // `--tls` given: its credentials are loaded when the session opens (or the process exits 2).
        security: Some(Security::of(args.zenoh.tls.is_some())),
    };
    let mut node = match &dir.checkpoint {
        Some(ck) => WorldNode::resume(mission.clone(), cfg, ck, now()),
        None => WorldNode::new(mission.clone(), cfg, now()),
    }
    .map_err(|e| BadInput(e.to_string()))?;
    if let Some(n) = args.expect_agents {
        node.expect_agents(n);
    }
    node.adopt_history(&dir.history);
    let mut lines = pipe::Lines::start().context("starting the stdout writer")?;
    let mut stdin = match args.supervised {
        true => Some(pipe::stdin_lines()),
        false => None,
    };

    let keys = Keys::new(&mission.name);
    ros2::check(&mission, args.lockstep, args.real_robots)?;
    args.zenoh.secure(Want::Exactly(Identity::World), Some(&mission.name))?;
    let session = args.zenoh.open().await?;
    tracing::info!(team = %mission.name, zid = %session.zid(), "world session open");
    let z = |e: zenoh::Error| anyhow::anyhow!("zenoh: {e}");
    let mission_reply = wire::encode(&mission.name, &Body::Mission { toml: dir.text.clone() });
    let _server = MissionServer::start(&session, keys.mission(), mission_reply).await?;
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
    // `[robots] kind = "ros2"`: the robots are a ROS 2 fleet on rmw_zenoh's keys (or real
    // ones the world records); the agents read their poses and command them there.
    let mut fleet = FleetLink::declare(&session, &mut inbox, &mission, args.real_robots).await.map_err(z)?;
    // For observers and operators, below the control loop's priority: frames and event lines
    // may be dropped under congestion, never the loop's sensing.
    let mut side = std::collections::HashMap::new();
    for topic in [Topic::Frame, Topic::Log, Topic::TargetNow] {
        side.insert(topic, control_publisher(&session, keys.topic(topic), Priority::DataLow).await.map_err(z)?);
    }
    // A ROS 2 team's switches of target steer its robots: above the observers' traffic.
    let goal = control_publisher(&session, keys.goal(), Priority::InteractiveHigh).await.map_err(z)?;
    side.insert(Topic::Goal, goal);
    // The token last: it tells the agents the world is up, and they answer at once (the events
    // they kept while it was down among the first), so everything that receives must be
    // declared before it.
    let _token = session.liveliness().declare_token(keys.alive_world(&session.zid().to_string())).await.map_err(z)?;
    let mut stop = Stop::new(args.exit_with_parent).context("SIGTERM handler")?;
    loop {
        // What Zenoh's access control has refused (a process-wide total), for the node to count.
        node.handle_acl_total(now(), acl_denied());
        while let Some(t) = node.poll_transmit() {
            if let Some(f) = fleet.as_mut() {
                if f.publish(&node, &t).await {
                    continue;
                }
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
                Output::Status(s) => lines.send(s.to_line()),
                Output::Fault(d) => lines.send(d.to_line()),
                Output::Done(s) => {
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
                if !fleet.as_mut().is_some_and(|f| f.arrival(&mut node, &a, now())) {
                    node.handle(now(), a.input());
                }
            }
            Some(l) = async { stdin.as_mut()?.recv().await } => match Stamp::parse_line(&l) {
                Some(stamp) => node.fault_applied(now(), stamp),
                // Only `mission run` writes here: anything else is its bug, said, not swallowed.
                None => tracing::error!(line = %l, "not an APPLIED line on stdin; ignored"),
            },
            _ = tokio::time::sleep_until(deadline(clock, node.poll_timeout())) => node.handle_timeout(now()),
            _ = stop.wait() => node.interrupt(now()),
        }
    }
}
