//! `--foxglove [ADDR]` (issue 34): the running team served live to Foxglove over its WebSocket
//! protocol, by Foxglove's own SDK (the `foxglove` crate's `WebSocketServer`), with the
//! channels, schemas and messages of the MCAP export (`export::foxglove`: one builder for
//! both): the scene (robots, target, bodies), the poses, the errors and the events.
//!
//! Fed by the live view's hub, from the world's frames and event lines as an observer hears
//! them; a message's time is the frame's simulated time, as in the recording.

use std::collections::BTreeSet;
use std::sync::Arc;

use foxglove::{ChannelBuilder, Context, RawChannel, Schema, WebSocketServer, WebSocketServerHandle};
use mission::event::EventRecord;
use mission::law::{Formation, SampleErrors, Vec3};
use mission::wire::{self, Frame};
use mission::Mission;
use sim_world::records::read::MetricsRow;

use crate::export::foxglove::{channels, log_message, Scene};
use crate::export::Sample;
use mission::exit::BadInput;

/// Foxglove's own default port.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// The live server and its channels.
pub struct Foxglove {
    /// Taken to stop it.
    server: Option<WebSocketServerHandle>,
    /// The channels' and the server's context: they hold it weakly, so it is kept here.
    _ctx: Arc<Context>,
    port: u16,
    /// In [`channels`]' order.
    ch: Vec<Arc<RawChannel>>,
    /// Built at the first frame, from the mission the hub has then.
    scene: Option<Scene>,
    events: usize,
}

impl Foxglove {
    /// Serves at `addr` (`HOST:PORT`, given by option `flag`); call inside a tokio runtime. A bad
    /// address, or one already in use, is bad input naming the option.
    pub async fn start(addr: &str, flag: &str) -> anyhow::Result<Foxglove> {
        let (host, port) = addr
            .rsplit_once(':')
            .and_then(|(h, p)| Some((h.to_string(), p.parse::<u16>().ok()?)))
            .filter(|(h, _)| !h.is_empty())
            .ok_or_else(|| BadInput(format!("{flag}: {addr:?} is not HOST:PORT (e.g. {DEFAULT_ADDR})")))?;
        // A context of our own: the SDK's default one is process-wide.
        let ctx = Context::new();
        let mut ch = Vec::new();
        for (topic, name, schema) in channels() {
            let schema = Schema::new(name, "jsonschema", serde_json::to_vec(&schema)?);
            ch.push(ChannelBuilder::new(topic).context(&ctx).message_encoding("json").schema(schema).build_raw()?);
        }
        let server = WebSocketServer::new()
            .name("deformo")
            .bind(host, port)
            .context(&ctx)
            .start()
            .await
            .map_err(|e| BadInput(format!("{flag}: cannot serve Foxglove at {addr}: {e}")))?;
        Ok(Foxglove { port: server.port(), server: Some(server), _ctx: ctx, ch, scene: None, events: 0 })
    }

    /// The port it listens on.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// A world's frame of `mission` (its formation `f`), as the recording's sample messages.
    pub fn frame(&mut self, m: &Mission, f: &Formation, frame: &Frame) {
        let scene = self.scene.get_or_insert_with(|| Scene::new(m, f));
        let q: Vec<Vec3> = frame.q.iter().map(|p| wire::from_wire(*p)).collect();
        let live: Vec<bool> = (0..m.n() as u32).map(|i| frame.live.contains(&i)).collect();
        let goal = frame.goal.spec().target;
        let ghost: Vec<Vec3> = (0..m.n()).map(|i| f.target_position(&goal, i)).collect();
        let touching: BTreeSet<[u32; 2]> = frame.touching.iter().copied().collect();
        let [gamma, e0, e_theta, e_s] = frame.metrics;
        let target = frame.target as usize;
        let errors = SampleErrors { gamma, e0, e_theta, e_s, target, min_gap: frame.min_gap };
        let metrics = MetricsRow { t: frame.t, errors };
        let sample = Sample {
            at: ns(frame.t),
            t: frame.t,
            q: &q,
            headings: &frame.headings,
            live: &live,
            target,
            ghost: &ghost,
            touching: &touching,
            metrics: &metrics,
        };
        for (c, msg) in self.ch.iter().zip(scene.messages(&sample)) {
            c.log(&serde_json::to_vec(&msg).unwrap_or_default());
        }
    }

    /// An event line of the world's, as the recording's `foxglove.Log` (numbered as heard).
    pub fn event(&mut self, rec: &EventRecord, now_t: f64) {
        self.events += 1;
        let msg = log_message(ns(rec.t.unwrap_or(now_t)), self.events, rec);
        self.ch[3].log(&serde_json::to_vec(&msg).unwrap_or_default());
    }
}

fn ns(t: f64) -> u64 {
    (t.max(0.0) * 1e9).round() as u64
}

impl Drop for Foxglove {
    fn drop(&mut self) {
        // Clients are told the server is going, rather than finding the socket dead.
        if let Some(s) = self.server.take() {
            let _ = s.stop();
        }
    }
}
