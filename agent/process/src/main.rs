//! `agent`: one robot's process. A driver that only moves bytes and timers around the
//! machines that decide: [`agent::AgentNode`], the robot's whole protocol, and, on the network,
//! `mission_net`'s session life ([`SessionLife`]: when to replace the session), mission fetch
//! and id claim ([`Claiming`]) and re-dialler ([`Redial`]). It gets the mission, claims the
//! robot's id, feeds the node what arrives (`wiring.rs`: the callbacks and publishers),
//! publishes what it hands back and sleeps until one of them asks to be woken. The node
//! outlives the sessions.
//!
//! Exit status: 0 on a clean stop (SIGTERM, Ctrl-C, parent gone), 2 bad input, 1 otherwise.

mod wiring;

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use agent::node::AgentNode;
use agent::ros2::RobotPort;
use agent::AgentConfig;
use anyhow::Context;
use clap::Parser;
use mission::exit::BadInput;
use mission::Mission;
use mission_net::claim::{ClaimError, ClaimRules, Claimed, Claiming};
use mission_net::driver::{deadline, Stop};
use mission_net::redial::Redial;
use mission_net::session::{self, SessionLife, SessionStep};
use mission_net::tls::{Identity, Want};
use mission_net::{Keys, ZenohArgs};
use mission_process as process;
use mission_process::args::{self, IdChoice};
use wiring::{lock, Robot};

/// One robot of a deformo team.
#[derive(Parser, Debug)]
#[command(
    name = "agent",
    version,
    about = "One robot of a deformo team: joins the team over Zenoh, claims its id, fetches the mission from the \
             world, and steers its robot by its own column of the controller"
)]
struct Args {
    /// Robot id: 0..N-1 in the mission's shape order, or `auto` for a free id (claimed on the network).
    #[arg(long, value_parser = args::id_arg)]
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
    /// Test hook: this many seconds after the first session is up, it stops hearing its peers
    /// (its subscribers undeclared, its links kept), as a session whose declarations the peers
    /// lost; the re-dialler must find it deaf and a new session cure it.
    #[arg(long, hide = true, value_parser = args::seconds_arg)]
    test_deafen_s: Option<f64>,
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
    process::run_on_zenoh(async { run(args).await.map(|()| ExitCode::SUCCESS) })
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
    // The node's clock and the wall-clock time of its origin, read together: events are
    // stamped origin + node time. The session life runs on the same clock.
    let clock = (Instant::now(), mission_net::unix_ms(), mission_net::unix_ns());
    let now = || clock.0.elapsed().as_secs_f64();
    let mut life = SessionLife::new(now(), !args.zenoh.listen_subnet.is_empty());
    let mut opened = session::open(&mut life, &args.zenoh, clock.0).await?;
    let mission = match file_mission {
        Some(m) => m,
        None => mission_net::fetch_mission(&opened.0, &keys, Duration::from_secs_f64(args.mission_timeout_s)).await?,
    };
    let n = mission.n();
    let mut prefer = None;
    let mut want = match id_choice {
        IdChoice::Fixed(i) if i as usize >= n => {
            let msg = format!("agent id {i} is outside the mission {:?}, whose robots are 0..{}", mission.name, n - 1);
            return Err(BadInput(msg).into());
        }
        IdChoice::Fixed(i) => Some(i),
        IdChoice::Auto => None,
    };
    let mut cfg = AgentConfig::for_mission(&mission);
    if let Some(ms) = args.stale_ms {
        cfg.stale_after = ms / 1000.0;
    }
    let mission = Arc::new(mission);
    let mut stop = Stop::new(args.exit_with_parent).context("SIGTERM handler")?;
    let wake = Arc::new(tokio::sync::Notify::new());
    let (mut robot, mut known, mut deafen): (Option<Arc<Mutex<Robot>>>, _, _) = (None, None, args.test_deafen_s);
    // One round per session (see mission_net::session).
    loop {
        let (session, runtime) = opened;
        // Claim an id, declare everything the robot receives on, and only then tell the team
        // it is up: the world sends sensing to a robot from the moment it sees its token.
        let settle = args.claim_settle_ms as f64 / 1e3;
        let rules = ClaimRules { n, want, prefer, settle, wait: args.claim_wait_s };
        let mut claiming = Claiming::new(&session, &keys, rules);
        let mut subs = None;
        let (id, token) = loop {
            // SIGTERM (or the parent gone) ends a claim at once: nothing is live yet to stop.
            let next = tokio::select! {
                next = claiming.next() => next,
                _ = stop.wait() => {
                    tracing::info!("stopped while claiming an id");
                    return Ok(());
                }
            };
            match next {
                Ok(Claimed::Won(id)) => {
                    // The node outlives sessions; only another id (an `--id auto` agent that
                    // lost a twin) is another robot.
                    let zid = session.zid().to_string();
                    match &robot {
                        Some(r) if lock(r).machine.id() == id => lock(r).machine.new_session(&zid),
                        _ => {
                            let node = AgentNode::new(mission.clone(), id, cfg, now(), clock.1);
                            let port = RobotPort::new(&mission, id, cfg.stale_after, &zid, now(), clock.2);
                            robot = Some(Robot::shared(node, port, &team, clock.0, wake.clone()));
                        }
                    }
                    let r = robot.as_ref().expect("made above");
                    subs = Some(wiring::declare(&session, &keys, r).await.map_err(|e| anyhow::anyhow!("zenoh: {e}"))?);
                    claiming.declared();
                }
                Ok(Claimed::Retract(_)) => {
                    subs = None;
                    if let Some(r) = &robot {
                        lock(r).pubs = None;
                    }
                }
                Ok(Claimed::Live(id, token)) => break (id, token),
                Err(e @ ClaimError::Taken { .. }) => return Err(BadInput(e.to_string()).into()),
                Err(e) => return Err(e.into()),
            }
        };
        let live = robot.clone().expect("won before live");
        // The next session claims the same id; an `--id auto` agent stays auto (it prefers this
        // one, and takes another free id if a twin kept it).
        match id_choice {
            IdChoice::Fixed(_) => want = Some(id),
            IdChoice::Auto => prefer = Some(id),
        }
        tracing::info!(team = %team, id, zid = %session.zid(), "agent up");
        let mut redial = match args.zenoh.redials() {
            true => {
                let (locators, lease_s) = (args.zenoh.dialable_locators(), args.zenoh.lease_s());
                let r = Redial::start(&session, runtime.clone(), &keys, locators, n, lease_s, known.take()).await;
                Some(r.map_err(|e| anyhow::anyhow!("zenoh: {e}"))?)
            }
            false => None,
        };
        let deafen_at = deafen.take().map(|s| tokio::time::Instant::now() + Duration::from_secs_f64(s));

        // The timers (control tick, stale peers, delayed poses, counters; the session's own)
        // run here.
        let why = loop {
            let due = {
                let mut r = lock(&live);
                let due = r.machine.poll_timeout();
                r.armed = due.unwrap_or(f64::INFINITY);
                due
            };
            tokio::select! {
                _ = tokio::time::sleep_until(deadline(clock.0, due)) => lock(&live).timeout(),
                _ = wake.notified() => {}
                peer = async { redial.as_mut().expect("guarded").deaf().await }, if redial.is_some() => {
                    life.handle_deaf(now(), &peer)
                }
                _ = tokio::time::sleep_until(deadline(clock.0, life.poll_timeout())) => life.handle_timeout(now()),
                _ = async { tokio::time::sleep_until(deafen_at.expect("guarded")).await }, if deafen_at.is_some() && subs.is_some() => {
                    tracing::warn!("test hook: this session stops hearing its peers");
                    subs = None;
                    if let Some(r) = redial.as_mut() {
                        r.deafen();
                    }
                }
                _ = stop.wait() => life.handle_stop(now()),
            }
            // What the session's life asks for (`None`: stop); a `Close` leaves its `Open` for
            // `session::open`.
            let end = loop {
                match life.poll() {
                    Some(SessionStep::CheckAddress) => life.handle_address(now(), args.zenoh.listen_endpoints()),
                    Some(SessionStep::Close(why)) => break Some(Some(why)),
                    Some(SessionStep::Stop) => break Some(None),
                    Some(other) => anyhow::bail!("the session's life asked for {other:?} while up"),
                    None => break None,
                }
            };
            if let Some(why) = end {
                break why;
            }
        };
        drop(subs);
        let Some(why) = why else {
            lock(&live).with(|m, now| m.shutdown(now));
            drop((redial, token));
            let _ = session.close().await;
            return Ok(());
        };
        tracing::info!(?why, "closing this session for a new one");
        lock(&live).pubs = None;
        known = redial.as_ref().map(Redial::directory);
        drop((redial, token));
        let _ = session.close().await;
        let _ = runtime.close().await;
        opened = session::open(&mut life, &args.zenoh, clock.0).await?;
    }
}
