//! The hub of the live view: what a page needs to open — the scene, a thinned history of
//! frames for trails and plots, the latest frame with its ghost, the timeline — and the recent
//! messages, which each event stream follows from the id the page had. Fed by the observer
//! (`live.rs`, from Zenoh's callbacks) and read by the server (`http.rs`, a thread per page):
//! it holds no session and no socket, so both depend on it and neither on the other.
//!
//! A world that is killed and resumed is a new epoch, whose ticks restart at its checkpoint:
//! the hub drops the history past that point, as the records do.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::io::Write;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::Instant;

use mission::event::{Event, EventRecord};
use mission::law::Formation;
use mission::wire::{self, Body};
use mission::Mission;
use serde_json::{json, Value};

use super::{bodies_json, scene_json, target_json, timeline_entry, KEEPALIVE};

/// Frames kept for trails and plots. Past this the older half is thinned to every other frame,
/// so a long run keeps its whole course at a coarser step: at the world's few frames a second
/// 3 000 frames hold ten minutes at full step.
const MAX_HISTORY: usize = 3000;
/// Timeline entries kept (the oldest go first).
const MAX_TIMELINE: usize = 2000;
/// Messages kept for streams that fell behind; one further back gets a fresh snapshot.
const MAX_RECENT: usize = 512;

/// A frame of the history: its time and what the page keeps of it.
struct Past {
    epoch: u64,
    tick: u64,
    t: f64,
    json: Value,
}

/// The world tokens seen, and the session's state.
#[derive(Default)]
struct Status {
    connected: bool,
    note: Option<String>,
    worlds: BTreeSet<String>,
    refused: BTreeMap<&'static str, u64>,
    ended: bool,
}

struct Inner {
    mission: Option<(Arc<Mission>, Arc<Formation>)>,
    scene: Option<Value>,
    status: Status,
    history: Vec<Past>,
    latest: Option<Value>,
    timeline: VecDeque<Value>,
    seq: u64,
    recent: VecDeque<(u64, String)>,
    closed: bool,
}

/// What the live page shows, shared by the observer's callbacks (Zenoh's threads) and the
/// event streams (one thread each).
pub struct Hub {
    pub(super) team: String,
    source: String,
    /// Names this server's ids: a page that reconnects to another server (a new run on the
    /// same port) gets a fresh snapshot instead of resuming at a number of the old one.
    nonce: String,
    inner: Mutex<Inner>,
    changed: Condvar,
    /// `--foxglove`: the same frames and events, served to Foxglove.
    foxglove: Mutex<Option<super::foxglove::Foxglove>>,
}

impl Hub {
    /// A hub of `team`, with its mission if known (else it comes with [`Hub::set_mission`]).
    pub fn new(team: &str, mission: Option<Mission>, source: String) -> Arc<Hub> {
        let nonce = format!("{:x}{:x}", mission_net::unix_ms(), std::process::id());
        let hub = Arc::new(Hub {
            team: team.into(),
            source,
            nonce,
            inner: Mutex::new(Inner {
                mission: None,
                scene: None,
                status: Status::default(),
                history: Vec::new(),
                latest: None,
                timeline: VecDeque::new(),
                seq: 0,
                recent: VecDeque::new(),
                closed: false,
            }),
            changed: Condvar::new(),
            foxglove: Mutex::new(None),
        });
        if let Some(m) = mission {
            hub.set_mission(m);
        }
        hub
    }

    /// Serves what the hub hears to Foxglove too.
    pub fn set_foxglove(&self, f: super::foxglove::Foxglove) {
        *self.foxglove.lock().unwrap_or_else(|p| p.into_inner()) = Some(f);
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A panic elsewhere must not take the view down with it: the state is plain data.
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn id(&self, seq: u64) -> String {
        format!("{}-{seq}", self.nonce)
    }

    /// Appends a message for the streams.
    fn push(&self, g: &mut Inner, event: &str, data: &Value) {
        g.seq += 1;
        let msg = format!("id: {}\nevent: {event}\ndata: {data}\n\n", self.id(g.seq));
        g.recent.push_back((g.seq, msg));
        while g.recent.len() > MAX_RECENT {
            g.recent.pop_front();
        }
        self.changed.notify_all();
    }

    /// The mission is known: the scene can be drawn and frames decoded.
    pub fn set_mission(&self, m: Mission) {
        let formation = Arc::new(m.formation());
        let scene = scene_json(&m, &formation, &self.source);
        let mut g = self.lock();
        g.mission = Some((Arc::new(m), formation));
        g.scene = Some(scene.clone());
        g.status.note = None;
        self.push(&mut g, "scene", &scene);
        self.push_status(&mut g);
    }

    fn status_json(&self, g: &Inner) -> Value {
        json!({
            "connected": g.status.connected,
            "world": !g.status.worlds.is_empty(),
            "note": g.status.note,
            "refused": g.status.refused,
            "ended": g.status.ended,
            "team": self.team,
        })
    }

    fn push_status(&self, g: &mut Inner) {
        let s = self.status_json(g);
        self.push(g, "status", &s);
    }

    /// The session's state (and what the page should say about it).
    pub fn set_session(&self, connected: bool, note: Option<String>) {
        let mut g = self.lock();
        if g.status.connected == connected && g.status.note == note {
            return;
        }
        g.status.connected = connected;
        g.status.note = note;
        self.push_status(&mut g);
    }

    /// A world token appeared (`alive`) or went away.
    pub fn world_token(&self, key: &str, alive: bool) {
        let mut g = self.lock();
        let changed = if alive { g.status.worlds.insert(key.into()) } else { g.status.worlds.remove(key) };
        if changed {
            self.push_status(&mut g);
        }
    }

    pub(super) fn refuse(&self, reason: &'static str) {
        let mut g = self.lock();
        *g.status.refused.entry(reason).or_default() += 1;
        // Said at most once per hundred, so that a flood of garbage is not relayed to pages.
        let n = g.status.refused.values().sum::<u64>();
        if n == 1 || n % 100 == 0 {
            self.push_status(&mut g);
        }
    }

    /// Decodes and validates a `frame` payload (refused messages are counted by reason).
    pub fn frame_bytes(&self, payload: &[u8]) {
        let Some((m, f)) = self.lock().mission.clone() else { return };
        match wire::decode_for_key(payload, &self.team, m.n(), None) {
            Ok(Body::Frame(frame)) => {
                if let Some(fx) = self.foxglove.lock().unwrap_or_else(|p| p.into_inner()).as_mut() {
                    fx.frame(&m, &f, &frame);
                }
                let wire::Frame {
                    epoch,
                    tick,
                    t,
                    target,
                    goal,
                    live,
                    stopped,
                    inside,
                    q,
                    metrics,
                    headings,
                    min_gap,
                    touching,
                } = *frame;
                let spec = goal.spec();
                let mut goal_json = target_json(&f, &spec);
                let ghost = goal_json.as_object_mut().and_then(|o| o.remove("ghost")).unwrap_or(Value::Null);
                let bodies = bodies_json(&m, &q, &headings);
                let frame = json!({
                    "epoch": epoch, "tick": tick, "t": t, "target": target, "goal": goal_json,
                    "positions": q, "ghost": ghost, "live": live, "stopped": stopped,
                    "inside": inside, "metrics": metrics, "bodies": bodies, "min_gap": min_gap,
                    "touching": touching,
                });
                let past = json!({
                    "epoch": epoch, "tick": tick, "t": t, "target": target, "positions": q, "metrics": metrics,
                    "min_gap": min_gap,
                });
                self.frame(Past { epoch, tick, t, json: past }, frame);
            }
            Ok(_) => self.refuse("not-a-frame"),
            Err(e) => self.refuse(e.reason()),
        }
    }

    fn frame(&self, past: Past, frame: Value) {
        let mut g = self.lock();
        if let Some((epoch, tick, t)) = g.history.last().map(|l| (l.epoch, l.tick, l.t)) {
            if epoch == past.epoch && past.tick <= tick {
                // Out of order or repeated within an epoch: the newer one is shown already.
                return;
            }
            if epoch != past.epoch && past.t <= t {
                // A resumed world continues from its checkpoint: what came after it is gone
                // from the records too.
                g.history.retain(|p| p.t < past.t);
            }
        }
        g.history.push(past);
        if g.history.len() > MAX_HISTORY {
            let half = g.history.len() / 2;
            let recent = g.history.split_off(half);
            let mut thinned: Vec<Past> = std::mem::take(&mut g.history).into_iter().step_by(2).collect();
            thinned.extend(recent);
            g.history = thinned;
        }
        g.latest = Some(frame.clone());
        self.push(&mut g, "frame", &frame);
    }

    /// Decodes a `log` payload: a line of the world's events.jsonl.
    pub fn log_bytes(&self, payload: &[u8]) {
        let Some(n) = self.lock().mission.as_ref().map(|(m, _)| m.n()) else { return };
        match wire::decode_for_key(payload, &self.team, n, None) {
            Ok(Body::Log { record }) => self.event(&record),
            Ok(_) => self.refuse("not-a-log"),
            Err(e) => self.refuse(e.reason()),
        }
    }

    /// An event of the run: to the timeline if it is one the timeline shows. An event without
    /// simulated time (`mission run`'s faults) is placed at the latest frame's.
    pub fn event(&self, rec: &EventRecord) {
        let mut g = self.lock();
        let now = g.latest.as_ref().and_then(|f| f["t"].as_f64()).unwrap_or(0.0);
        if let Some(fx) = self.foxglove.lock().unwrap_or_else(|p| p.into_inner()).as_mut() {
            fx.event(rec, now);
        }
        let Some(entry) = timeline_entry(rec, rec.t.unwrap_or(now), rec.t.is_none()) else { return };
        g.timeline.push_back(entry.clone());
        while g.timeline.len() > MAX_TIMELINE {
            g.timeline.pop_front();
        }
        if matches!(rec.event, Event::WorldEnd { .. }) {
            g.status.ended = true;
            self.push_status(&mut g);
        }
        self.push(&mut g, "event", &entry);
    }

    /// Everything a page opens with; its `seq` is the id of the last message it includes.
    pub fn snapshot(&self) -> Value {
        let g = self.lock();
        self.snapshot_of(&g)
    }

    fn snapshot_of(&self, g: &Inner) -> Value {
        json!({
            "mode": "live",
            "scene": g.scene,
            "status": self.status_json(g),
            "frames": g.history.iter().map(|p| &p.json).collect::<Vec<_>>(),
            "latest": g.latest,
            "events": g.timeline,
            "seq": self.id(g.seq),
        })
    }

    /// No more news: every stream says `end` and closes, the observer closes its session.
    pub fn close(&self) {
        let mut g = self.lock();
        g.closed = true;
        self.changed.notify_all();
    }

    pub fn is_closed(&self) -> bool {
        self.lock().closed
    }

    /// Writes the event stream to `out` from the message after `since` (an id this server gave;
    /// anything else, or one too old, starts with a snapshot) until the hub closes or the
    /// client goes away (a write fails).
    pub fn follow(&self, since: Option<&str>, out: &mut dyn Write) -> std::io::Result<()> {
        out.write_all(b"retry: 1000\n\n")?;
        let mut cursor: Option<u64> =
            since.and_then(|s| s.strip_prefix(self.nonce.as_str())?.strip_prefix('-')?.parse().ok());
        loop {
            let mut text = String::new();
            let ended;
            {
                let mut g = self.lock();
                let deadline = Instant::now() + KEEPALIVE;
                while cursor == Some(g.seq) && !g.closed {
                    let left = deadline.saturating_duration_since(Instant::now());
                    if left.is_zero() {
                        break;
                    }
                    g = self.changed.wait_timeout(g, left).unwrap_or_else(|p| p.into_inner()).0;
                }
                ended = g.closed;
                let oldest = g.recent.front().map_or(g.seq + 1, |(s, _)| *s);
                match cursor {
                    Some(c) if c > g.seq || c + 1 < oldest => cursor = None,
                    _ => {}
                }
                match cursor {
                    None => {
                        let snap = self.snapshot_of(&g);
                        text = format!("id: {}\nevent: snapshot\ndata: {snap}\n\n", self.id(g.seq));
                    }
                    Some(c) => {
                        for (_, m) in g.recent.iter().filter(|(s, _)| *s > c) {
                            text.push_str(m);
                        }
                    }
                }
                cursor = Some(g.seq);
            }
            if text.is_empty() {
                text.push_str(": keep-alive\n\n");
            }
            if ended {
                text.push_str("event: end\ndata: {}\n\n");
            }
            out.write_all(text.as_bytes())?;
            out.flush()?;
            if ended {
                return Ok(());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;
    use mission::wire::{encode, WireTarget};

    fn hub() -> Arc<Hub> {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../missions/hexagon.toml");
        let m = Mission::load(Path::new(path)).unwrap().with_name("t1").unwrap();
        Hub::new("t1", Some(m), "test".into())
    }

    fn frame(epoch: u64, tick: u64) -> Vec<u8> {
        frame_of("t1", epoch, tick)
    }

    fn frame_of(team: &str, epoch: u64, tick: u64) -> Vec<u8> {
        let goal = WireTarget { centroid: [4.0, 2.0, 0.0], theta: 0.5, axis: [0.0, 0.0, 1.0], scale: 1.5, hold_s: 0.0 };
        let q = (0..6).map(|i| [i as f64, tick as f64, 0.0]).collect();
        let body = Body::Frame(Box::new(mission::wire::Frame {
            epoch,
            tick,
            t: tick as f64 / 100.0,
            target: 0,
            goal,
            live: vec![0, 1, 2, 3, 5],
            stopped: vec![4],
            inside: false,
            q,
            metrics: [1.0, 2.0, 3.0, 4.0],
            headings: Vec::new(),
            min_gap: Some(-0.01 * tick as f64),
            touching: vec![[1, 3]],
        }));
        encode(team, &body)
    }

    /// Follows the hub's stream on a thread until it ends; returns what it wrote.
    fn stream(hub: &Arc<Hub>, since: Option<String>) -> std::thread::JoinHandle<String> {
        let h = hub.clone();
        std::thread::spawn(move || {
            let mut out = Vec::new();
            let _ = h.follow(since.as_deref(), &mut out);
            String::from_utf8(out).unwrap()
        })
    }

    #[test]
    fn frames_reach_the_snapshot_and_the_stream_and_a_resumed_world_rewinds_the_history() {
        let hub = hub();
        for k in [10, 20, 30, 25] {
            hub.frame_bytes(&frame(1, k));
        }
        let s = hub.snapshot();
        // The tick-25 frame came late, after tick 30: not shown.
        assert_eq!(s["latest"]["tick"], 30);
        assert_eq!(s["frames"].as_array().unwrap().len(), 3);
        assert_eq!(s["latest"]["positions"][5], json!([5.0, 30.0, 0.0]));
        assert_eq!(s["latest"]["stopped"], json!([4]));
        assert_eq!(s["latest"]["ghost"].as_array().unwrap().len(), 6);
        // The bodies' measurement passes through: the smallest gap (also in the history, for
        // the plot) and the pairs in contact; holonomic bodies are drawn around the positions.
        assert_eq!(s["latest"]["min_gap"], json!(-0.3));
        assert_eq!(s["frames"][2]["min_gap"], json!(-0.3));
        assert_eq!(s["latest"]["touching"], json!([[1, 3]]));
        assert_eq!(s["latest"]["bodies"], Value::Null);
        let since = s["seq"].as_str().unwrap().to_string();
        let follower = stream(&hub, Some(since));
        // A resumed world (epoch 2) continues from its checkpoint at tick 15.
        hub.frame_bytes(&frame(2, 15));
        // Another team's frame is refused and counted.
        hub.frame_bytes(&frame_of("t2", 2, 16));
        hub.close();
        let text = follower.join().unwrap();
        assert!(!text.contains("event: snapshot"), "{text}");
        assert!(text.contains("event: frame\ndata: {") && text.contains("\"epoch\":2"), "{text}");
        assert!(text.ends_with("event: end\ndata: {}\n\n"), "{text}");
        let s = hub.snapshot();
        let ticks: Vec<u64> = s["frames"].as_array().unwrap().iter().map(|f| f["tick"].as_u64().unwrap()).collect();
        assert_eq!(ticks, vec![10, 15]);
        assert_eq!(s["status"]["refused"], json!({"team": 1}));
    }

    #[test]
    fn a_stream_from_an_unknown_id_starts_with_a_snapshot() {
        let hub = hub();
        hub.frame_bytes(&frame(1, 1));
        // Whether the follower starts before or after the close, an id this server never gave
        // gets the snapshot first (then the end): no need to wait for it to start.
        let follower = stream(&hub, Some("another-server-7".into()));
        hub.close();
        let text = follower.join().unwrap();
        assert!(text.starts_with("retry: 1000\n\nid: "), "{text}");
        assert!(text.contains("event: snapshot\ndata: {"), "{text}");
    }

    #[test]
    fn the_history_is_thinned_not_cut() {
        let hub = hub();
        for k in 1..=(MAX_HISTORY as u64 + 1) {
            hub.frame_bytes(&frame(1, k));
        }
        let s = hub.snapshot();
        let f = s["frames"].as_array().unwrap();
        assert!(f.len() <= MAX_HISTORY && f.len() > MAX_HISTORY / 2, "{}", f.len());
        assert_eq!(f[0]["tick"], 1);
        assert_eq!(f.last().unwrap()["tick"], MAX_HISTORY as u64 + 1);
    }
}
