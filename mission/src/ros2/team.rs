//! The team as ROS 2 messages (issue 34): what RViz2, Foxglove and `ros2 bag` show of a
//! formation. A rosbag2 recording (`mission export --rosbag2`) carries them, CDR-encoded by the
//! same codec as a robot's own messages ([`super::msg`]), with the `ros2msg` schemas and RIHS01
//! hashes of ROS 2 Jazzy. The schemas in `fixtures/msgdefs/` and the hashes here were made by
//! `rosbags` (`tests/peer/make_ros2_fixtures.py`), and `tests/tests/e2e/ros2.rs` checks both.
//!
//! - [`markers`]: a `visualization_msgs/msg/MarkerArray` — the robots (live ones in colour),
//!   the live sub-team's polygon, the target's points and polygon, and where `[safety]` exists
//!   each body to scale with the separation it keeps, red while in contact;
//! - [`pose_array`]: a `geometry_msgs/msg/PoseArray` of points (the target's);
//! - [`diagnostics`]: a `diagnostic_msgs/msg/DiagnosticArray` — one status per robot (live, not
//!   live, no pose) and one for the team with γ, ‖e_0‖, e_θ, e_s (eqs. 10, 21–23);
//! - [`log`]: an `rcl_interfaces/msg/Log`, as `/rosout` carries, for an event.

use serde::Serialize;

use super::msg::{encode, stamp, Header, Pose, Quaternion, Time, Vector3};
use crate::law::{SampleErrors, Vec3};

/// A ROS 2 message type as a recording names it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RosType {
    /// `pkg/msg/Type`.
    pub name: &'static str,
    /// REP 2011's RIHS01 hash (Jazzy).
    pub rihs01: &'static str,
    /// The `ros2msg` schema: the type's `.msg` text, then each dependency's behind a line of
    /// `=` and `MSG: pkg/Type`.
    pub msgdef: &'static str,
}

impl RosType {
    const fn of(name: &'static str, rihs01: &'static str, msgdef: &'static str) -> RosType {
        RosType { name, rihs01, msgdef }
    }

    /// What goes in the hash slot of its keys and tokens for a distro's `h`.
    pub fn hash(&self, h: super::TypeHash) -> &'static str {
        match h {
            super::TypeHash::Rihs01 => self.rihs01,
            super::TypeHash::NotSupported => super::TYPE_HASH_NOT_SUPPORTED,
        }
    }

    /// The DDS type name in rmw_zenoh's keys and tokens: `pkg::msg::dds_::Type_`.
    pub fn dds(&self) -> String {
        let (pkg, ty) = self.name.split_once("/msg/").unwrap_or(("", self.name));
        format!("{pkg}::msg::dds_::{ty}_")
    }
}

pub const ODOMETRY: RosType = RosType::of(
    "nav_msgs/msg/Odometry",
    "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
    include_str!("fixtures/msgdefs/nav_msgs__Odometry.msg"),
);
pub const POSE_STAMPED: RosType = RosType::of(
    "geometry_msgs/msg/PoseStamped",
    "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    include_str!("fixtures/msgdefs/geometry_msgs__PoseStamped.msg"),
);
pub const POSE_ARRAY: RosType = RosType::of(
    "geometry_msgs/msg/PoseArray",
    "RIHS01_af0cc36d190e104d546d168d6b39df04fa4b4ccecf59cb4c9ed328d3d5004aa0",
    include_str!("fixtures/msgdefs/geometry_msgs__PoseArray.msg"),
);
pub const MARKER_ARRAY: RosType = RosType::of(
    "visualization_msgs/msg/MarkerArray",
    "RIHS01_86cb8800b6fb05b5eff1abd7a56f62a5641d3ae9a1c29e78e67e704f1d067dcf",
    include_str!("fixtures/msgdefs/visualization_msgs__MarkerArray.msg"),
);
pub const DIAGNOSTIC_ARRAY: RosType = RosType::of(
    "diagnostic_msgs/msg/DiagnosticArray",
    "RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e",
    include_str!("fixtures/msgdefs/diagnostic_msgs__DiagnosticArray.msg"),
);
pub const LOG: RosType = RosType::of(
    "rcl_interfaces/msg/Log",
    "RIHS01_e28ce254ca8abc06abf92773b74602cdbf116ed34fbaf294fb9f81da9f318eac",
    include_str!("fixtures/msgdefs/rcl_interfaces__Log.msg"),
);

/// Every type a recording may carry.
pub const ALL: [RosType; 6] = [ODOMETRY, POSE_STAMPED, POSE_ARRAY, MARKER_ARRAY, DIAGNOSTIC_ARRAY, LOG];

/// The frame every team message is given in: the mission's own, shared by all robots.
pub const TEAM_FRAME: &str = "world";

/// The ROS namespace of a team's own topics, `/<team>`: the team's name with every character
/// a ROS name does not allow made `_` (a name may not begin with a digit, or hold `__`).
pub fn team_namespace(team: &str) -> String {
    let mut s: String = team.chars().map(|c| if c.is_ascii_alphanumeric() { c } else { '_' }).collect();
    while s.contains("__") {
        s = s.replace("__", "_");
    }
    let s = s.trim_matches('_');
    if s.is_empty() || s.starts_with(|c: char| c.is_ascii_digit()) {
        format!("/team_{s}").trim_end_matches('_').to_string()
    } else {
        format!("/{s}")
    }
}

// The `.msg` definitions, field for field (Jazzy).
#[derive(Serialize, Clone, Copy, Debug, Default)]
struct ColorRgba {
    r: f32,
    g: f32,
    b: f32,
    a: f32,
}
#[derive(Serialize, Clone, Debug, Default)]
struct CompressedImage {
    header: Header,
    format: String,
    data: Vec<u8>,
}
#[derive(Serialize, Clone, Copy, Debug, Default)]
struct UvCoordinate {
    u: f32,
    v: f32,
}
#[derive(Serialize, Clone, Debug, Default)]
struct MeshFile {
    filename: String,
    data: Vec<u8>,
}
#[derive(Serialize, Clone, Debug, Default)]
struct Marker {
    header: Header,
    ns: String,
    id: i32,
    r#type: i32,
    action: i32,
    pose: Pose,
    scale: Vector3,
    color: ColorRgba,
    /// builtin_interfaces/Duration: (sec, nanosec); zero is forever.
    lifetime: Time,
    frame_locked: bool,
    points: Vec<Vector3>,
    colors: Vec<ColorRgba>,
    texture_resource: String,
    texture: CompressedImage,
    uv_coordinates: Vec<UvCoordinate>,
    text: String,
    mesh_resource: String,
    mesh_file: MeshFile,
    mesh_use_embedded_materials: bool,
}
#[derive(Serialize, Clone, Debug, Default)]
struct MarkerArray {
    markers: Vec<Marker>,
}
#[derive(Serialize, Clone, Debug, Default)]
struct PoseArray {
    header: Header,
    poses: Vec<Pose>,
}
#[derive(Serialize, Clone, Debug, Default)]
struct KeyValue {
    key: String,
    value: String,
}
#[derive(Serialize, Clone, Debug, Default)]
struct DiagnosticStatus {
    level: u8,
    name: String,
    message: String,
    hardware_id: String,
    values: Vec<KeyValue>,
}
#[derive(Serialize, Clone, Debug, Default)]
struct DiagnosticArray {
    header: Header,
    status: Vec<DiagnosticStatus>,
}
#[derive(Serialize, Clone, Debug, Default)]
struct Log {
    stamp: Time,
    level: u8,
    name: String,
    msg: String,
    file: String,
    function: String,
    line: u32,
}

// visualization_msgs/Marker's types.
const CYLINDER: i32 = 3;
const SPHERE: i32 = 2;
const LINE_STRIP: i32 = 4;
const SPHERE_LIST: i32 = 7;
const TEXT_VIEW_FACING: i32 = 9;

/// diagnostic_msgs/DiagnosticStatus's levels.
const OK: u8 = 0;
const WARN: u8 = 1;
const STALE: u8 = 3;

/// rcl_interfaces/Log's levels.
pub const LOG_INFO: u8 = 20;
pub const LOG_WARN: u8 = 30;

fn point(p: &Vec3) -> Vector3 {
    Vector3 { x: p.x, y: p.y, z: p.z }
}

fn at(p: &Vec3) -> Pose {
    Pose { position: point(p), orientation: Quaternion { w: 1.0, ..Quaternion::default() } }
}

fn rgba([r, g, b]: [f64; 3], a: f64) -> ColorRgba {
    ColorRgba { r: r as f32, g: g as f32, b: b as f32, a: a as f32 }
}

/// The robots' colours, one per id (cycled), told apart at a glance: the same in the Foxglove
/// recording and in these messages.
pub const PALETTE: [[f64; 3]; 8] = [
    [0.12, 0.47, 0.71],
    [1.0, 0.5, 0.05],
    [0.17, 0.63, 0.17],
    [0.84, 0.15, 0.16],
    [0.58, 0.4, 0.74],
    [0.55, 0.34, 0.29],
    [0.89, 0.47, 0.76],
    [0.09, 0.75, 0.81],
];

/// Robot `i`'s colour.
pub fn colour(i: usize) -> [f64; 3] {
    PALETTE[i % PALETTE.len()]
}
const GREY: [f64; 3] = [0.6, 0.6, 0.6];
const RED: [f64; 3] = [1.0, 0.0, 0.0];

/// The bodies of a team with `[safety]`: centres (a unicycle's axle), radius, the clearance
/// kept beyond contact, the vertical scale of 3D bodies, and which robots touch another.
#[derive(Clone, Copy, Debug)]
pub struct Bodies<'a> {
    pub centres: &'a [Vec3],
    pub radius_m: f64,
    pub margin_m: f64,
    pub z_scale: f64,
    pub touching: &'a [bool],
    pub three_d: bool,
}

/// What the markers show at one instant.
#[derive(Clone, Copy, Debug)]
pub struct Scene<'a> {
    /// The controlled points; a robot with no pose (NaN) is drawn nowhere.
    pub q: &'a [Vec3],
    pub live: &'a [bool],
    /// The active target's positions.
    pub target: &'a [Vec3],
    pub bodies: Option<Bodies<'a>>,
}

fn marker(header: &Header, ns: &str, id: i32, r#type: i32) -> Marker {
    Marker {
        header: header.clone(),
        ns: ns.into(),
        id,
        r#type,
        pose: at(&Vec3::zeros()),
        scale: Vector3 { x: 1.0, y: 1.0, z: 1.0 },
        ..Marker::default()
    }
}

/// The team at one instant, stamped `unix_ns`, as a MarkerArray. Every marker keeps its
/// (namespace, id) from message to message, so each one replaces its predecessor in RViz2.
pub fn markers(unix_ns: i64, scene: &Scene) -> Vec<u8> {
    let header = Header { stamp: stamp(unix_ns), frame_id: TEAM_FRAME.into() };
    let n = scene.q.len();
    let known = |i: usize| scene.q[i].iter().all(|v| v.is_finite());
    let size = scene.bodies.map(|b| 0.6 * b.radius_m).unwrap_or(0.06);
    let mut out = Vec::new();
    let mut robots = marker(&header, "robots", 0, SPHERE_LIST);
    robots.scale = Vector3 { x: size, y: size, z: size };
    robots.color = rgba(GREY, 1.0);
    for i in (0..n).filter(|&i| known(i)) {
        robots.points.push(point(&scene.q[i]));
        robots.colors.push(rgba(if scene.live[i] { colour(i) } else { GREY }, 1.0));
    }
    out.push(robots);
    let polygon = |ns: &str, pts: Vec<Vec3>, color: ColorRgba| {
        let mut m = marker(&header, ns, 0, LINE_STRIP);
        m.scale.x = 0.01;
        m.color = color;
        m.points = pts.iter().chain(pts.first()).map(point).collect();
        m
    };
    let live_q: Vec<Vec3> = (0..n).filter(|&i| known(i) && scene.live[i]).map(|i| scene.q[i]).collect();
    out.push(polygon("team", live_q, rgba([0.2, 0.2, 0.2], 0.8)));
    let mut target = marker(&header, "target", 0, SPHERE_LIST);
    target.scale = Vector3 { x: size, y: size, z: size };
    target.color = rgba(GREY, 0.35);
    target.points = scene.target.iter().map(point).collect();
    out.push(target);
    out.push(polygon("target_polygon", scene.target.to_vec(), rgba(GREY, 0.5)));
    for i in 0..n {
        let mut label = marker(&header, "labels", i as i32, TEXT_VIEW_FACING);
        label.scale.z = 0.08;
        label.color = rgba([0.1, 0.1, 0.1], 1.0);
        label.text = i.to_string();
        // A robot with no pose keeps its label's id, deleted (action 2), so none lingers.
        if known(i) {
            label.pose = at(&(scene.q[i] + Vec3::new(0.0, 0.0, 0.1)));
        } else {
            label.action = 2;
        }
        out.push(label);
    }
    if let Some(b) = scene.bodies {
        for (i, c) in b.centres.iter().enumerate() {
            let shown = known(i) && c.iter().all(|v| v.is_finite());
            for (ns, r, a) in [("bodies", b.radius_m, 0.8), ("separation", b.radius_m + 0.5 * b.margin_m, 0.15)] {
                let mut m = marker(&header, ns, i as i32, if b.three_d { SPHERE } else { CYLINDER });
                if !shown {
                    m.action = 2;
                    out.push(m);
                    continue;
                }
                m.pose = at(c);
                let h = if b.three_d { 2.0 * r * b.z_scale } else { 0.02 };
                m.scale = Vector3 { x: 2.0 * r, y: 2.0 * r, z: h };
                let touching = b.touching.get(i).copied().unwrap_or(false);
                m.color = rgba(if touching { RED } else { colour(i) }, a);
                out.push(m);
            }
        }
    }
    encode(&MarkerArray { markers: out })
}

/// The team's three topics at one instant, encoded ([`TeamLook::messages`]).
#[derive(Clone, Debug, PartialEq)]
pub struct TeamMessages {
    pub markers: Vec<u8>,
    pub target: Vec<u8>,
    pub status: Vec<u8>,
}

/// What the team's topics say at one instant.
#[derive(Clone, Copy, Debug)]
pub struct TeamInstant<'a> {
    /// The controlled points (NaN: a robot with no pose).
    pub q: &'a [Vec3],
    /// Unicycles' headings (empty for holonomic robots).
    pub headings: &'a [f64],
    pub live: &'a [bool],
    /// The active target's positions.
    pub target: &'a [Vec3],
    /// The pairs in contact.
    pub touching: &'a [[u32; 2]],
    pub errors: SampleErrors,
}

/// How one mission's team is shown on its topics: the one builder of [`TeamMessages`], for the
/// rosbag2 export and the world's live topics alike.
#[derive(Clone, Debug)]
pub struct TeamLook {
    /// The team's ROS namespace ([`team_namespace`]).
    pub ns: String,
    unicycle: Option<crate::unicycle::Unicycle>,
    safety: Option<crate::safety::Safety>,
    three_d: bool,
    centres: Vec<Vec3>,
    touching: Vec<bool>,
    states: Vec<RobotState>,
}

impl TeamLook {
    pub fn new(m: &crate::Mission) -> TeamLook {
        let n = m.n();
        TeamLook {
            ns: team_namespace(&m.name),
            unicycle: m.world.unicycle,
            safety: m.safety,
            three_d: m.dim == crate::law::Dim::D3,
            centres: Vec::with_capacity(n),
            touching: vec![false; n],
            states: vec![RobotState::Live; n],
        }
    }

    /// The team's topics' names: markers, target, status.
    pub fn topics(&self) -> [(String, RosType); 3] {
        let ns = &self.ns;
        [
            (format!("{ns}/markers"), MARKER_ARRAY),
            (format!("{ns}/target"), POSE_ARRAY),
            (format!("{ns}/status"), DIAGNOSTIC_ARRAY),
        ]
    }

    /// The three messages of `s`, stamped `unix_ns`.
    pub fn messages(&mut self, unix_ns: i64, s: &TeamInstant) -> TeamMessages {
        crate::safety::centres(self.unicycle.as_ref(), s.q, s.headings, &mut self.centres);
        let n = s.q.len();
        self.touching.resize(n, false);
        self.states.resize(n, RobotState::Live);
        for i in 0..n {
            let live = s.live.get(i).copied().unwrap_or(false);
            self.states[i] = match (s.q[i].iter().all(|v| v.is_finite()), live) {
                (false, _) => RobotState::NoPose,
                (true, true) => RobotState::Live,
                (true, false) => RobotState::NotLive,
            };
            self.touching[i] = s.touching.iter().any(|p| p.contains(&(i as u32)));
        }
        let bodies = self.safety.map(|b| Bodies {
            centres: &self.centres,
            radius_m: b.radius_m,
            margin_m: b.margin_m,
            z_scale: b.z_scale,
            touching: &self.touching,
            three_d: self.three_d,
        });
        let scene = Scene { q: s.q, live: s.live, target: s.target, bodies };
        TeamMessages {
            markers: markers(unix_ns, &scene),
            target: pose_array(unix_ns, s.target),
            status: diagnostics(unix_ns, &self.ns, &self.states, &s.errors),
        }
    }
}

/// `points` as a PoseArray (identity orientations: the formation's points are points).
pub fn pose_array(unix_ns: i64, points: &[Vec3]) -> Vec<u8> {
    let header = Header { stamp: stamp(unix_ns), frame_id: TEAM_FRAME.into() };
    encode(&PoseArray { header, poses: points.iter().map(at).collect() })
}

/// One robot's state for [`diagnostics`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RobotState {
    Live,
    NotLive,
    NoPose,
}

/// The team's status as a DiagnosticArray: `<ns>/robot<i>` per robot (OK live, WARN not live,
/// STALE with no pose), then `<ns>/team` with the errors as key-value pairs.
pub fn diagnostics(unix_ns: i64, ns: &str, robots: &[RobotState], e: &SampleErrors) -> Vec<u8> {
    let header = Header { stamp: stamp(unix_ns), frame_id: TEAM_FRAME.into() };
    let mut status: Vec<DiagnosticStatus> = robots
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let (level, message) = match s {
                RobotState::Live => (OK, "live"),
                RobotState::NotLive => (WARN, "not live"),
                RobotState::NoPose => (STALE, "no pose"),
            };
            DiagnosticStatus {
                level,
                name: format!("{ns}/robot{i}"),
                message: message.into(),
                hardware_id: format!("robot{i}"),
                values: vec![],
            }
        })
        .collect();
    let kv = |key: &str, value: String| KeyValue { key: key.into(), value };
    let mut values = vec![
        kv("gamma", format!("{:e}", e.gamma)),
        kv("e0", format!("{:e}", e.e0)),
        kv("e_theta", format!("{:e}", e.e_theta)),
        kv("e_s", format!("{:e}", e.e_s)),
        kv("target", e.target.to_string()),
        kv("live", robots.iter().filter(|s| **s == RobotState::Live).count().to_string()),
    ];
    if let Some(g) = e.min_gap {
        values.push(kv("min_gap", format!("{g:e}")));
    }
    let all_live = robots.iter().all(|s| *s == RobotState::Live);
    status.push(DiagnosticStatus {
        level: if all_live { OK } else { WARN },
        name: format!("{ns}/team"),
        message: format!("target {}, gamma {:.3e}", e.target, e.gamma),
        hardware_id: String::new(),
        values,
    });
    encode(&DiagnosticArray { header, status })
}

/// A line for the Log panel, as `/rosout` carries it, from node `name`.
pub fn log(unix_ns: i64, level: u8, name: &str, msg: &str) -> Vec<u8> {
    encode(&Log { stamp: stamp(unix_ns), level, name: name.into(), msg: msg.into(), ..Log::default() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn team_names_become_ros_namespaces() {
        assert_eq!(team_namespace("hexagon"), "/hexagon");
        assert_eq!(team_namespace("t-ros2-real-6454-23"), "/t_ros2_real_6454_23");
        assert_eq!(team_namespace("3d--team"), "/team_3d_team");
        assert_eq!(team_namespace("--"), "/team");
        for name in ["hexagon", "t-ros2-real-6454-23", "3d--team", "--", "a__b", "é"] {
            assert_eq!(super::super::check_name(&team_namespace(name), true), Ok(()), "{name}");
        }
    }

    /// The schemas open with the type's own fields, and name no type twice.
    #[test]
    fn the_schemas_are_the_types_own() {
        for t in ALL {
            let own = t.msgdef.split("\n=====").next().unwrap();
            assert!(!own.contains("MSG:"), "{}", t.name);
            let deps: Vec<&str> = t.msgdef.lines().filter(|l| l.starts_with("MSG: ")).collect();
            let unique: std::collections::BTreeSet<&str> = deps.iter().copied().collect();
            assert_eq!(deps.len(), unique.len(), "{}", t.name);
        }
        assert!(MARKER_ARRAY.msgdef.starts_with("visualization_msgs/Marker[] markers\n"));
    }
}
