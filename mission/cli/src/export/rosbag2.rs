//! `mission export DIR --rosbag2 OUT`: a run's records as a rosbag2 (issue 34), the directory
//! `ros2 bag info OUT` and `ros2 bag play OUT` open: `metadata.yaml` (rosbag2's version 9) and
//! one MCAP file, `<OUT's name>_0.mcap`, in the `ros2` profile, with `ros2msg` schemas and CDR
//! messages (`mission::ros2::team`, the same codec the robots' topics use; schemas and hashes
//! are ROS 2 Jazzy's, made by `rosbags`).
//!
//! Topics (a robot with no pose, NaN, has no message on its own):
//! - each robot's pose: for a ROS 2 mission its own pose topic and type (`/robot3/odom`,
//!   `nav_msgs/msg/Odometry`), as its driver publishes it — a unicycle's frame at its axle,
//!   `lookahead_m` behind the controlled point, with its heading —; otherwise
//!   `/<team>/robot<i>/pose`, a `geometry_msgs/msg/PoseStamped`; one message per sample;
//! - at most [`TEAM_HZ`] a second, at the first sample of each period: `/<team>/markers`, `/<team>/target` (the active target's points), `/<team>/status` (a
//!   `DiagnosticArray`: who is live, γ, ‖e_0‖, e_θ, e_s, the smallest gap);
//! - `/<team>/events`: one `rcl_interfaces/msg/Log` per line of `events.jsonl`.
//!
//! `<team>` is the mission's name as a ROS namespace (`team_namespace`). Times: a live run's
//! records carry the Unix time of simulated time 0 (`events.jsonl`), and the bag is on that
//! clock, so it lines up with a `ros2 bag record` of the same run; the ideal simulator's start
//! at the epoch. The commands the robots were sent are not in the records, so not in the bag.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use anyhow::Context;
use mission::event::{Event, EventRecord};
use mission::ros2::team::{self, RosType, TeamInstant, TeamLook};
use mission::ros2::{PoseType, RobotPose, BASE_FRAME};
use mission::Mission;

use super::{atomically, bad, records_error, Records, Sample, Sink, Written};

/// Writes the rosbag2 of the records in `dir` to the directory `out`, which must not exist or
/// be an earlier rosbag2 (it is replaced whole, once the new one is complete).
pub fn write_rosbag2(dir: &Path, out: &Path) -> anyhow::Result<Written> {
    if out.exists() && !(out.is_dir() && out.join("metadata.yaml").is_file()) {
        return Err(bad(format!(
            "{} exists and is not a rosbag2 directory (no metadata.yaml): give a new path",
            out.display()
        )));
    }
    let name = out
        .file_name()
        .and_then(|n| n.to_str())
        .filter(|n| !n.is_empty())
        .ok_or_else(|| bad(format!("{}: a rosbag2 needs a directory name", out.display())))?
        .to_string();
    let records = Records::open(dir).map_err(records_error)?;
    atomically(out, true, |tmp| {
        std::fs::create_dir(tmp).map_err(|e| bad(format!("cannot create {}: {e}", out.display())))?;
        let file_name = format!("{name}_0.mcap");
        let file = File::create(tmp.join(&file_name)).context("creating the MCAP file")?;
        let mut bag = Bag::new(BufWriter::new(file), &records.mission, records.unix_origin_ns.unwrap_or(0))?;
        let written = records.stream(&mut bag)?;
        let meta = bag.finish(&file_name)?;
        let mut f = File::create(tmp.join("metadata.yaml")).context("creating metadata.yaml")?;
        f.write_all(meta.as_bytes()).context("writing metadata.yaml")?;
        f.sync_all().context("syncing metadata.yaml")?;
        Ok(written)
    })
}

/// The rate of the team's topics: a MarkerArray is a few kB a sample, and RViz2 and Foxglove
/// draw at their own rate anyway.
pub const TEAM_HZ: u64 = 10;

struct Topic {
    name: String,
    ty: RosType,
    channel: u16,
    count: u64,
}

/// The bag being written.
struct Bag {
    w: mcap::Writer<BufWriter<File>>,
    topics: Vec<Topic>,
    /// Topic index of each robot's pose, then the team's four.
    poses: Vec<usize>,
    markers: usize,
    target: usize,
    status: usize,
    events: usize,
    pose_type: PoseType,
    look: TeamLook,
    origin_ns: i64,
    first: Option<i64>,
    last: i64,
    /// When the team's topics were last written (ns of simulated time).
    team_at: Option<u64>,
    touching: Vec<[u32; 2]>,
    unicycle: Option<mission::unicycle::Unicycle>,
    /// The bodies' centres of the sample (a unicycle's axle: its pose's origin).
    centres: Vec<mission::Vec3>,
}

impl Bag {
    fn new(out: BufWriter<File>, mission: &Mission, origin_ns: i64) -> anyhow::Result<Bag> {
        let options = mcap::WriteOptions::new()
            .profile("ros2")
            .compression(None)
            .library(concat!("deformo mission-cli ", env!("CARGO_PKG_VERSION")));
        let mut w = options.create(out).context("starting the MCAP file")?;
        let mut schemas = BTreeMap::new();
        let mut topics: Vec<Topic> = Vec::new();
        let mut topic = |w: &mut mcap::Writer<BufWriter<File>>, name: String, ty: RosType| -> anyhow::Result<usize> {
            let schema = match schemas.get(ty.name) {
                Some(id) => *id,
                None => {
                    let id = w.add_schema(ty.name, "ros2msg", ty.msgdef.as_bytes())?;
                    schemas.insert(ty.name, id);
                    id
                }
            };
            let meta = BTreeMap::from([
                ("offered_qos_profiles".to_string(), String::new()),
                ("topic_type_hash".to_string(), ty.rihs01.to_string()),
            ]);
            let channel = w.add_channel(schema, &name, "cdr", &meta)?;
            topics.push(Topic { name, ty, channel, count: 0 });
            Ok(topics.len() - 1)
        };
        let look = TeamLook::new(mission);
        let ns = look.ns.clone();
        let pose_type = mission.robots.as_ref().map_or(PoseType::PoseStamped, |r| r.pose_type);
        let mut poses = Vec::new();
        for i in 0..mission.n() as u32 {
            let name = match &mission.robots {
                Some(r) => r.pose_topic_of(i),
                None => format!("{ns}/robot{i}/pose"),
            };
            poses.push(topic(&mut w, name, *pose_type.ros_type())?);
        }
        let [markers, target, status] = look.topics().map(|(name, ty)| topic(&mut w, name, ty));
        let (markers, target, status) = (markers?, target?, status?);
        let events = topic(&mut w, format!("{ns}/events"), team::LOG)?;
        Ok(Bag {
            w,
            topics,
            poses,
            markers,
            target,
            status,
            events,
            pose_type,
            look,
            origin_ns,
            first: None,
            last: 0,
            team_at: None,
            touching: Vec::new(),
            unicycle: mission.world.unicycle,
            centres: Vec::new(),
        })
    }

    fn put(&mut self, topic: usize, at: u64, bytes: &[u8]) -> anyhow::Result<i64> {
        let unix = self.origin_ns.saturating_add(at as i64);
        let t = &mut self.topics[topic];
        t.count += 1;
        let header = mcap::records::MessageHeader {
            channel_id: t.channel,
            sequence: t.count as u32,
            log_time: unix as u64,
            publish_time: unix as u64,
        };
        self.w.write_to_known_channel(&header, bytes).context("writing a message")?;
        self.first = Some(self.first.map_or(unix, |f| f.min(unix)));
        self.last = self.last.max(unix);
        Ok(unix)
    }

    /// Closes the MCAP file and gives `metadata.yaml`'s text.
    fn finish(mut self, file_name: &str) -> anyhow::Result<String> {
        self.w.finish().context("finishing the MCAP file")?;
        let file = self.w.into_inner().into_inner().map_err(|e| e.into_error()).context("flushing the MCAP file")?;
        file.sync_all().context("syncing the MCAP file")?;
        let start = self.first.unwrap_or(0);
        let duration = self.last - start;
        let total: u64 = self.topics.iter().map(|t| t.count).sum();
        // JSON strings are YAML's double-quoted scalars.
        let q = |s: &str| serde_json::to_string(s).expect("a string");
        let mut y = String::new();
        y += "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n";
        y += &format!("  duration:\n    nanoseconds: {duration}\n");
        y += &format!("  starting_time:\n    nanoseconds_since_epoch: {start}\n");
        y += &format!("  message_count: {total}\n  topics_with_message_count:\n");
        for t in &self.topics {
            y += &format!(
                "    - topic_metadata:\n        name: {}\n        type: {}\n        serialization_format: cdr\n        \
                 offered_qos_profiles: []\n        type_description_hash: {}\n      message_count: {}\n",
                q(&t.name),
                q(t.ty.name),
                q(t.ty.rihs01),
                t.count
            );
        }
        y += "  compression_format: \"\"\n  compression_mode: \"\"\n";
        y += &format!("  relative_file_paths:\n    - {}\n", q(file_name));
        y += &format!(
            "  files:\n    - path: {}\n      starting_time:\n        nanoseconds_since_epoch: {start}\n      \
             duration:\n        nanoseconds: {duration}\n      message_count: {total}\n",
            q(file_name)
        );
        y += "  custom_data: {}\n  ros_distro: jazzy\n";
        Ok(y)
    }
}

impl Sink for Bag {
    fn event(&mut self, at: u64, _line: usize, e: &EventRecord) -> anyhow::Result<()> {
        let level = match e.event {
            Event::WatchdogStop { .. } | Event::Fault { .. } | Event::Contact { .. } => team::LOG_WARN,
            _ => team::LOG_INFO,
        };
        let source = serde_json::to_value(e.source).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_default();
        let line = e.to_line();
        let unix = self.origin_ns.saturating_add(at as i64);
        let bytes = team::log(unix, level, &format!("deformo.{source}"), line.trim_end());
        self.put(self.events, at, &bytes).map(drop)
    }

    fn sample(&mut self, s: &Sample) -> anyhow::Result<()> {
        let unix = self.origin_ns.saturating_add(s.at as i64);
        mission::safety::centres(self.unicycle.as_ref(), s.q, s.headings, &mut self.centres);
        for i in 0..s.q.len() {
            if !s.q[i].iter().all(|v| v.is_finite()) {
                continue;
            }
            let pose = RobotPose {
                position: self.centres[i],
                yaw: s.headings.get(i).copied().unwrap_or(0.0),
                stamp_ns: unix,
                linear: 0.0,
                angular: 0.0,
            };
            let bytes = self.pose_type.encode(&pose, unix, team::TEAM_FRAME, BASE_FRAME);
            self.put(self.poses[i], s.at, &bytes)?;
        }
        // The team's topics only at their rate: encoded only then.
        let period = 1_000_000_000 / TEAM_HZ;
        if self.team_at.is_some_and(|last| s.at / period == last / period) {
            return Ok(());
        }
        self.team_at = Some(s.at);
        self.touching.clear();
        self.touching.extend(s.touching.iter().copied());
        let instant = TeamInstant {
            q: s.q,
            headings: s.headings,
            live: s.live,
            target: s.ghost,
            touching: &self.touching,
            errors: s.metrics.errors,
        };
        let msgs = self.look.messages(unix, &instant);
        self.put(self.markers, s.at, &msgs.markers)?;
        self.put(self.target, s.at, &msgs.target)?;
        self.put(self.status, s.at, &msgs.status).map(drop)
    }
}
