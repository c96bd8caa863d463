//! `mission view` and `mission run --view`: the team in a web browser (issue 13). One page,
//! embedded in the binary (`view/index.html`, inline JS and CSS, no build step, nothing fetched
//! from elsewhere), served by `tiny_http`: the robots with their ids and trails, the team
//! polygon, the active target as a ghost, the live sub-team, the robots the watchdog stopped,
//! a timeline of membership changes, faults and retargets, and plots of γ, ‖e_0‖, e_θ, e_s.
//!
//! Two sources feed the same page:
//! - **live** (`live.rs`): a read-only Zenoh observer of a running team, fed by the world's
//!   `frame` and `log` keys, into the hub (`hub.rs`) the server (`http.rs`) reads; the page
//!   gets its state with the HTML and then follows it as server-sent events;
//! - **replay** (`replay.rs`): a records directory, sent whole with the page, with a time
//!   slider (`?t=SECONDS` opens it at a chosen time).
//!
//! Everything the page draws is computed here — ghost points with [`Formation::target_position`],
//! membership and watchdog state, the timeline's texts — so the page only draws. The JSON the
//! page reads is built by hand (`serde_json::json!`): it is this module's boundary, as the wire
//! format is the processes'.

pub mod foxglove;
mod http;
mod hub;
mod live;
mod replay;

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use mission::event::{Event, EventRecord, RetargetBy};
use mission::exit::BadInput;
use mission::law::{Dim, Formation, Target, Vec3};
use mission::wire::to_wire;
use mission::{Mission, TargetSpec};
use mission_net::tls::{Identity, Want};
use mission_net::ZenohArgs;
use serde_json::{json, Value};

pub use live::Live;

/// Where the view is served unless `--addr`/`--view ADDR` says otherwise: loopback only (the
/// page shows the team's true positions to whoever reaches it).
pub const DEFAULT_ADDR: &str = "127.0.0.1:8080";

/// The page, with `__DEFORMO_BOOT__` where the state it opens with goes.
const PAGE: &str = include_str!("view/index.html");

/// Options of `mission view`.
#[derive(clap::Args, Debug)]
pub struct ViewArgs {
    /// A records directory to replay (mission.toml, trajectory.csv, metrics.csv and, if there,
    /// events.jsonl), with a time slider. Give either DIR or --team.
    #[arg(required_unless_present = "team", conflicts_with = "team")]
    pub dir: Option<PathBuf>,
    /// Join this running team as a read-only observer (the mission's `name`); connect with
    /// -e/--connect to its router or world, and --tls DIR (the `observer` certificates) in
    /// secure mode.
    #[arg(long)]
    pub team: Option<String>,
    /// With DIR: the mission file, for records that have no mission.toml.
    #[arg(long, value_name = "FILE", requires = "dir")]
    pub mission: Option<PathBuf>,
    /// Where to serve the page, HOST:PORT.
    #[arg(long, value_name = "ADDR", default_value = DEFAULT_ADDR)]
    pub addr: String,
    /// With --team: also serve the team live to Foxglove at ADDR (default 127.0.0.1:8765), over
    /// its WebSocket protocol, with the channels of the MCAP export.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = foxglove::DEFAULT_ADDR)]
    pub foxglove: Option<String>,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// Runs `mission view` until Ctrl-C (exit 0) or an error.
pub fn main(args: ViewArgs) -> anyhow::Result<ExitCode> {
    match (&args.dir, &args.team) {
        (Some(dir), _) => {
            if args.foxglove.is_some() {
                return Err(BadInput(format!(
                    "{}: --foxglove serves a running team live: give --team NAME (a records directory goes to Foxglove as `mission export DIR --mcap FILE`)",
                    dir.display()
                ))
                .into());
            }
            if !args.zenoh.connect.is_empty() || !args.zenoh.listen.is_empty() || args.zenoh.tls.is_some() {
                return Err(BadInput(format!(
                    "{}: a records directory is replayed from its files; -e/--connect, -l/--listen and --tls are for --team",
                    dir.display()
                ))
                .into());
            }
            let records = replay::load(dir, args.mission.as_deref())?;
            let boot = replay::boot(&records);
            let bound = http::bind(&args.addr, "--addr")?;
            let url = bound.url.clone();
            let (frames, samples) = (records.frames.len(), records.samples);
            let served = http::serve(bound, http::Content::Replay(Arc::new(page(&boot))))?;
            eprintln!(
                "view: {url} — replay of {} ({frames} of {samples} samples, {} events); Ctrl-C to stop",
                dir.display(),
                records.events.len()
            );
            wait_for_signal()?;
            served.stop();
            Ok(ExitCode::SUCCESS)
        }
        (None, Some(team)) => watch_team(args.zenoh, team, &args.addr, args.foxglove.as_deref()),
        (None, None) => Err(BadInput("give a records directory DIR or --team NAME".into()).into()),
    }
}

/// `mission view --team NAME`: an observer session of the running team, the page served
/// until Ctrl-C.
fn watch_team(mut zenoh: ZenohArgs, team: &str, addr: &str, fox: Option<&str>) -> anyhow::Result<ExitCode> {
    mission::spec::validate_team_name(team).map_err(|m| BadInput(format!("--team: {m}")))?;
    if zenoh.connect.is_empty() && zenoh.config.is_none() {
        return Err(BadInput(
            "--team: give the team's router or world endpoint with -e/--connect (e.g. -e tcp/127.0.0.1:7447)".into(),
        )
        .into());
    }
    mission_process::init_tracing();
    // An observer is a leaf: a client of the router (or of the world in a mesh), listening on
    // nothing, unless told otherwise.
    if zenoh.mode.is_none() && zenoh.listen.is_empty() {
        zenoh.mode = Some(mission_net::Mode::Client);
    }
    zenoh.secure(Want::Exactly(Identity::Observer), Some(team))?;
    zenoh.to_config()?;
    let bound = http::bind(addr, "--addr")?;
    let url = bound.url.clone();
    let hub = hub::Hub::new(team, None, format!("team {team} via {}", zenoh.connect.join(", ")));
    let served = http::serve(bound, http::Content::Live(hub.clone()))?;
    eprintln!("view: {url} — team {team} (read-only observer); Ctrl-C to stop");
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
    let ended = rt.block_on(async {
        if let Some(fox) = fox {
            let f = foxglove::Foxglove::start(fox, "--foxglove").await?;
            eprintln!("foxglove: ws://{fox} — team {team} over Foxglove's WebSocket protocol (port {})", f.port());
            hub.set_foxglove(f);
        }
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
        tokio::select! {
            r = live::observe(hub.clone(), zenoh, true) => r,
            _ = tokio::signal::ctrl_c() => Ok(()),
            _ = term.recv() => Ok(()),
        }
    });
    hub.close();
    served.stop();
    ended.map(|()| ExitCode::SUCCESS)
}

/// Blocks until SIGINT or SIGTERM.
fn wait_for_signal() -> anyhow::Result<()> {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    rt.block_on(async {
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
        tokio::select! {
            r = tokio::signal::ctrl_c() => r,
            _ = term.recv() => Ok(()),
        }
    })?;
    Ok(())
}

/// The page with its opening state `boot` (JSON) in `<script id="boot">`. `<` is escaped so
/// that no string in the data can close the script element.
fn page(boot: &Value) -> String {
    let text = serde_json::to_string(boot).unwrap_or_else(|_| "null".into()).replace('<', "\\u003c");
    PAGE.replacen("__DEFORMO_BOOT__", &text, 1)
}

/// A point as the page reads it, `[x, y, z]` (z = 0 in 2D).
fn point(v: Vec3) -> Value {
    json!(to_wire(v))
}

/// The ghost of `target`: robot i's place in it, c + s·R(θ, axis)·(C_i − c̄) (eq. (2)), for
/// every robot of the full team, in id order.
fn ghost(formation: &Formation, target: &Target) -> Value {
    Value::Array((0..formation.len()).map(|i| point(formation.target_position(target, i))).collect())
}

/// A target as the page shows it: centroid, angle (degrees), axis, scale, hold, ghost.
fn target_json(formation: &Formation, spec: &TargetSpec) -> Value {
    let t = &spec.target;
    json!({
        "centroid": to_wire(t.centroid),
        "theta_deg": t.theta.to_degrees(),
        "axis": to_wire(t.axis),
        "scale": t.scale,
        "hold_s": spec.hold_s,
        "ghost": ghost(formation, t),
    })
}

/// What the page needs of the mission: the team, its shape and start, the mission's targets.
fn scene_json(m: &Mission, formation: &Formation, source: &str) -> Value {
    let points = |ps: &[Vec3]| Value::Array(ps.iter().map(|p| point(*p)).collect());
    let dim = match m.dim {
        Dim::D2 => 2,
        Dim::D3 => 3,
    };
    json!({
        "name": m.name,
        "dim": dim,
        "n": m.n(),
        "law": m.controller.law.name(),
        "rate_hz": m.rate_hz,
        "duration_s": m.world.duration_s,
        "shape": points(&m.shape),
        "start": points(&m.start),
        "targets": m.targets.iter().map(|t| target_json(formation, t)).collect::<Vec<_>>(),
        "source": source,
        // Robots with bodies (issue 31): each body's radius, and the separation the filter keeps
        // between controlled points (drawn as a dashed circle of half of it around each).
        "safety": m.safety.map(|b| json!({
            "radius": b.radius_m,
            "z_scale": b.z_scale,
            "separation": m.separation(),
            "filter": b.enabled,
        })),
    })
}

/// Where each robot's body is, when that is not its controlled point (a unicycle's axle:
/// `mission::safety::centres`, the rule the world's contact measurement uses); null otherwise,
/// and the page draws the body around the position.
fn bodies_json(m: &Mission, q: &[[f64; 3]], headings: &[f64]) -> Value {
    let (Some(u), Some(_)) = (m.world.unicycle.as_ref(), m.safety) else { return Value::Null };
    if headings.len() != q.len() {
        return Value::Null;
    }
    let q: Vec<Vec3> = q.iter().map(|p| Vec3::new(p[0], p[1], p[2])).collect();
    let mut centres = Vec::with_capacity(q.len());
    mission::safety::centres(Some(u), &q, headings, &mut centres);
    Value::Array(centres.into_iter().map(point).collect())
}

/// The timeline's group and text of an event, for the events the timeline shows: the world's
/// membership (`live-set`, robots up and down), faults, watchdog stops, retargets, targets
/// reached and the world's own life. An agent's view of its membership is left out: every
/// agent reports the same change, and the world's `live-set` is the one the run is judged by.
fn describe(e: &Event, id: Option<u32>) -> Option<(&'static str, String)> {
    let robot = || id.map(|i| format!("robot {i}")).unwrap_or_else(|| "a robot".into());
    let ids = |v: &[u32]| v.iter().map(u32::to_string).collect::<Vec<_>>().join(" ");
    Some(match e {
        Event::LiveSet { live } => ("membership", format!("live: {}", ids(live))),
        Event::AgentUp {} => ("membership", format!("{} up", robot())),
        Event::AgentDown {} => ("membership", format!("{} down", robot())),
        Event::Fault { action, at_s } => {
            let on = id.map(|i| format!(" robot {i}")).unwrap_or_default();
            ("fault", format!("fault: {}{on} (scheduled at {at_s} s)", action.name()))
        }
        Event::WatchdogStop { command_age_s } => {
            ("watchdog", format!("watchdog stopped {} (last command {command_age_s:.2} s old)", robot()))
        }
        Event::WatchdogResume {} => ("watchdog", format!("{} moving again", robot())),
        Event::Retarget { target, tick, by, goal, .. } => {
            let by = match by {
                RetargetBy::Schedule => "schedule",
                RetargetBy::Operator => "operator",
                RetargetBy::GoalTopic => "goal topic",
            };
            let c = goal.centroid;
            (
                "retarget",
                format!(
                    "retarget to target {target} by {by} at tick {tick}: centroid ({:.2}, {:.2}, {:.2}), θ {:.1}°, scale {:.2}",
                    c[0],
                    c[1],
                    c[2],
                    goal.theta.to_degrees(),
                    goal.scale
                ),
            )
        }
        Event::TargetReached { target } => ("target", format!("target {target} reached")),
        Event::Contact { a, b, depth } => ("contact", format!("CONTACT: robots {a} and {b} overlap {depth:.3} m")),
        Event::Parted { a, b, depth } => {
            ("contact", format!("robots {a} and {b} parted (deepest overlap {depth:.3} m)"))
        }
        Event::WorldStart { lockstep } => {
            ("world", format!("world started{}", if *lockstep { " (lockstep)" } else { "" }))
        }
        Event::WorldResumed { k, outage_upper_bound_s } => {
            ("world", format!("world resumed at tick {k} (outage ≤ {outage_upper_bound_s:.1} s)"))
        }
        Event::WorldEnd { converged, interrupted } => (
            "world",
            format!(
                "run ended: {}{}",
                if *converged { "every target reached" } else { "not converged" },
                if *interrupted { ", interrupted" } else { "" }
            ),
        ),
        _ => return None,
    })
}

/// One timeline entry, at simulated time `t` (`estimated` when the line had no simulated time
/// and `t` was inferred from its wall-clock stamp).
fn timeline_entry(rec: &EventRecord, t: f64, estimated: bool) -> Option<Value> {
    let (group, text) = describe(&rec.event, rec.id)?;
    Some(json!({
        "t": t,
        "est": estimated,
        "kind": rec.event.kind(),
        "group": group,
        "id": rec.id,
        "text": text,
    }))
}

/// How long an SSE client waits for news before it sends a keep-alive comment (a proxy or the
/// browser closes an idle stream after a minute or so; 10 s also bounds how long a thread
/// serves a client that went away).
const KEEPALIVE: Duration = Duration::from_secs(10);

#[cfg(test)]
mod tests {
    use super::*;
    use mission::event::Source;
    use mission::wire::WireTarget;

    fn hexagon() -> Mission {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../missions/hexagon.toml");
        Mission::load(std::path::Path::new(path)).unwrap()
    }

    /// A unicycle's body is drawn around its axle, l behind the look-ahead point along its
    /// heading (computed here, not by `mission::safety`); the scene says the radius and the
    /// separation; point robots have neither.
    #[test]
    fn bodies_are_drawn_around_the_axles_and_the_scene_gives_their_size() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../missions/turtlebots-lineup.toml");
        let m = Mission::load(std::path::Path::new(path)).unwrap();
        let n = m.n();
        let q: Vec<[f64; 3]> = (0..n).map(|i| [i as f64, 1.0, 0.0]).collect();
        let th: Vec<f64> = (0..n).map(|i| 0.5 * i as f64).collect();
        let b = bodies_json(&m, &q, &th);
        for i in 0..n {
            let want = [q[i][0] - 0.1 * th[i].cos(), q[i][1] - 0.1 * th[i].sin()];
            for (k, w) in want.iter().enumerate() {
                assert!((b[i][k].as_f64().unwrap() - w).abs() < 1e-12, "robot {i}: {} vs {want:?}", b[i]);
            }
        }
        let scene = scene_json(&m, &m.formation(), "test");
        assert_eq!(scene["safety"]["radius"], json!(0.105));
        assert!((scene["safety"]["separation"].as_f64().unwrap() - (0.21 + 0.02 + 0.2)).abs() < 1e-12, "{scene}");
        assert_eq!(scene["safety"]["filter"], json!(true));
        let h = hexagon();
        assert_eq!(scene_json(&h, &h.formation(), "test")["safety"], Value::Null);
        assert_eq!(bodies_json(&h, &q, &[]), Value::Null);
    }

    /// The ghost is the target's formula computed independently: c + s R(θ) (C_i − c̄).
    #[test]
    fn the_ghost_is_each_robots_place_in_the_target() {
        let m = hexagon();
        let f = m.formation();
        let g = ghost(&f, &m.targets[0].target);
        let c_bar = m.shape.iter().fold(Vec3::zeros(), |a, p| a + p) / m.n() as f64;
        let (s, th) = (1.5, 30f64.to_radians());
        for (i, c) in m.shape.iter().enumerate() {
            let d = c - c_bar;
            let want = [4.0 + s * (th.cos() * d.x - th.sin() * d.y), 2.0 + s * (th.sin() * d.x + th.cos() * d.y), 0.0];
            for k in 0..3 {
                let got = g[i][k].as_f64().unwrap();
                assert!((got - want[k]).abs() < 1e-12, "robot {i} axis {k}: {got} vs {want:?}");
            }
        }
    }

    #[test]
    fn the_page_embeds_its_state_and_no_string_can_close_the_script() {
        let p = page(&json!({"text": "</script><script>alert(1)</script>"}));
        assert!(!p.contains("__DEFORMO_BOOT__"));
        assert_eq!(p.matches("</script>").count(), PAGE.matches("</script>").count());
        let start = p.find("<script id=\"boot\" type=\"application/json\">").unwrap();
        let rest = &p[start..];
        let body = &rest[rest.find('>').unwrap() + 1..rest.find("</script>").unwrap()];
        let v: Value = serde_json::from_str(body).unwrap();
        assert_eq!(v["text"], "</script><script>alert(1)</script>");
    }

    #[test]
    fn the_timeline_names_faults_membership_and_retargets_and_skips_agents_views() {
        let rec = |id, event| EventRecord { t: Some(1.0), unix_ms: 0, source: Source::World, id, event };
        let fault = rec(Some(2), Event::Fault { action: mission::FaultKind::Kill, at_s: 5.0 });
        assert_eq!(timeline_entry(&fault, 5.0, true).unwrap()["text"], "fault: kill robot 2 (scheduled at 5 s)");
        let live = rec(None, Event::LiveSet { live: vec![0, 1, 3] });
        assert_eq!(timeline_entry(&live, 1.0, false).unwrap()["text"], "live: 0 1 3");
        let goal = WireTarget { centroid: [1.0, 2.0, 0.0], theta: 0.5, axis: [0.0, 0.0, 1.0], scale: 2.0, hold_s: 0.0 };
        let rt = rec(None, Event::Retarget { target: 1, tick: 300, by: RetargetBy::Operator, nonce: 7, goal });
        let e = timeline_entry(&rt, 3.0, false).unwrap();
        assert_eq!(e["group"], "retarget");
        assert!(e["text"].as_str().unwrap().starts_with("retarget to target 1 by operator at tick 300"), "{e}");
        let agent = rec(Some(1), Event::Membership { members: vec![0], joined: vec![], left: vec![1], t_agent: 0.0 });
        assert!(timeline_entry(&agent, 1.0, false).is_none());
    }
}
