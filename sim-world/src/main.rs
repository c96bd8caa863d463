//! `sim-world`: the networked world process. A thin tokio/Zenoh driver around
//! [`sim_world::server::WorldCore`]: it serves the mission, publishes each robot's sensing,
//! takes the robots' commands, paces the physics on the wall clock (or in lockstep), and
//! writes the records.
//!
//! Exit status: 0 every target reached, 2 bad input, 1 anything else (including a run that
//! ended without reaching every target).

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Parser;
use mission::wire::{self, Body};
use mission::Mission;
use mission_net::process::{self, BadInput};
use mission_net::{Keys, Token, TokenTable, ZenohArgs};
use serde::Serialize;
use sim_world::reach::TargetOutcome;
use sim_world::record::{self, FinalErrors, Recorder};
use sim_world::server::{percentile, Checkpoint, Outage, Outgoing, Sample, WorldCore, WorldEvent, WorldStats};
use sim_world::sim::ObjectRecorder;
use tokio::sync::mpsc;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::SampleKind;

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
    /// Simulated seconds between checkpoints (each one syncs the records to disk first).
    #[arg(long, default_value_t = 0.25)]
    checkpoint_every_s: f64,
    /// Deterministic mode: integrate tick k only once every live robot's tick-k command is in.
    #[arg(long)]
    lockstep: bool,
    /// Seconds to wait for every robot's agent before starting with those present.
    #[arg(long, default_value_t = 30.0)]
    wait_agents_s: f64,
    /// Keep running until the mission's duration even after every target is reached.
    #[arg(long)]
    full_duration: bool,
    /// Print a JSON status line (prefixed `STATUS `) on stdout twice a second.
    #[arg(long)]
    status: bool,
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
    process::init_tracing();
    if args.exit_with_parent {
        process::exit_with_parent();
    }
    // 0 when every target was reached, 1 when the run ended without.
    process::block_on(async { run(args).await.map(|done| if done { ExitCode::SUCCESS } else { ExitCode::from(1) }) })
}

/// What the Zenoh callbacks hand to the loop.
enum Net {
    Msg { kind: Kind, key: String, bytes: Vec<u8> },
    Alive { key: String, up: bool },
}

#[derive(Clone, Copy)]
enum Kind {
    Cmd,
    Event,
    Stats,
}

/// `summary.json` of a networked run.
#[derive(Serialize)]
struct RunSummary {
    mission: String,
    law: String,
    n: usize,
    dim: usize,
    mode: &'static str,
    converged: bool,
    interrupted: bool,
    targets: Vec<TargetOutcome>,
    #[serde(rename = "final")]
    final_errors: FinalErrors,
    final_live: Vec<u32>,
    steps: u64,
    sim_time_s: f64,
    wall_time_s: f64,
    messages: WorldStats,
    /// Periods the world process was down (crash, then `--resume`).
    outages: Vec<Outage>,
    loop_latency_ms: Latency,
}

#[derive(Serialize)]
struct Latency {
    samples: usize,
    p50: f64,
    p99: f64,
}

struct Io {
    rec: Recorder,
    /// object.csv and object_metrics.csv, when the mission carries an elastic object.
    obj: Option<ObjectRecorder>,
    events: std::fs::File,
    t0: Instant,
}

impl Io {
    fn event(&mut self, t_sim: f64, source: &str, id: Option<u32>, kind: &str, detail: &str) {
        self.event_at(mission_net::unix_ms(), t_sim, source, id, kind, detail)
    }

    /// An event stamped `unix_ms` by whoever observed it (an agent's own clock for its events).
    fn event_at(&mut self, unix_ms: u64, t_sim: f64, source: &str, id: Option<u32>, kind: &str, detail: &str) {
        let detail: serde_json::Value =
            serde_json::from_str(detail).unwrap_or(serde_json::Value::String(detail.into()));
        let line = serde_json::json!({
            "t": t_sim, "unix_ms": unix_ms, "source": source, "id": id, "kind": kind, "detail": detail,
        });
        // One write of the whole line (O_APPEND): a crash never leaves half an event, and other
        // writers (mission run's fault log) never interleave within a line.
        let _ = self.events.write_all(format!("{line}\n").as_bytes());
        tracing::info!(source, ?id, kind, %detail, "event");
    }

    fn world_events(&mut self, t: f64, evs: &mut Vec<WorldEvent>) {
        for e in evs.drain(..) {
            self.event(t, "world", e.id, e.kind, &e.detail);
        }
    }
}

/// The run's files: a fresh run creates them, a resumed one cuts them back to its checkpoint.
struct Opened {
    mission: Mission,
    text: String,
    out: PathBuf,
    io: Io,
    checkpoint: Option<Checkpoint>,
    lockstep: bool,
    full_duration: bool,
}

fn open_run(args: &Args) -> anyhow::Result<Opened> {
    let events_file = |path: &std::path::Path, truncate: bool| {
        std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .and_then(|f| {
                if truncate {
                    f.set_len(0)?;
                }
                Ok(f)
            })
            .with_context(|| format!("opening {}", path.display()))
    };
    if args.mission.is_some() && args.resume.is_some() && args.out != args.resume {
        return Err(BadInput("--resume DIR with a mission file needs --out DIR, the same DIR".into()).into());
    }
    let fresh_start =
        args.mission.is_some() && args.resume.as_ref().is_some_and(|d| !d.join("checkpoint.json").exists());
    if let Some(dir) = args.resume.as_ref().filter(|_| !fresh_start) {
        let mission_path = dir.join("mission.toml");
        let text = std::fs::read_to_string(&mission_path).map_err(|e| {
            BadInput(format!("--resume {}: cannot read {}: {e}", dir.display(), mission_path.display()))
        })?;
        let mission =
            Mission::parse(&mission_path.display().to_string(), &text).map_err(|e| BadInput(e.to_string()))?;
        let ck_path = dir.join("checkpoint.json");
        let ck: Checkpoint = std::fs::read_to_string(&ck_path)
            .map_err(|e| BadInput(format!("--resume {}: cannot read {}: {e}", dir.display(), ck_path.display())))
            .and_then(|t| serde_json::from_str(&t).map_err(|e| BadInput(format!("{}: {e}", ck_path.display()))))?;
        // Rows after the checkpoint describe a state the crash lost: cut them (and any torn
        // line) so the records continue exactly where the resumed world does.
        record::truncate(&dir.join("trajectory.csv"), ck.trajectory_bytes).context("cutting trajectory.csv")?;
        record::truncate(&dir.join("metrics.csv"), ck.metrics_bytes).context("cutting metrics.csv")?;
        let obj = match ck.object_bytes {
            Some((pb, mb)) => {
                record::truncate(&dir.join("object.csv"), pb).context("cutting object.csv")?;
                record::truncate(&dir.join("object_metrics.csv"), mb).context("cutting object_metrics.csv")?;
                Some(ObjectRecorder::append(dir).context("reopening the object records")?)
            }
            None => None,
        };
        let torn = record::cut_torn_line(&dir.join("events.jsonl")).unwrap_or(0);
        if torn > 0 {
            tracing::warn!(bytes = torn, "cut a torn last line off events.jsonl");
        }
        let rec = Recorder::append(dir, mission.dim).context("reopening the records")?;
        let events = events_file(&dir.join("events.jsonl"), false)?;
        return Ok(Opened {
            lockstep: ck.lockstep,
            full_duration: ck.full_duration,
            mission,
            text,
            out: dir.clone(),
            io: Io { rec, obj, events, t0: Instant::now() },
            checkpoint: Some(ck),
        });
    }
    let (Some(file), Some(out)) = (&args.mission, &args.out) else {
        return Err(BadInput("give a mission file and --out DIR, or --resume DIR".into()).into());
    };
    let mission = Mission::load(file).map_err(|e| BadInput(e.to_string()))?;
    let text = std::fs::read_to_string(file).context("reading the mission")?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    std::fs::write(out.join("mission.toml"), &text).context("copying the mission into the run directory")?;
    let _ = std::fs::remove_file(out.join("checkpoint.json"));
    let _ = std::fs::remove_file(out.join("summary.json"));
    let rec = Recorder::create(out, mission.dim).with_context(|| format!("records in {}", out.display()))?;
    let obj = match mission.object {
        Some(_) => Some(ObjectRecorder::create(out).context("creating the object records")?),
        None => None,
    };
    let events = events_file(&out.join("events.jsonl"), true)?;
    Ok(Opened {
        mission,
        text,
        out: out.clone(),
        io: Io { rec, obj, events, t0: Instant::now() },
        checkpoint: None,
        lockstep: args.lockstep,
        full_duration: args.full_duration,
    })
}

async fn run(args: Args) -> anyhow::Result<bool> {
    let Opened { mission, text, out, mut io, checkpoint, lockstep, full_duration } = open_run(&args)?;
    let n = mission.n();
    let keys = Keys::new(&mission.name);
    let team = mission.name.clone();
    let parent = std::os::unix::process::parent_id();

    let session = args.zenoh.open().await?;
    tracing::info!(team = %team, zid = %session.zid(), "world session open");
    let _token = session.liveliness().declare_token(keys.alive_world()).await.map_err(anyhow_z)?;
    let queryable = session.declare_queryable(keys.mission()).await.map_err(anyhow_z)?;

    let (tx, mut rx) = mpsc::channel::<Net>(8192);
    let mut subs = Vec::new();
    for (kind, key) in [(Kind::Cmd, keys.cmds()), (Kind::Event, keys.events()), (Kind::Stats, keys.all_stats())] {
        let tx = tx.clone();
        let sub = session
            .declare_subscriber(key)
            .callback(move |s| {
                // Never block a zenoh thread: a full queue drops (and the loop counts it).
                let _ = tx.try_send(Net::Msg {
                    kind,
                    key: s.key_expr().as_str().to_string(),
                    bytes: s.payload().to_bytes().into_owned(),
                });
            })
            .await
            .map_err(anyhow_z)?;
        subs.push(sub);
    }
    let tx_alive = tx.clone();
    let _alive = session
        .liveliness()
        .declare_subscriber(keys.alive_all())
        .history(true)
        .callback(move |s| {
            let _ = tx_alive
                .try_send(Net::Alive { key: s.key_expr().as_str().to_string(), up: s.kind() == SampleKind::Put });
        })
        .await
        .map_err(anyhow_z)?;
    let mut pubs = Vec::with_capacity(n);
    for i in 0..n as u32 {
        pubs.push(
            session
                .declare_publisher(keys.sense(i))
                .congestion_control(CongestionControl::Drop)
                .priority(Priority::RealTime)
                .express(true)
                .await
                .map_err(anyhow_z)?,
        );
    }

    let mut core = WorldCore::new(mission.clone(), lockstep);
    let mut tokens = TokenTable::default();
    let mut outages = Vec::new();
    let mut wait_for = n;
    if let Some(ck) = &checkpoint {
        core.restore(ck).map_err(|e| BadInput(format!("--resume: {e}")))?;
        let now_ms = mission_net::unix_ms();
        outages = ck.outages.clone();
        outages.push(Outage {
            last_checkpoint_unix_ms: ck.unix_ms,
            resumed_unix_ms: now_ms,
            duration_s: now_ms.saturating_sub(ck.unix_ms) as f64 / 1000.0,
            resumed_at_k: ck.k,
        });
        wait_for = ck.live.len();
        let o = outages.last().expect("just pushed");
        io.event(
            core.time(),
            "world",
            None,
            "world-resumed",
            &format!("{{\"k\":{},\"outage_upper_bound_s\":{}}}", ck.k, o.duration_s),
        );
    }
    let mut wevents = Vec::new();
    let mission_reply = wire::encode(&team, &Body::Mission { toml: text });
    let mut sigterm =
        tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).context("SIGTERM handler")?;
    let mut interrupted = false;

    // Handles one network input; returns nothing, updates the core.
    let clock = Instant::now();
    let now = |c: &Instant| c.elapsed().as_secs_f64();
    macro_rules! on_net {
        ($m:expr) => {
            match $m {
                Net::Alive { key, up } => {
                    if let Some(Token::Robot { id, zid }) = keys.parse_token(&key) {
                        if let Some(live) = tokens.apply(id, &zid, up) {
                            core.token(id, live, &mut wevents);
                        }
                    }
                }
                Net::Msg { kind, key, bytes } => match Keys::id_of(&key) {
                    None => core.drop_msg("bad-key"),
                    Some(kid) => match wire::decode_for_key(&bytes, &team, n, kid) {
                        Err(e) => {
                            tracing::debug!(%key, error = %e, "dropped message");
                            core.drop_msg(e.reason());
                        }
                        Ok(body) => match (kind, body) {
                            (Kind::Cmd, Body::Command { id, tick, vel }) => core.command_in(now(&clock), id, tick, wire::from_wire(vel)),
                            (Kind::Event, Body::Event { id, unix_ms, kind, detail }) => {
                                io.event_at(unix_ms, core.time(), "agent", Some(id), &kind, &detail)
                            }
                            (Kind::Stats, Body::Stats { id, counters }) => core.agent_stats(id, counters),
                            _ => core.drop_msg("wrong-body-for-key"),
                        },
                    },
                },
            }
        };
    }

    // Wait for the team.
    let wait_deadline = Instant::now() + Duration::from_secs_f64(args.wait_agents_s);
    let mut last_log = Instant::now() - Duration::from_secs(10);
    io.event(core.time(), "world", None, "world-up", &format!("{{\"lockstep\":{lockstep}}}"));
    while core.tokens().len() < wait_for && Instant::now() < wait_deadline {
        if last_log.elapsed() >= Duration::from_secs(2) {
            tracing::info!("waiting for agents: {}/{} live", core.tokens().len(), n);
            last_log = Instant::now();
        }
        tokio::select! {
            Some(m) = rx.recv() => on_net!(m),
            Ok(q) = queryable.recv_async() => { let _ = q.reply(keys.mission(), mission_reply.clone()).await; }
            _ = tokio::time::sleep(Duration::from_millis(100)) => {}
            _ = tokio::signal::ctrl_c() => { interrupted = true; break; }
            _ = sigterm.recv() => { interrupted = true; break; }
        }
        if args.exit_with_parent && mission_net::parent_gone(parent) {
            interrupted = true;
            break;
        }
        io.world_events(core.time(), &mut wevents);
    }
    tracing::info!("starting with {}/{} agents live", core.tokens().len(), n);

    let dt = mission.dt();
    let steps = mission.steps();
    let started = Instant::now();
    let mut last_status = Instant::now() - Duration::from_secs(1);
    let mut last_sample: Option<Sample> = None;
    let mut delayed: sim_world::link::DelayQueue<Outgoing> = Default::default();
    let mut finished = interrupted;
    let k0 = core.k();
    let every = ((args.checkpoint_every_s / dt).round() as u64).max(1);
    let mut prev_live: Vec<u32> = Vec::new();
    let mut prev_inside = false;
    while !finished {
        // ---- checkpoint (records synced first: a checkpoint never points past what is on disk)
        if (core.k() - k0).is_multiple_of(every) {
            io.rec.sync().context("syncing the records")?;
            let (tb, mb) = io.rec.lengths().context("measuring the records")?;
            let mut ck = core.checkpoint(tb, mb, mission_net::unix_ms(), full_duration);
            if let Some(o) = io.obj.as_mut() {
                ck.object_bytes = Some(o.sync_lengths().context("syncing the object records")?);
            }
            ck.outages = outages.clone();
            record::write_json_atomic(&out.join("checkpoint.json"), &ck).context("writing checkpoint.json")?;
        }
        // ---- sample Q_k, record it, hand out tick k's sensing
        let sample = core.sample();
        if sample.live != prev_live {
            io.event(sample.t, "world", None, "live-set", &format!("{{\"live\":{:?}}}", sample.live));
        }
        if sample.inside && (!prev_inside || sample.live != prev_live) {
            io.event(
                sample.t,
                "world",
                None,
                "formation-in",
                &format!("{{\"live\":{:?},\"target\":{}}}", sample.live, sample.target),
            );
        } else if !sample.inside && prev_inside {
            io.event(
                sample.t,
                "world",
                None,
                "formation-out",
                &format!("{{\"live\":{:?},\"target\":{}}}", sample.live, sample.target),
            );
        }
        prev_inside = sample.inside;
        prev_live = sample.live.clone();
        io.rec.positions(sample.t, core.positions()).context("writing trajectory.csv")?;
        if let (Some(r), Some(obj)) = (io.obj.as_mut(), core.object()) {
            r.sample(sample.t, obj).context("writing object.csv")?;
        }
        io.rec.metrics(sample.t, &sample.metrics, sample.target).context("writing metrics.csv")?;
        if let Some(j) = sample.reached {
            io.event(sample.t, "world", None, "target-reached", &format!("{{\"target\":{j}}}"));
        }
        if args.status && last_status.elapsed() >= Duration::from_millis(500) {
            print_status(&sample, n);
            last_status = Instant::now();
        }
        let done = core.progress().done() && !full_duration;
        let k = sample.k;
        last_sample = Some(sample);
        if done || k >= steps {
            break;
        }
        let mut members = core.live();
        for o in core.sensing(now(&clock)) {
            publish_or_hold(&pubs, &team, o, now(&clock), &mut delayed).await;
        }

        // ---- wait: until the next tick (free-running) or every command of tick k (lockstep)
        let tick_end = started + Duration::from_secs_f64((k + 1 - k0) as f64 * dt);
        let mut stall_log = Instant::now();
        loop {
            if lockstep {
                if core.lockstep_ready(&members) && !members.is_empty() {
                    break;
                }
                let live = core.live();
                if live != members {
                    // A robot came or went while we waited: ask again with the new team.
                    members = live;
                    for o in core.sensing(now(&clock)) {
                        publish_or_hold(&pubs, &team, o, now(&clock), &mut delayed).await;
                    }
                }
                if stall_log.elapsed() > Duration::from_secs(5) {
                    tracing::warn!(tick = k, ?members, "lockstep: still waiting for commands");
                    stall_log = Instant::now();
                }
            } else if Instant::now() >= tick_end {
                break;
            }
            let next_delayed = delayed.next_due().into_iter().chain(core.next_due()).fold(f64::INFINITY, f64::min);
            let wake = if lockstep { Instant::now() + Duration::from_millis(50) } else { tick_end };
            let wake = if next_delayed.is_finite() {
                wake.min(clock + Duration::from_secs_f64(next_delayed.max(0.0)))
            } else {
                wake
            };
            tokio::select! {
                Some(m) = rx.recv() => on_net!(m),
                Ok(q) = queryable.recv_async() => { let _ = q.reply(keys.mission(), mission_reply.clone()).await; }
                _ = tokio::time::sleep_until(wake.into()) => {}
                _ = tokio::signal::ctrl_c() => { interrupted = true; finished = true; break; }
                _ = sigterm.recv() => { interrupted = true; finished = true; break; }
            }
            let t = now(&clock);
            core.poll(t);
            for o in delayed.pop_due(t) {
                publish(&pubs, &team, &o).await;
            }
            io.world_events(core.time(), &mut wevents);
            if args.exit_with_parent && mission_net::parent_gone(parent) {
                interrupted = true;
                finished = true;
                break;
            }
        }
        if finished {
            break;
        }
        core.step(now(&clock), &mut wevents);
        io.world_events(core.time(), &mut wevents);
    }

    // ---- summary
    io.rec.flush().context("flushing records")?;
    if let Some(o) = io.obj.as_mut() {
        o.flush().context("flushing the object records")?;
    }
    let last = match last_sample {
        Some(s) => s,
        None => core.sample(),
    };
    if args.status {
        print_status(&last, n);
    }
    let lat = core.latency();
    let summary = RunSummary {
        mission: mission.name.clone(),
        law: mission.controller.law.name().into(),
        n,
        dim: mission.dim.n(),
        mode: if lockstep { "lockstep" } else { "free-running" },
        converged: core.progress().done(),
        interrupted,
        targets: core.progress().outcomes(),
        final_errors: FinalErrors::from(&last.metrics),
        final_live: last.live.clone(),
        steps: last.k,
        sim_time_s: last.t,
        wall_time_s: io.t0.elapsed().as_secs_f64(),
        messages: core.stats.clone(),
        outages,
        loop_latency_ms: Latency {
            samples: lat.len(),
            p50: percentile(lat, 50.0) * 1e3,
            p99: percentile(lat, 99.0) * 1e3,
        },
    };
    io.event(
        last.t,
        "world",
        None,
        "world-end",
        &format!("{{\"converged\":{},\"interrupted\":{interrupted}}}", summary.converged),
    );
    record::write_json_atomic(&out.join("summary.json"), &summary).context("writing summary.json")?;
    tracing::info!(converged = summary.converged, "world done");
    let _ = session.close().await;
    Ok(summary.converged)
}

async fn publish_or_hold(
    pubs: &[zenoh::pubsub::Publisher<'_>],
    team: &str,
    o: Outgoing,
    now: f64,
    delayed: &mut sim_world::link::DelayQueue<Outgoing>,
) {
    if o.delay > 0.0 {
        delayed.push(now + o.delay, o);
    } else {
        publish(pubs, team, &o).await;
    }
}

async fn publish(pubs: &[zenoh::pubsub::Publisher<'_>], team: &str, o: &Outgoing) {
    if let Err(e) = pubs[o.id as usize].put(wire::encode(team, &o.body)).await {
        tracing::warn!(id = o.id, error = %e, "publishing sensing failed");
    }
}

fn print_status(s: &Sample, n: usize) {
    let line = serde_json::json!({
        "t": s.t, "gamma": s.metrics.gamma, "e0": s.metrics.e_0.norm(), "e_theta": s.metrics.e_theta,
        "e_s": s.metrics.e_s, "live": s.live.len(), "n": n, "target": s.target,
    });
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "STATUS {line}");
    let _ = out.flush();
}

fn anyhow_z(e: zenoh::Error) -> anyhow::Error {
    anyhow::anyhow!("zenoh: {e}")
}
