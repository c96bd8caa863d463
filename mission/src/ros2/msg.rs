//! The messages a robot speaks, as rmw_zenoh puts them on the wire: XCDR1 little-endian behind
//! the 4-byte encapsulation header `00 01 00 00`, alignment counted from the byte after it
//! (`cdr-encoding`, RustDDS's codec, whose decoder checks every length against the bytes
//! there are before it allocates). The structs mirror the `.msg` definitions field for field;
//! the byte fixtures in `fixtures/` were made by `rosbags`.

use serde::{Deserialize, Serialize};
use serde_big_array::BigArray;

use super::TypeHash;
use crate::law::Vec3;

/// XCDR1, little-endian, no options.
const ENCAPSULATION: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Why a robot's message was refused; [`Ros2Error::reason`] is what it is counted as.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Ros2Error {
    #[error("not little-endian XCDR1 (encapsulation {0:02x?})")]
    Encapsulation(Vec<u8>),
    #[error("does not decode as {ty}: {msg}")]
    Cdr { ty: &'static str, msg: String },
    #[error("{0} is not finite")]
    NotFinite(&'static str),
    #[error("the orientation is not a rotation (quaternion norm {0})")]
    Quaternion(f64),
}

impl Ros2Error {
    pub fn reason(&self) -> &'static str {
        match self {
            Ros2Error::Encapsulation(_) => "ros2-encapsulation",
            Ros2Error::Cdr { .. } => "ros2-cdr",
            Ros2Error::NotFinite(_) => "ros2-not-finite",
            Ros2Error::Quaternion(_) => "ros2-quaternion",
        }
    }
}

// The `.msg` definitions, field for field.
#[derive(Serialize, Deserialize, Clone, Debug, Default, PartialEq)]
pub(super) struct Time {
    pub(super) sec: i32,
    pub(super) nanosec: u32,
}
#[derive(Serialize, Deserialize, Clone, Debug, Default, PartialEq)]
pub(super) struct Header {
    pub(super) stamp: Time,
    pub(super) frame_id: String,
}
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq)]
pub(super) struct Vector3 {
    pub(super) x: f64,
    pub(super) y: f64,
    pub(super) z: f64,
}
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq)]
pub(super) struct Quaternion {
    pub(super) x: f64,
    pub(super) y: f64,
    pub(super) z: f64,
    pub(super) w: f64,
}
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq)]
pub(super) struct Pose {
    pub(super) position: Vector3,
    pub(super) orientation: Quaternion,
}
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq)]
struct Twist {
    linear: Vector3,
    angular: Vector3,
}
#[derive(Serialize, Deserialize, Clone, Debug, Default, PartialEq)]
struct TwistStamped {
    header: Header,
    twist: Twist,
}
#[derive(Serialize, Deserialize, Clone, Debug, Default, PartialEq)]
struct PoseStamped {
    header: Header,
    pose: Pose,
}
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
struct PoseWithCovariance {
    pose: Pose,
    #[serde(with = "BigArray")]
    covariance: [f64; 36],
}
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
struct TwistWithCovariance {
    twist: Twist,
    #[serde(with = "BigArray")]
    covariance: [f64; 36],
}
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
struct Odometry {
    header: Header,
    child_frame_id: String,
    pose: PoseWithCovariance,
    twist: TwistWithCovariance,
}

pub(super) fn encode<T: Serialize>(value: &T) -> Vec<u8> {
    let mut out = ENCAPSULATION.to_vec();
    // Our own structs of numbers and short strings: serialising into memory cannot fail.
    out.extend(cdr_encoding::to_vec::<T, byteorder::LittleEndian>(value).expect("CDR of a plain struct"));
    out
}

fn decode<T: for<'de> Deserialize<'de>>(ty: &'static str, bytes: &[u8]) -> Result<T, Ros2Error> {
    match bytes.get(..4) {
        Some(h) if h[..2] == ENCAPSULATION[..2] => {}
        other => return Err(Ros2Error::Encapsulation(other.unwrap_or(bytes).to_vec())),
    }
    let (v, _) = cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(&bytes[4..])
        .map_err(|e| Ros2Error::Cdr { ty, msg: e.to_string() })?;
    Ok(v)
}

pub(super) fn stamp(unix_ns: i64) -> Time {
    Time { sec: unix_ns.div_euclid(1_000_000_000) as i32, nanosec: unix_ns.rem_euclid(1_000_000_000) as u32 }
}

/// A pose topic's type.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PoseType {
    /// `nav_msgs/msg/Odometry`: what TurtleBots and `diff_drive_controller` publish.
    #[default]
    Odometry,
    /// `geometry_msgs/msg/PoseStamped`: what motion capture (a Vicon or OptiTrack bridge) does.
    PoseStamped,
}

/// A velocity topic's type.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum CmdType {
    /// `geometry_msgs/msg/Twist`: TurtleBot 3, Jazzy's `diff_drive_controller` by default off.
    #[default]
    Twist,
    /// `geometry_msgs/msg/TwistStamped`: `diff_drive_controller` from Jazzy on.
    TwistStamped,
}

impl PoseType {
    pub const ALL: [(PoseType, &'static str); 2] =
        [(PoseType::Odometry, super::team::ODOMETRY.name), (PoseType::PoseStamped, super::team::POSE_STAMPED.name)];

    pub fn name(self) -> &'static str {
        PoseType::ALL.iter().find(|(t, _)| *t == self).map(|(_, n)| *n).unwrap_or("")
    }

    pub fn from_name(s: &str) -> Option<PoseType> {
        PoseType::ALL.iter().find(|(_, n)| *n == s).map(|(t, _)| *t)
    }

    /// The DDS type name in keys and tokens.
    pub fn dds(self) -> &'static str {
        match self {
            PoseType::Odometry => "nav_msgs::msg::dds_::Odometry_",
            PoseType::PoseStamped => "geometry_msgs::msg::dds_::PoseStamped_",
        }
    }

    /// The type hash (REP 2011's RIHS01, over the type description with its dependencies and
    /// default values). Constants, checked by `tests/tests/e2e/ros2.rs` against `rosbags`'
    /// and `zenoh-ros2-sdk`'s own computations from the `.msg` texts.
    pub fn hash(self, h: TypeHash) -> &'static str {
        match (h, self) {
            (TypeHash::NotSupported, _) => super::TYPE_HASH_NOT_SUPPORTED,
            (TypeHash::Rihs01, t) => t.ros_type().rihs01,
        }
    }

    /// Its name, hash and `ros2msg` schema.
    pub fn ros_type(self) -> &'static super::team::RosType {
        match self {
            PoseType::Odometry => &super::team::ODOMETRY,
            PoseType::PoseStamped => &super::team::POSE_STAMPED,
        }
    }

    /// A robot's pose from a sample of this type.
    pub fn decode(self, bytes: &[u8]) -> Result<RobotPose, Ros2Error> {
        let (header, pose) = match self {
            PoseType::Odometry => {
                let o: Odometry = decode(self.name(), bytes)?;
                (o.header, o.pose.pose)
            }
            PoseType::PoseStamped => {
                let p: PoseStamped = decode(self.name(), bytes)?;
                (p.header, p.pose)
            }
        };
        RobotPose::from_msg(&header, &pose)
    }

    /// A goal (issue 34): a `geometry_msgs/msg/PoseStamped`'s pose and the frame it is given
    /// in (`mission::switch::GoalTopic` checks the frame).
    pub fn decode_goal(bytes: &[u8]) -> Result<(RobotPose, String), Ros2Error> {
        let p: PoseStamped = decode(PoseType::PoseStamped.name(), bytes)?;
        Ok((RobotPose::from_msg(&p.header, &p.pose)?, p.header.frame_id))
    }

    /// A sample of this type saying `pose`, stamped `unix_ns`, in frame `frame_id` (Odometry:
    /// of the child frame `child_frame_id`).
    pub fn encode(self, pose: &RobotPose, unix_ns: i64, frame_id: &str, child_frame_id: &str) -> Vec<u8> {
        let (s, c) = (pose.yaw / 2.0).sin_cos();
        let p = pose.position;
        let msg_pose = Pose {
            position: Vector3 { x: p.x, y: p.y, z: p.z },
            orientation: Quaternion { x: 0.0, y: 0.0, z: s, w: c },
        };
        let header = Header { stamp: stamp(unix_ns), frame_id: frame_id.into() };
        match self {
            PoseType::Odometry => encode(&Odometry {
                header,
                child_frame_id: child_frame_id.into(),
                pose: PoseWithCovariance { pose: msg_pose, covariance: [0.0; 36] },
                twist: TwistWithCovariance {
                    twist: Twist {
                        linear: Vector3 { x: pose.linear, ..Vector3::default() },
                        angular: Vector3 { z: pose.angular, ..Vector3::default() },
                    },
                    covariance: [0.0; 36],
                },
            }),
            PoseType::PoseStamped => encode(&PoseStamped { header, pose: msg_pose }),
        }
    }
}

impl CmdType {
    pub const ALL: [(CmdType, &'static str); 2] =
        [(CmdType::Twist, "geometry_msgs/msg/Twist"), (CmdType::TwistStamped, "geometry_msgs/msg/TwistStamped")];

    pub fn name(self) -> &'static str {
        CmdType::ALL.iter().find(|(t, _)| *t == self).map(|(_, n)| *n).unwrap_or("")
    }

    pub fn from_name(s: &str) -> Option<CmdType> {
        CmdType::ALL.iter().find(|(_, n)| *n == s).map(|(t, _)| *t)
    }

    pub fn dds(self) -> &'static str {
        match self {
            CmdType::Twist => "geometry_msgs::msg::dds_::Twist_",
            CmdType::TwistStamped => "geometry_msgs::msg::dds_::TwistStamped_",
        }
    }

    /// As [`PoseType::hash`].
    pub fn hash(self, h: TypeHash) -> &'static str {
        match (h, self) {
            (TypeHash::NotSupported, _) => super::TYPE_HASH_NOT_SUPPORTED,
            (TypeHash::Rihs01, CmdType::Twist) => {
                "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
            }
            (TypeHash::Rihs01, CmdType::TwistStamped) => {
                "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64"
            }
        }
    }

    /// A command: `linear` (m/s; a unicycle uses x only) and the yaw rate `angular_z` (rad/s),
    /// stamped `unix_ns` (TwistStamped, in frame `frame_id`).
    pub fn encode(self, linear: Vec3, angular_z: f64, unix_ns: i64, frame_id: &str) -> Vec<u8> {
        let twist = Twist {
            linear: Vector3 { x: linear.x, y: linear.y, z: linear.z },
            angular: Vector3 { x: 0.0, y: 0.0, z: angular_z },
        };
        match self {
            CmdType::Twist => encode(&twist),
            CmdType::TwistStamped => {
                encode(&TwistStamped { header: Header { stamp: stamp(unix_ns), frame_id: frame_id.into() }, twist })
            }
        }
    }

    /// (linear, yaw rate) of a command of this type.
    pub fn decode(self, bytes: &[u8]) -> Result<(Vec3, f64), Ros2Error> {
        let t = match self {
            CmdType::Twist => decode::<Twist>(self.name(), bytes)?,
            CmdType::TwistStamped => decode::<TwistStamped>(self.name(), bytes)?.twist,
        };
        let l = Vec3::new(t.linear.x, t.linear.y, t.linear.z);
        if !(l.iter().all(|x| x.is_finite()) && t.angular.z.is_finite()) {
            return Err(Ros2Error::NotFinite("the twist"));
        }
        Ok((l, t.angular.z))
    }
}

/// Where a robot is, from its pose topic: the frame's origin (a unicycle's axle) and the yaw.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotPose {
    pub position: Vec3,
    /// Heading θ about z (rad), from the orientation quaternion.
    pub yaw: f64,
    /// The header's stamp (ns since the Unix epoch).
    pub stamp_ns: i64,
    /// Odometry's own speeds (m/s, rad/s), for the records; 0 when encoding a PoseStamped.
    pub linear: f64,
    pub angular: f64,
}

impl RobotPose {
    fn from_msg(header: &Header, pose: &Pose) -> Result<RobotPose, Ros2Error> {
        let p = pose.position;
        let q = pose.orientation;
        if ![p.x, p.y, p.z].iter().all(|v| v.is_finite()) {
            return Err(Ros2Error::NotFinite("the position"));
        }
        let norm = (q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w).sqrt();
        if !norm.is_finite() || (norm - 1.0).abs() > 1e-3 {
            return Err(Ros2Error::Quaternion(norm));
        }
        // Yaw of a unit quaternion (the z-y-x convention of tf2's getYaw).
        let yaw = (2.0 * (q.w * q.z + q.x * q.y)).atan2(1.0 - 2.0 * (q.y * q.y + q.z * q.z));
        let stamp_ns = header.stamp.sec as i64 * 1_000_000_000 + header.stamp.nanosec as i64;
        Ok(RobotPose { position: Vec3::new(p.x, p.y, p.z), yaw, stamp_ns, linear: 0.0, angular: 0.0 })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros2::tests::hex;

    /// Bytes made by `rosbags` (tests/peer/make_ros2_fixtures.py) for the same values.
    #[test]
    fn twists_are_byte_for_byte_rosbags() {
        let l = Vec3::new(0.1, -0.2, 0.0);
        let twist = CmdType::Twist.encode(l, 1.5, 0, "");
        assert_eq!(twist, hex(include_str!("fixtures/twist.hex")));
        assert_eq!(twist.len(), 52);
        assert_eq!(CmdType::Twist.decode(&twist), Ok((l, 1.5)));
        let stamped = CmdType::TwistStamped.encode(l, 1.5, 12_345_000_000, "base_link");
        assert_eq!(stamped, hex(include_str!("fixtures/twist_stamped.hex")));
        assert_eq!(CmdType::TwistStamped.decode(&stamped), Ok((l, 1.5)));
    }

    #[test]
    fn odometry_decodes_as_rosbags_wrote_it() {
        let bytes = hex(include_str!("fixtures/odometry.hex"));
        let p = PoseType::Odometry.decode(&bytes).unwrap();
        assert_eq!(p.position, Vec3::new(1.25, -0.5, 0.0));
        assert!((p.yaw - 0.7).abs() < 1e-12, "{}", p.yaw);
        assert_eq!(p.stamp_ns, 1_765_000_000 * 1_000_000_000 + 5);
        // Re-encoding the same values gives the same bytes (the fixture's covariance aside,
        // which ours leaves zero): compare the parts before it.
        let o: Odometry = decode("odometry", &bytes).unwrap();
        let mut same = o.clone();
        same.pose.covariance = std::array::from_fn(|k| 0.5 * k as f64);
        assert_eq!(encode(&same), bytes);
    }

    #[test]
    fn pose_stamped_is_byte_for_byte_rosbags() {
        let bytes = hex(include_str!("fixtures/pose_stamped.hex"));
        let pose = RobotPose {
            position: Vec3::new(2.0, 3.0, 0.0),
            yaw: 0.0,
            stamp_ns: 3_000_000_004,
            linear: 0.0,
            angular: 0.0,
        };
        assert_eq!(PoseType::PoseStamped.encode(&pose, 3_000_000_004, "map", ""), bytes);
        assert_eq!(PoseType::PoseStamped.decode(&bytes), Ok(pose));
    }

    #[test]
    fn what_does_not_decode_is_refused_by_reason() {
        let good = hex(include_str!("fixtures/odometry.hex"));
        assert_eq!(PoseType::Odometry.decode(&[]).unwrap_err().reason(), "ros2-encapsulation");
        assert_eq!(PoseType::Odometry.decode(&[0, 0, 0, 0, 1]).unwrap_err().reason(), "ros2-encapsulation");
        assert_eq!(PoseType::Odometry.decode(&good[..60]).unwrap_err().reason(), "ros2-cdr");
        // A string length far past the end is refused before anything is allocated.
        let mut long = good.clone();
        long[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
        assert_eq!(PoseType::Odometry.decode(&long).unwrap_err().reason(), "ros2-cdr");
        let nan = PoseType::PoseStamped.encode(
            &RobotPose { position: Vec3::new(f64::NAN, 0.0, 0.0), yaw: 0.0, stamp_ns: 0, linear: 0.0, angular: 0.0 },
            0,
            "map",
            "",
        );
        assert_eq!(PoseType::PoseStamped.decode(&nan).unwrap_err().reason(), "ros2-not-finite");
        let mut zero_q = hex(include_str!("fixtures/pose_stamped.hex"));
        let n = zero_q.len();
        zero_q[n - 8..].copy_from_slice(&0f64.to_le_bytes());
        assert_eq!(PoseType::PoseStamped.decode(&zero_q).unwrap_err().reason(), "ros2-quaternion");
        assert_eq!(CmdType::Twist.decode(&[0, 1, 0, 0, 1, 2]).unwrap_err().reason(), "ros2-cdr");
    }

    #[test]
    fn names_round_trip() {
        for (t, n) in PoseType::ALL {
            assert_eq!(PoseType::from_name(n), Some(t));
        }
        for (t, n) in CmdType::ALL {
            assert_eq!(CmdType::from_name(n), Some(t));
        }
        assert_eq!(PoseType::from_name("sensor_msgs/msg/Imu"), None);
    }
}
