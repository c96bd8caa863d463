//! `deformo-router`: one Zenoh router for the agents of one host (and the world, if it runs
//! there). Agents and world connect to it as Zenoh clients; it forwards the team's traffic and
//! batches what it sends each of them: a robot's pose reaches its N − 1 peers in one write by
//! each robot to the router and about one write by the router to each robot per tick, instead
//! of N − 1 writes by every robot in a peer mesh (BENCHMARKS.md, issue 10). Routers of several
//! hosts connect to each other with `--connect`.
//!
//! It carries no team logic and no state of its own: it can be restarted and the clients
//! reconnect to it. With `--tls` and `--mission` of a ROS 2 mission it stands in for the
//! robots' `rmw_zenohd` in secure mode: each identity is also confined to its own ROS 2 topics
//! (`mission_net::ros2_acl`; docs/ROS2.md has the matching `rmw_zenohd` configuration). Exit status: 0 on SIGTERM / Ctrl-C / parent gone, 2 bad input, 1 otherwise.

use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use mission_net::driver::Stop;
use mission_net::tls::{acl_denied, Identity, Want};
use mission_net::{Mode, ZenohArgs};
use mission_process as process;

/// A Zenoh router for a deformo team.
#[derive(Parser, Debug)]
#[command(
    name = "deformo-router",
    version,
    about = "A host's Zenoh router for a deformo team: the world and the agents of `mission run` are its clients \
             (no team logic)"
)]
struct Args {
    /// Exit when the process that started this one exits (used by `mission run`).
    #[arg(long)]
    exit_with_parent: bool,
    /// With --tls: a ROS 2 mission (`[robots] kind = "ros2"`) whose topics the team's access
    /// rules also cover, each identity confined to its own (the stand-in for `rmw_zenohd`).
    #[arg(long, value_name = "FILE", requires = "tls")]
    mission: Option<std::path::PathBuf>,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

fn main() -> ExitCode {
    let mut args = match process::parse_args::<Args>() {
        Ok(a) => a,
        Err(code) => return code,
    };
    // Secure mode: one worker thread, as the other binaries (see `lean_zenoh_runtime`). Open
    // mode: two threads, one that receives and routes (with accept, network and application
    // work) and one that transmits; not Zenoh's default six (1.6 ms of CPU per tick at N = 6
    // and 41 context switches, against 1.1 ms and 19), and not one: on one thread a large
    // message (the forger's 2 MB command, in fragments) waits to be forwarded for a transmit
    // task that cannot run while it waits, and it and what follows are dropped (the forgery
    // test after a rebuild failed 7 of 7 runs on one thread and 3 of 3 on two shared
    // workers, passed 3 of 3 with this layout). BENCHMARKS.md, issue 24. `ZENOH_RUNTIME`
    // overrides it.
    process::zenoh_runtime(process::ROUTER_ZENOH_RUNTIME, args.zenoh.tls.is_some());
    process::init_tracing();
    if args.exit_with_parent {
        process::exit_with_parent();
    }
    if args.zenoh.mode.is_some_and(|m| m != Mode::Router) {
        return process::exit_with(&process::BadInput("deformo-router runs in --mode router only".into()));
    }
    args.zenoh.mode = Some(Mode::Router);
    process::run_on_zenoh(async move {
        let ros2 = match &args.mission {
            Some(file) => {
                let m = mission::Mission::load(file)?;
                let why = format!("--mission {}: it drives no ROS 2 robots ([robots] kind = \"ros2\")", file.display());
                Some(mission_net::ros2_acl::Ros2Acl::of(&m).ok_or(process::BadInput(why))?)
            }
            None => None,
        };
        args.zenoh.secure(Want::Exactly(Identity::Router), None)?;
        if let Some(c) = args.zenoh.credentials.as_mut() {
            c.ros2 = ros2;
        }
        let session = args.zenoh.open().await?;
        tracing::info!(zid = %session.zid(), listen = ?args.zenoh.listen, "router up");
        // One line on stdout once the router listens: whoever started it may connect now.
        println!("ready");
        // The router has no node to hand its refusals to: it logs how many messages the
        // team's access rules refused (`acl_refused`, a running total) each second it grew.
        let mut stop = Stop::new(args.exit_with_parent).context("SIGTERM handler")?;
        let mut every = tokio::time::interval(std::time::Duration::from_secs(1));
        let mut logged = 0;
        loop {
            tokio::select! {
                _ = every.tick() => {
                    let n = acl_denied();
                    if n > logged {
                        tracing::info!(acl_refused = n, "access control refused messages");
                        logged = n;
                    }
                }
                _ = stop.wait() => break,
            }
        }
        let _ = session.close().await;
        Ok::<_, anyhow::Error>(ExitCode::SUCCESS)
    })
}
