//! `mission export DIR --mcap FILE`: a run's records as one MCAP recording that Foxglove opens
//! as it is — the team and its target in the 3D panel, the errors in the Plot panel, the events
//! in the Log panel.
//!
//! Every message is JSON with a `jsonschema` schema named after a Foxglove schema
//! (`foxglove.SceneUpdate`, `foxglove.PosesInFrame`, `foxglove.Log`): Foxglove picks its panels
//! by that name. The schemas are written here, field for field as Foxglove documents those
//! messages, for the fields this exporter fills. A message's time is the sample's simulated time
//! t in nanoseconds (log time = publish time), so a recording plays at the pace of the
//! simulation, whatever wall time the run took.
//!
//! Channels, one message per sample on the first three:
//! - [`ROBOTS`]: one entity `team` in frame `world`: spheres — the N robots in id order (live
//!   ones in their colour, the others grey), then the N ghost spheres of the active target —,
//!   lines — the team's polygon in id order, closed, then the target's —, and one text label per
//!   robot with its id; robots with bodies (`[safety]`, issue 31) add each body to scale around
//!   its centre (a unicycle's axle), red while it touches another (`events.jsonl`'s `contact` /
//!   `parted`): discs as cylinders in 2D, spheres (ellipsoids) after the ghosts in 3D; the
//!   metadata's `contact` names the pairs in contact; a recorder's robot that never published a
//!   pose (NaN in `trajectory.csv`, issue 33) has no sphere, label or body and is not on the
//!   polygon;
//! - [`POSES`]: the N positions (those with a pose);
//! - [`METRICS`]: `t`, `gamma`, `e0`, `etheta`, `es`, `target`, `live` (how many robots are
//!   live), and `min_gap` (`metrics.csv`'s smallest body-to-body gap) for robots with bodies;
//! - [`EVENTS`]: one `foxglove.Log` per line of `events.jsonl`.

use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use anyhow::Context;
use mission::event::{Event, EventRecord};
use mission::{Formation, Mission, Vec3};
use serde_json::{json, Value};
use sim_world::records::write;

use super::{atomically, bad, records_error, Records, Sample, Sink, Written};

/// The team in 3D: `foxglove.SceneUpdate`.
pub const ROBOTS: &str = "/robots";
/// The robots' positions: `foxglove.PosesInFrame`.
pub const POSES: &str = "/robots/poses";
/// The sample's errors, for plots: [`METRICS_SCHEMA`].
pub const METRICS: &str = "/metrics";
/// The events of `events.jsonl`: `foxglove.Log`.
pub const EVENTS: &str = "/events";
/// The schema name of [`METRICS`]'s messages (ours: Foxglove plots any JSON number).
pub const METRICS_SCHEMA: &str = "deformo.Metrics";

/// The frame every position is given in.
const FRAME: &str = "world";

/// Writes the recording of the records in `dir` to `file` (replaced whole: it is written
/// beside `file` and renamed into place, so a failed export leaves no half recording).
///
/// Errors: a missing or malformed record is a [`BadInput`] naming the file and the line; so
/// is a `file` that cannot be created; a failure to write is any other error.
pub fn write_mcap(dir: &Path, file: &Path) -> anyhow::Result<Written> {
    if file.is_dir() {
        return Err(bad(format!("{} is a directory: --mcap takes the recording's file name", file.display())));
    }
    let records = Records::open(dir).map_err(records_error)?;
    atomically(file, false, |tmp| {
        let out = File::create(tmp).map_err(|e| bad(format!("cannot create {}: {e}", file.display())))?;
        let mut sink = Mcap::new(BufWriter::new(out), &records.mission, &records.formation)?;
        let written = records.stream(&mut sink)?;
        sink.finish()?;
        Ok(written)
    })
}

/// The Foxglove recording being written.
struct Mcap {
    w: mcap::Writer<BufWriter<File>>,
    ch: Channels,
    /// Each channel's messages are numbered from 1.
    seq: BTreeMap<u16, u32>,
    scene: Scene,
}

/// The channels every Foxglove sink has, in [`Scene::messages`]' order then [`EVENTS`]: topic,
/// schema name, JSON schema. The recording and the live server (`--foxglove`) both declare
/// these.
pub fn channels() -> [(&'static str, &'static str, Value); 4] {
    [
        (ROBOTS, "foxglove.SceneUpdate", schema::scene_update()),
        (POSES, "foxglove.PosesInFrame", schema::poses_in_frame()),
        (METRICS, METRICS_SCHEMA, schema::metrics()),
        (EVENTS, "foxglove.Log", schema::log()),
    ]
}

/// A sample as the messages of [`ROBOTS`], [`POSES`] and [`METRICS`]: the one builder of the
/// recording and of the live server.
pub struct Scene {
    look: Look,
    safety: Option<mission::safety::Safety>,
    unicycle: Option<mission::unicycle::Unicycle>,
    centres: Vec<Vec3>,
}

impl Scene {
    pub fn new(mission: &Mission, formation: &Formation) -> Scene {
        Scene {
            look: Look::new(mission, formation),
            safety: mission.safety,
            unicycle: mission.world.unicycle,
            centres: Vec::new(),
        }
    }

    /// The sample's three messages, in [`channels`]' order.
    pub fn messages(&mut self, s: &Sample) -> [Value; 3] {
        let at = s.at;
        let mut scene = self.look.scene(at, s.target, s.q, s.live, s.ghost);
        if let Some(b) = self.safety {
            mission::safety::centres(self.unicycle.as_ref(), s.q, s.headings, &mut self.centres);
            self.look.bodies(&mut scene, &self.centres, b.radius_m, b.z_scale, s.touching);
        }
        let m = s.metrics;
        let mut metrics = json!({
            "t": s.t,
            "gamma": m.gamma,
            "e0": m.e0,
            "etheta": m.e_theta,
            "es": m.e_s,
            "target": s.target,
            "live": s.live.iter().filter(|l| **l).count(),
        });
        if let Some(g) = m.min_gap {
            metrics["min_gap"] = json!(g);
        }
        [scene, poses_message(at, s.q), metrics]
    }
}

impl Mcap {
    fn new(out: BufWriter<File>, mission: &Mission, formation: &Formation) -> anyhow::Result<Mcap> {
        let options = mcap::WriteOptions::new()
            .compression(None)
            .library(concat!("deformo mission-cli ", env!("CARGO_PKG_VERSION")));
        let mut w = options.create(out).context("starting the MCAP file")?;
        let mut ids = Vec::new();
        for (topic, schema, body) in channels() {
            let schema_id = w.add_schema(schema, "jsonschema", &serde_json::to_vec(&body)?)?;
            ids.push(w.add_channel(schema_id, topic, "json", &BTreeMap::new())?);
        }
        let ch = Channels { robots: ids[0], poses: ids[1], metrics: ids[2], events: ids[3] };
        Ok(Mcap { w, ch, seq: BTreeMap::new(), scene: Scene::new(mission, formation) })
    }

    fn emit(&mut self, channel_id: u16, at: u64, msg: &Value) -> anyhow::Result<()> {
        let slot = self.seq.entry(channel_id).or_default();
        *slot = slot.wrapping_add(1);
        let header = mcap::records::MessageHeader { channel_id, sequence: *slot, log_time: at, publish_time: at };
        self.w.write_to_known_channel(&header, &serde_json::to_vec(msg)?).context("writing a message")
    }

    fn finish(mut self) -> anyhow::Result<()> {
        self.w.finish().context("finishing the MCAP file")?;
        let file = self.w.into_inner().into_inner().map_err(|e| e.into_error()).context("flushing the MCAP file")?;
        file.sync_all().context("syncing the MCAP file")
    }
}

impl Sink for Mcap {
    fn event(&mut self, at: u64, line: usize, e: &EventRecord) -> anyhow::Result<()> {
        self.emit(self.ch.events, at, &log_message(at, line, e))
    }

    fn sample(&mut self, s: &Sample) -> anyhow::Result<()> {
        let [scene, poses, metrics] = self.scene.messages(s);
        self.emit(self.ch.robots, s.at, &scene)?;
        self.emit(self.ch.poses, s.at, &poses)?;
        self.emit(self.ch.metrics, s.at, &metrics)
    }
}

struct Channels {
    robots: u16,
    poses: u16,
    metrics: u16,
    events: u16,
}

/// `{sec, nsec}`, Foxglove's time.
fn stamp(ns: u64) -> Value {
    json!({ "sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000 })
}

fn xyz(p: &Vec3) -> Value {
    json!({ "x": p.x, "y": p.y, "z": p.z })
}

/// A pose at `p` with the identity orientation (a robot here is a point).
fn pose(p: &Vec3) -> Value {
    json!({ "position": xyz(p), "orientation": { "x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0 } })
}

/// The robots' poses; a robot with no pose (NaN, issue 33) is left out.
fn poses_message(at: u64, q: &[Vec3]) -> Value {
    let poses: Vec<Value> = q.iter().filter(|p| p.x.is_finite()).map(pose).collect();
    json!({ "timestamp": stamp(at), "frame_id": FRAME, "poses": poses })
}

/// Foxglove's log levels.
const INFO: u8 = 2;
const WARNING: u8 = 3;

/// One line of `events.jsonl` as a `foxglove.Log`: named after who saw it, the kind and its
/// detail as the message, `file`/`line` pointing back at the line. Watchdog stops and faults
/// are warnings, the rest information.
pub fn log_message(at: u64, line: usize, e: &EventRecord) -> Value {
    let level = match e.event {
        Event::WatchdogStop { .. } | Event::Fault { .. } => WARNING,
        _ => INFO,
    };
    let name = serde_json::to_value(e.source).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_default();
    let detail = serde_json::to_value(&e.event).ok().and_then(|v| v.get("detail").cloned()).unwrap_or_default();
    let about = e.id.map(|i| format!("robot {i}: ")).unwrap_or_default();
    json!({
        "timestamp": stamp(at),
        "level": level,
        "name": name,
        "message": format!("{about}{} {detail}", e.event.kind()),
        "file": write::EVENTS,
        "line": line,
    })
}

/// How the team is drawn: sizes from the shape's RMS radius ρ, so a shape of 10 cm and one of
/// 10 m both look like robots and not like dust or boulders.
struct Look {
    /// Sphere diameter.
    size: f64,
}

/// Grey for a robot that is not live (the others in `mission::ros2::team::PALETTE`'s colours).
const GREY: [f64; 3] = [0.5, 0.5, 0.5];
/// The ghost's opacity: seen through, not mistaken for the robots.
const GHOST_ALPHA: f64 = 0.3;

impl Look {
    fn new(mission: &Mission, formation: &Formation) -> Look {
        let scale = mission.targets.first().map_or(1.0, |t| t.target.scale);
        Look { size: 0.2 * formation.rms_radius() * scale }
    }

    fn color(rgb: [f64; 3], a: f64) -> Value {
        json!({ "r": rgb[0], "g": rgb[1], "b": rgb[2], "a": a })
    }

    fn sphere(&self, p: &Vec3, color: Value) -> Value {
        json!({ "pose": pose(p), "size": { "x": self.size, "y": self.size, "z": self.size }, "color": color })
    }

    /// A closed polygon through `points` (Foxglove's LINE_LOOP).
    fn polygon(&self, points: &[Vec3], color: Value) -> Value {
        json!({
            "type": 1,
            "pose": pose(&Vec3::zeros()),
            "thickness": self.size / 8.0,
            "scale_invariant": false,
            "points": points.iter().map(xyz).collect::<Vec<_>>(),
            "color": color,
            "colors": [],
            "indices": [],
        })
    }

    /// Adds the robots' bodies (radius `r`, semi-axis `r·z_scale` in z in 3D) around `centres`
    /// to `scene`, red where a pair in `touching` is in contact, and names those pairs in the
    /// metadata's `contact`.
    fn bodies(&self, scene: &mut Value, centres: &[Vec3], r: f64, z_scale: f64, touching: &BTreeSet<[u32; 2]>) {
        let hit = |i: usize| touching.iter().any(|p| p.contains(&(i as u32)));
        let color =
            |i: usize| if hit(i) { Look::color([1.0, 0.0, 0.0], 0.6) } else { Look::color([0.3, 0.5, 0.9], 0.25) };
        let entity = &mut scene["entities"][0];
        let flat = centres.iter().filter(|c| c.x.is_finite()).all(|c| c.z == 0.0) && z_scale == 1.0;
        for (i, c) in centres.iter().enumerate().filter(|(_, c)| c.x.is_finite()) {
            if flat {
                let disc = json!({
                    "pose": pose(c), "size": { "x": 2.0 * r, "y": 2.0 * r, "z": 0.01 },
                    "bottom_scale": 1.0, "top_scale": 1.0, "color": color(i),
                });
                entity["cylinders"].as_array_mut().expect("an array").push(disc);
            } else {
                let ball = json!({ "pose": pose(c), "size": { "x": 2.0 * r, "y": 2.0 * r, "z": 2.0 * r * z_scale }, "color": color(i) });
                entity["spheres"].as_array_mut().expect("an array").push(ball);
            }
        }
        let pairs: Vec<String> = touching.iter().map(|[a, b]| format!("{a}-{b}")).collect();
        entity["metadata"]
            .as_array_mut()
            .expect("an array")
            .push(json!({ "key": "contact", "value": pairs.join(" ") }));
    }

    /// The sample's scene: one entity, replaced at every sample (same id, no lifetime).
    fn scene(&self, at: u64, target: usize, q: &[Vec3], live: &[bool], ghost: &[Vec3]) -> Value {
        let hue = mission::ros2::team::colour;
        // A robot with no pose (NaN: a recorder's robot that never published, issue 33) is not
        // drawn anywhere.
        let placed = || q.iter().enumerate().filter(|(_, p)| p.x.is_finite());
        let robots = placed().map(|(i, p)| self.sphere(p, Look::color(if live[i] { hue(i) } else { GREY }, 1.0)));
        let ghosts = ghost.iter().enumerate().map(|(i, p)| self.sphere(p, Look::color(hue(i), GHOST_ALPHA)));
        let labels = placed().map(|(i, p)| {
            json!({
                "pose": pose(&(p + Vec3::new(0.0, 0.0, self.size))),
                "billboard": true,
                "font_size": self.size,
                "scale_invariant": false,
                "color": Look::color([1.0, 1.0, 1.0], 1.0),
                "text": i.to_string(),
            })
        });
        let entity = json!({
            "timestamp": stamp(at),
            "frame_id": FRAME,
            "id": "team",
            "lifetime": { "sec": 0, "nsec": 0 },
            "frame_locked": false,
            "metadata": [{ "key": "target", "value": target.to_string() }],
            "arrows": [],
            "cubes": [],
            "spheres": robots.chain(ghosts).collect::<Vec<_>>(),
            "cylinders": [],
            "lines": [
                self.polygon(&placed().map(|(_, p)| *p).collect::<Vec<_>>(), Look::color([0.8, 0.8, 0.8], 1.0)),
                self.polygon(ghost, Look::color([0.8, 0.8, 0.8], GHOST_ALPHA)),
            ],
            "triangles": [],
            "texts": labels.collect::<Vec<_>>(),
            "models": [],
        });
        json!({ "deletions": [], "entities": [entity] })
    }
}

/// The JSON schemas of the channels, as Foxglove documents its messages (the fields filled
/// here; the primitive lists left empty are declared as lists).
mod schema {
    use serde_json::{json, Map, Value};

    fn object(title: &str, description: &str, props: Value) -> Value {
        json!({ "title": title, "description": description, "type": "object", "properties": props })
    }

    fn number(description: &str) -> Value {
        json!({ "type": "number", "description": description })
    }

    fn integer(description: &str) -> Value {
        json!({ "type": "integer", "minimum": 0, "description": description })
    }

    fn string(description: &str) -> Value {
        json!({ "type": "string", "description": description })
    }

    fn boolean(description: &str) -> Value {
        json!({ "type": "boolean", "description": description })
    }

    fn array(items: Value, description: &str) -> Value {
        json!({ "type": "array", "items": items, "description": description })
    }

    /// A Foxglove enumeration: `(name, value)` pairs.
    fn one_of(title: &str, description: &str, values: &[(&str, u8)]) -> Value {
        let cases: Vec<Value> = values.iter().map(|(name, v)| json!({ "title": name, "const": v })).collect();
        json!({ "title": title, "description": description, "oneOf": cases })
    }

    fn time(title: &str, description: &str) -> Value {
        json!({
            "type": "object",
            "title": title,
            "description": description,
            "properties": {
                "sec": { "type": "integer", "minimum": 0 },
                "nsec": { "type": "integer", "minimum": 0, "maximum": 999_999_999 },
            },
        })
    }

    fn components(title: &str, description: &str, names: &[&str]) -> Value {
        let props: Map<String, Value> = names.iter().map(|c| (c.to_string(), number(c))).collect();
        object(title, description, Value::Object(props))
    }

    fn vector3(title: &str, description: &str) -> Value {
        components(title, description, &["x", "y", "z"])
    }

    fn pose(description: &str) -> Value {
        object(
            "foxglove.Pose",
            description,
            json!({
                "position": vector3("foxglove.Vector3", "Point denoting position in 3D space"),
                "orientation": components(
                    "foxglove.Quaternion",
                    "Quaternion denoting orientation in 3D space",
                    &["x", "y", "z", "w"],
                ),
            }),
        )
    }

    fn color(description: &str) -> Value {
        components("foxglove.Color", description, &["r", "g", "b", "a"])
    }

    /// A primitive list this exporter leaves empty.
    fn unused(title: &str) -> Value {
        array(json!({ "title": title, "type": "object" }), "Not used: always empty")
    }

    fn scene_entity() -> Value {
        let sphere = object(
            "foxglove.SpherePrimitive",
            "A sphere: a robot, or a robot's place in the target (the ghost)",
            json!({
                "pose": pose("Centre of the sphere"),
                "size": vector3("foxglove.Vector3", "Diameter along each axis"),
                "color": color("Colour of the sphere"),
            }),
        );
        let cylinder = object(
            "foxglove.CylinderPrimitive",
            "A robot's body (a disc of its radius), red while it touches another",
            json!({
                "pose": pose("Centre of the cylinder"),
                "size": vector3("foxglove.Vector3", "Size of the bounding box"),
                "bottom_scale": number("Bottom radius as a share of the size (1)"),
                "top_scale": number("Top radius as a share of the size (1)"),
                "color": color("Colour of the cylinder"),
            }),
        );
        let line = object(
            "foxglove.LinePrimitive",
            "A polygon: the team's, or the target's",
            json!({
                "type": one_of(
                    "foxglove.LineType",
                    "How the points are connected",
                    &[("LINE_STRIP", 0), ("LINE_LOOP", 1), ("LINE_LIST", 2)],
                ),
                "pose": pose("Origin of the points"),
                "thickness": number("Line thickness"),
                "scale_invariant": boolean("Whether the thickness is in pixels (true) or metres (false)"),
                "points": array(vector3("foxglove.Point3", "A point"), "Points along the line"),
                "color": color("Colour of the line"),
                "colors": array(color("Colour of a point"), "Per-point colours (none: `color`)"),
                "indices": array(json!({ "type": "integer", "minimum": 0 }), "Indices into `points` (none: all in order)"),
            }),
        );
        let text = object(
            "foxglove.TextPrimitive",
            "A robot's id",
            json!({
                "pose": pose("Position of the text"),
                "billboard": boolean("Whether the text always faces the camera"),
                "font_size": number("Font size"),
                "scale_invariant": boolean("Whether the font size is in pixels (true) or metres (false)"),
                "color": color("Colour of the text"),
                "text": string("The text"),
            }),
        );
        let pair = object(
            "foxglove.KeyValuePair",
            "A key with its value",
            json!({ "key": string("Key"), "value": string("Value") }),
        );
        object(
            "foxglove.SceneEntity",
            "The team and its active target at one sample",
            json!({
                "timestamp": time("time", "Simulated time of the sample"),
                "frame_id": string("Frame of reference"),
                "id": string("Identifier: an entity replaces the earlier one with the same id"),
                "lifetime": time("duration", "Zero: visible until replaced"),
                "frame_locked": boolean("Whether the entity follows its frame"),
                "metadata": array(pair, "`target`: the index of the active target; `contact` (bodies): the pairs a-b in contact"),
                "arrows": unused("foxglove.ArrowPrimitive"),
                "cubes": unused("foxglove.CubePrimitive"),
                "spheres": array(
                    sphere,
                    "The N robots in id order, then the N ghost spheres of the target, then (3D, bodies) the N bodies"
                ),
                "cylinders": array(cylinder, "Robots with bodies in 2D: each body's disc, in id order"),
                "lines": array(line, "The team's polygon in id order, then the target's"),
                "triangles": unused("foxglove.TriangleListPrimitive"),
                "texts": array(text, "Each robot's id"),
                "models": unused("foxglove.ModelPrimitive"),
            }),
        )
    }

    pub fn scene_update() -> Value {
        let deletion = object(
            "foxglove.SceneEntityDeletion",
            "Command to remove previously published entities",
            json!({
                "timestamp": time("time", "Only matching entities earlier than this are deleted"),
                "type": one_of("foxglove.SceneEntityDeletionType", "What to delete", &[("MATCHING_ID", 0), ("ALL", 1)]),
                "id": string("The id to delete, for MATCHING_ID"),
            }),
        );
        object(
            "foxglove.SceneUpdate",
            "An update to the entities displayed in a 3D scene",
            json!({
                "deletions": array(deletion, "Scene entities to delete (none)"),
                "entities": array(scene_entity(), "Scene entities to add or replace"),
            }),
        )
    }

    pub fn poses_in_frame() -> Value {
        object(
            "foxglove.PosesInFrame",
            "The robots' positions at one sample",
            json!({
                "timestamp": time("time", "Simulated time of the sample"),
                "frame_id": string("Frame of reference"),
                "poses": array(pose("A robot's position"), "One per robot, in id order"),
            }),
        )
    }

    pub fn log() -> Value {
        object(
            "foxglove.Log",
            "A line of events.jsonl",
            json!({
                "timestamp": time("time", "Simulated time of the event"),
                "level": one_of(
                    "foxglove.LogLevel",
                    "Log level",
                    &[("UNKNOWN", 0), ("DEBUG", 1), ("INFO", 2), ("WARNING", 3), ("ERROR", 4), ("FATAL", 5)],
                ),
                "message": string("The event's kind and its detail (JSON)"),
                "name": string("Who observed it: world, agent or mission-run"),
                "file": string(sim_world::records::write::EVENTS),
                "line": integer("Its line in events.jsonl"),
            }),
        )
    }

    pub fn metrics() -> Value {
        object(
            super::METRICS_SCHEMA,
            "The errors of one sample against the active target (metrics.csv)",
            json!({
                "t": number("Simulated time (s)"),
                "gamma": number("γ, the deformation measure (5)"),
                "e0": number("‖e_0‖, the centroid error (m)"),
                "etheta": number("e_θ, the rotation error (rad)"),
                "es": number("e_s, the scale error"),
                "target": integer("Index of the active target"),
                "live": integer("How many robots are live"),
                "min_gap": number("Robots with bodies: the smallest body-to-body gap of the sample (m; < 0: contact)"),
            }),
        )
    }
}
