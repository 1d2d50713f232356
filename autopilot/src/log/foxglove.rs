//! Foxglove's well-known schemas, with their exact schema names and JSON field layouts, so the
//! Map, 3D, Log and Plot panels show a flight without configuration: `foxglove.LocationFix`,
//! `foxglove.PoseInFrame`, `foxglove.FrameTransform`, `foxglove.SceneUpdate`, `foxglove.Log`.
//! The JSON Schemas here describe the fields we write (a subset of Foxglove's definitions).
//!
//! Frames: Foxglove's 3D panel, like ROS (REP 103), is ENU world / FLU body. Poses, transforms
//! and scene entities are therefore published in the frame [`WORLD_FRAME`] = `"world"`, an ENU
//! frame at home (x east, y north, z up), with orientations of the FLU body (x forward, y left,
//! z up) in it; [`BODY_FRAME`] = `"base_link"` is the FLU body. The conversion from the
//! autopilot's NED/FRD is [`ned_to_enu`] and [`frd_to_ned_as_flu_to_enu`], each with a test.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::records::{round_dp, Quat, Vec3};
use super::schema::{self, LogSchema};

/// The ENU world frame at home.
pub const WORLD_FRAME: &str = "world";
/// The vehicle's FLU body frame.
pub const BODY_FRAME: &str = "base_link";

/// NED vector to ENU: (n, e, d) -> (e, n, -d).
pub fn ned_to_enu(v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.y, v.x, -v.z)
}

/// The rotation body FRD -> NED expressed as body FLU -> ENU: `R_enu_ned * R * R_frd_flu`.
pub fn frd_to_ned_as_flu_to_enu(q_ned_frd: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let enu_from_ned = Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0);
    let frd_from_flu = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
    let r = enu_from_ned * q_ned_frd.to_rotation_matrix().matrix() * frd_from_flu;
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r))
}

/// Foxglove's `time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Time {
    pub sec: u32,
    pub nsec: u32,
}

impl Time {
    pub fn from_us(time_us: u64) -> Self {
        Self {
            sec: (time_us / 1_000_000).min(u32::MAX as u64) as u32,
            nsec: ((time_us % 1_000_000) * 1000) as u32,
        }
    }
}

/// Foxglove's `duration`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Duration {
    pub sec: i32,
    pub nsec: u32,
}

/// Foxglove's `foxglove.Color`, components 0..1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Color {
    pub r: f64,
    pub g: f64,
    pub b: f64,
    pub a: f64,
}

impl Color {
    pub const fn rgba(r: f64, g: f64, b: f64, a: f64) -> Self {
        Self { r, g, b, a }
    }
}

/// Foxglove's `foxglove.Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: Vec3,
    pub orientation: Quat,
}

impl Pose {
    /// A pose in the ENU world from an NED position and an FRD -> NED attitude.
    pub fn enu_from_ned(pos_ned_m: &Vector3<f64>, q_ned_frd: &UnitQuaternion<f64>) -> Self {
        Self {
            position: Vec3::rounded(&ned_to_enu(pos_ned_m), 4),
            orientation: Quat::from_unit(&frd_to_ned_as_flu_to_enu(q_ned_frd)),
        }
    }

    /// A position in the ENU world from NED, no rotation.
    pub fn at_ned(pos_ned_m: &Vector3<f64>) -> Self {
        Self {
            position: Vec3::rounded(&ned_to_enu(pos_ned_m), 4),
            orientation: Quat::IDENTITY,
        }
    }
}

fn color_schema(description: &str) -> Value {
    schema::object(
        "foxglove.Color",
        description,
        vec![
            ("r", schema::number("red 0..1")),
            ("g", schema::number("green 0..1")),
            ("b", schema::number("blue 0..1")),
            ("a", schema::number("alpha 0..1")),
        ],
        &["r", "g", "b", "a"],
    )
}

fn pose_schema(description: &str) -> Value {
    schema::object(
        "foxglove.Pose",
        description,
        vec![
            (
                "position",
                schema::vec3("foxglove.Vector3", "position in 3D space"),
            ),
            ("orientation", schema::quaternion("orientation in 3D space")),
        ],
        &["position", "orientation"],
    )
}

/// `foxglove.PoseInFrame` (`/pose/estimate`, `/pose/truth`): FLU body pose in the ENU world.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseInFrame {
    pub timestamp: Time,
    pub frame_id: String,
    pub pose: Pose,
}

impl PoseInFrame {
    pub fn from_ned(
        time_us: u64,
        pos_ned_m: &Vector3<f64>,
        q_ned_frd: &UnitQuaternion<f64>,
    ) -> Self {
        Self {
            timestamp: Time::from_us(time_us),
            frame_id: WORLD_FRAME.into(),
            pose: Pose::enu_from_ned(pos_ned_m, q_ned_frd),
        }
    }
}

impl LogSchema for PoseInFrame {
    const SCHEMA_NAME: &'static str = "foxglove.PoseInFrame";
    fn json_schema() -> Value {
        schema::object(
            "foxglove.PoseInFrame",
            "A timestamped pose for an object or reference frame in 3D space",
            vec![
                ("timestamp", schema::time("Timestamp of pose")),
                (
                    "frame_id",
                    schema::string("Frame of reference for pose position and orientation"),
                ),
                ("pose", pose_schema("Pose in 3D space")),
            ],
            &["timestamp", "frame_id", "pose"],
        )
    }
}

/// `foxglove.FrameTransform` (`/tf`): the vehicle's `base_link` (FLU) in `world` (ENU).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameTransform {
    pub timestamp: Time,
    pub parent_frame_id: String,
    pub child_frame_id: String,
    pub translation: Vec3,
    pub rotation: Quat,
}

impl FrameTransform {
    /// `world -> base_link` from an NED position and an FRD -> NED attitude.
    pub fn body_from_ned(
        time_us: u64,
        pos_ned_m: &Vector3<f64>,
        q_ned_frd: &UnitQuaternion<f64>,
    ) -> Self {
        let pose = Pose::enu_from_ned(pos_ned_m, q_ned_frd);
        Self {
            timestamp: Time::from_us(time_us),
            parent_frame_id: WORLD_FRAME.into(),
            child_frame_id: BODY_FRAME.into(),
            translation: pose.position,
            rotation: pose.orientation,
        }
    }
}

impl LogSchema for FrameTransform {
    const SCHEMA_NAME: &'static str = "foxglove.FrameTransform";
    fn json_schema() -> Value {
        schema::object(
            "foxglove.FrameTransform",
            "A transform between two reference frames in 3D space",
            vec![
                ("timestamp", schema::time("Timestamp of transform")),
                (
                    "parent_frame_id",
                    schema::string("Name of the parent frame"),
                ),
                ("child_frame_id", schema::string("Name of the child frame")),
                (
                    "translation",
                    schema::vec3("foxglove.Vector3", "child origin in the parent frame"),
                ),
                (
                    "rotation",
                    schema::quaternion("child orientation in the parent frame"),
                ),
            ],
            &[
                "timestamp",
                "parent_frame_id",
                "child_frame_id",
                "translation",
                "rotation",
            ],
        )
    }
}

/// `foxglove.PositionCovarianceType` values.
pub mod covariance_type {
    pub const UNKNOWN: u8 = 0;
    pub const APPROXIMATED: u8 = 1;
    pub const DIAGONAL_KNOWN: u8 = 2;
    pub const KNOWN: u8 = 3;
}

/// `foxglove.LocationFix` (`/location`: GPS as measured; `/location/estimate`: the estimator).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LocationFix {
    pub timestamp: Time,
    pub frame_id: String,
    pub latitude: f64,
    pub longitude: f64,
    pub altitude: f64,
    /// ENU, m^2, row-major.
    pub position_covariance: [f64; 9],
    pub position_covariance_type: u8,
}

impl LocationFix {
    /// A fix with a diagonal covariance from 1-sigma horizontal and vertical accuracies.
    pub fn new(
        time_us: u64,
        lat_deg: f64,
        lon_deg: f64,
        alt_m: f64,
        sigma_h_m: f64,
        sigma_v_m: f64,
    ) -> Self {
        let h = sigma_h_m * sigma_h_m;
        let v = sigma_v_m * sigma_v_m;
        let finite = h.is_finite() && v.is_finite();
        Self {
            timestamp: Time::from_us(time_us),
            frame_id: BODY_FRAME.into(),
            latitude: lat_deg,
            longitude: lon_deg,
            altitude: round_dp(alt_m, 4),
            position_covariance: if finite {
                [h, 0.0, 0.0, 0.0, h, 0.0, 0.0, 0.0, v].map(|x| super::records::round_sig(x, 4))
            } else {
                [0.0; 9]
            },
            position_covariance_type: if finite {
                covariance_type::DIAGONAL_KNOWN
            } else {
                covariance_type::UNKNOWN
            },
        }
    }
}

impl LogSchema for LocationFix {
    const SCHEMA_NAME: &'static str = "foxglove.LocationFix";
    fn json_schema() -> Value {
        schema::object(
            "foxglove.LocationFix",
            "A navigation satellite fix for any Global Navigation Satellite System",
            vec![
                ("timestamp", schema::time("Timestamp of the message")),
                ("frame_id", schema::string("Frame for the sensor")),
                ("latitude", schema::number("Latitude in degrees")),
                ("longitude", schema::number("Longitude in degrees")),
                ("altitude", schema::number("Altitude in meters")),
                (
                    "position_covariance",
                    schema::fixed_array(
                        schema::number("m^2"),
                        9,
                        "Position covariance (m^2), ENU, row-major",
                    ),
                ),
                (
                    "position_covariance_type",
                    schema::integer_enum(
                        "foxglove.PositionCovarianceType",
                        "Type of the covariance",
                        &[
                            ("UNKNOWN", 0),
                            ("APPROXIMATED", 1),
                            ("DIAGONAL_KNOWN", 2),
                            ("KNOWN", 3),
                        ],
                    ),
                ),
            ],
            &[
                "timestamp",
                "frame_id",
                "latitude",
                "longitude",
                "altitude",
                "position_covariance",
                "position_covariance_type",
            ],
        )
    }
}

/// `foxglove.LogLevel` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum LogLevel {
    Debug = 1,
    Info = 2,
    Warning = 3,
    Error = 4,
    Fatal = 5,
}

impl LogLevel {
    /// From a MAVLink `MAV_SEVERITY` (0 EMERGENCY .. 7 DEBUG).
    pub fn from_mav_severity(severity: u8) -> Self {
        match severity {
            0 | 1 => Self::Fatal,
            2 | 3 => Self::Error,
            4 => Self::Warning,
            5 | 6 => Self::Info,
            _ => Self::Debug,
        }
    }

    pub fn name(level: u8) -> &'static str {
        match level {
            1 => "DEBUG",
            2 => "INFO",
            3 => "WARNING",
            4 => "ERROR",
            5 => "FATAL",
            _ => "UNKNOWN",
        }
    }
}

/// `foxglove.Log` (`/log`): STATUSTEXT and the processes' own messages.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Log {
    pub timestamp: Time,
    /// 1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL.
    pub level: u8,
    pub message: String,
    /// Process or node name, e.g. `"autopilot"`, `"commander"`.
    pub name: String,
    #[serde(default)]
    pub file: String,
    #[serde(default)]
    pub line: u32,
}

impl Log {
    pub fn new(time_us: u64, level: LogLevel, name: &str, message: impl Into<String>) -> Self {
        Self {
            timestamp: Time::from_us(time_us),
            level: level as u8,
            message: message.into(),
            name: name.into(),
            file: String::new(),
            line: 0,
        }
    }
}

impl LogSchema for Log {
    const SCHEMA_NAME: &'static str = "foxglove.Log";
    fn json_schema() -> Value {
        schema::object(
            "foxglove.Log",
            "A log message",
            vec![
                ("timestamp", schema::time("Timestamp of log message")),
                (
                    "level",
                    schema::integer_enum(
                        "foxglove.LogLevel",
                        "Log level",
                        &[
                            ("UNKNOWN", 0),
                            ("DEBUG", 1),
                            ("INFO", 2),
                            ("WARNING", 3),
                            ("ERROR", 4),
                            ("FATAL", 5),
                        ],
                    ),
                ),
                ("message", schema::string("Log message")),
                ("name", schema::string("Process or node name")),
                ("file", schema::string("Filename")),
                ("line", schema::unsigned("Line number in the file")),
            ],
            &["timestamp", "level", "message", "name", "file", "line"],
        )
    }
}

/// `foxglove.KeyValuePair`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeyValuePair {
    pub key: String,
    pub value: String,
}

/// `foxglove.CubePrimitive` (also the layout of `foxglove.SpherePrimitive`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CubePrimitive {
    pub pose: Pose,
    /// Size along each axis, m.
    pub size: Vec3,
    pub color: Color,
}

/// `foxglove.LineType`: 0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST.
pub mod line_type {
    pub const LINE_STRIP: u8 = 0;
    pub const LINE_LOOP: u8 = 1;
    pub const LINE_LIST: u8 = 2;
}

/// `foxglove.LinePrimitive`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinePrimitive {
    #[serde(rename = "type")]
    pub line_type: u8,
    pub pose: Pose,
    pub thickness: f64,
    pub scale_invariant: bool,
    pub points: Vec<Vec3>,
    pub color: Color,
    pub colors: Vec<Color>,
    pub indices: Vec<u32>,
}

/// `foxglove.TextPrimitive`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TextPrimitive {
    pub pose: Pose,
    pub billboard: bool,
    pub font_size: f64,
    pub scale_invariant: bool,
    pub color: Color,
    pub text: String,
}

/// `foxglove.SceneEntity`. Primitive kinds we do not draw are written as empty arrays.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneEntity {
    pub timestamp: Time,
    pub frame_id: String,
    pub id: String,
    /// Zero: until replaced or deleted.
    pub lifetime: Duration,
    pub frame_locked: bool,
    pub metadata: Vec<KeyValuePair>,
    pub arrows: Vec<Value>,
    pub cubes: Vec<CubePrimitive>,
    pub spheres: Vec<CubePrimitive>,
    pub cylinders: Vec<Value>,
    pub lines: Vec<LinePrimitive>,
    pub triangles: Vec<Value>,
    pub texts: Vec<TextPrimitive>,
    pub models: Vec<Value>,
}

impl SceneEntity {
    /// An empty entity in the ENU world frame.
    pub fn new(time_us: u64, id: impl Into<String>) -> Self {
        Self {
            timestamp: Time::from_us(time_us),
            frame_id: WORLD_FRAME.into(),
            id: id.into(),
            lifetime: Duration::default(),
            frame_locked: false,
            metadata: Vec::new(),
            arrows: Vec::new(),
            cubes: Vec::new(),
            spheres: Vec::new(),
            cylinders: Vec::new(),
            lines: Vec::new(),
            triangles: Vec::new(),
            texts: Vec::new(),
            models: Vec::new(),
        }
    }
}

/// `foxglove.SceneEntityDeletion`: `type` 0 MATCHING_ID, 1 ALL.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneEntityDeletion {
    pub timestamp: Time,
    #[serde(rename = "type")]
    pub deletion_type: u8,
    pub id: String,
}

/// `foxglove.SceneUpdate` (`/scene/mission`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneUpdate {
    pub deletions: Vec<SceneEntityDeletion>,
    pub entities: Vec<SceneEntity>,
}

/// What [`SceneUpdate::mission`] draws; all positions NED relative to home, m.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MissionScene {
    /// (item index, target position).
    pub waypoints: Vec<(u32, Vector3<f64>)>,
    /// Acceptance radius drawn around each waypoint, m.
    pub acceptance_radius_m: f64,
    /// Geofence polygon vertices (drawn as a loop at their own heights).
    pub fence_ned_m: Vec<Vector3<f64>>,
    /// Obstacles as boxes: (centre, size along N, E, D).
    pub obstacles_ned_m: Vec<(Vector3<f64>, Vector3<f64>)>,
}

impl SceneUpdate {
    const WAYPOINT: Color = Color::rgba(0.1, 0.75, 0.2, 0.6);
    const PATH: Color = Color::rgba(0.1, 0.75, 0.2, 1.0);
    const FENCE: Color = Color::rgba(0.9, 0.15, 0.1, 1.0);
    const OBSTACLE: Color = Color::rgba(0.55, 0.55, 0.6, 0.8);
    const LABEL: Color = Color::rgba(1.0, 1.0, 1.0, 1.0);
    const ROUTE: Color = Color::rgba(1.0, 0.55, 0.0, 1.0);
    const LOCAL_GOAL: Color = Color::rgba(1.0, 0.85, 0.1, 0.9);
    const MAP: Color = Color::rgba(0.2, 0.5, 0.95, 0.6);

    /// Replaces everything on the topic with the mission's waypoints (spheres, labels and the
    /// path as a line strip), the fence (a loop) and the obstacles (boxes), in the ENU world.
    pub fn mission(time_us: u64, scene: &MissionScene) -> Self {
        let t = Time::from_us(time_us);
        let mut wp = SceneEntity::new(time_us, "mission");
        let r = scene.acceptance_radius_m.max(0.1);
        for (seq, p) in &scene.waypoints {
            wp.spheres.push(CubePrimitive {
                pose: Pose::at_ned(p),
                size: Vec3::new(2.0 * r, 2.0 * r, 2.0 * r),
                color: Self::WAYPOINT,
            });
            wp.texts.push(TextPrimitive {
                pose: Pose::at_ned(&(p + Vector3::new(0.0, 0.0, -r - 0.3))),
                billboard: true,
                font_size: 14.0,
                scale_invariant: true,
                color: Self::LABEL,
                text: format!("WP {seq}"),
            });
        }
        if scene.waypoints.len() >= 2 {
            wp.lines.push(LinePrimitive {
                line_type: line_type::LINE_STRIP,
                pose: Pose::at_ned(&Vector3::zeros()),
                thickness: 2.0,
                scale_invariant: true,
                points: scene
                    .waypoints
                    .iter()
                    .map(|(_, p)| Vec3::rounded(&ned_to_enu(p), 4))
                    .collect(),
                color: Self::PATH,
                colors: Vec::new(),
                indices: Vec::new(),
            });
        }
        let mut entities = vec![wp];
        if scene.fence_ned_m.len() >= 3 {
            let mut fence = SceneEntity::new(time_us, "fence");
            fence.lines.push(LinePrimitive {
                line_type: line_type::LINE_LOOP,
                pose: Pose::at_ned(&Vector3::zeros()),
                thickness: 3.0,
                scale_invariant: true,
                points: scene
                    .fence_ned_m
                    .iter()
                    .map(|p| Vec3::rounded(&ned_to_enu(p), 4))
                    .collect(),
                color: Self::FENCE,
                colors: Vec::new(),
                indices: Vec::new(),
            });
            entities.push(fence);
        }
        if !scene.obstacles_ned_m.is_empty() {
            let mut obstacles = SceneEntity::new(time_us, "obstacles");
            for (c, s) in &scene.obstacles_ned_m {
                obstacles.cubes.push(CubePrimitive {
                    pose: Pose::at_ned(c),
                    size: Vec3::new(s.y.abs(), s.x.abs(), s.z.abs()),
                    color: Self::OBSTACLE,
                });
            }
            entities.push(obstacles);
        }
        // Replaces the mission's own entities and the route planned for the previous one; the
        // world's blocks (entity "world") stay.
        Self {
            deletions: ["mission", "fence", "obstacles", "route"]
                .iter()
                .map(|id| SceneEntityDeletion {
                    timestamp: t,
                    deletion_type: 0,
                    id: (*id).to_string(),
                })
                .collect(),
            entities,
        }
    }

    /// A world's blocks as boxes (centre, size along N, E, D), entity "world".
    pub fn world(time_us: u64, blocks: &[(Vector3<f64>, Vector3<f64>)]) -> Self {
        let mut world = SceneEntity::new(time_us, "world");
        for (c, s) in blocks {
            world.cubes.push(CubePrimitive {
                pose: Pose::at_ned(c),
                size: Vec3::new(s.y.abs(), s.x.abs(), s.z.abs()),
                color: Self::OBSTACLE,
            });
        }
        Self {
            deletions: Vec::new(),
            entities: vec![world],
        }
    }

    /// An online replan: its path as a line strip and its local goal as a sphere, entity
    /// "route" (replacing the last).
    pub fn replan(
        time_us: u64,
        points_ned_m: &[Vector3<f64>],
        local_goal_ned_m: &Vector3<f64>,
    ) -> Self {
        let mut u = Self::route(time_us, points_ned_m);
        u.entities[0].spheres.push(CubePrimitive {
            pose: Pose::at_ned(local_goal_ned_m),
            size: Vec3::new(0.25, 0.25, 0.25),
            color: Self::LOCAL_GOAL,
        });
        u
    }

    /// Voxels of the explored map that became occupied (centres, edge `voxel_m`), as cubes in
    /// entity "map-`chunk`": each chunk is kept, so the map grows in the scene as it did in
    /// flight.
    pub fn map_voxels(
        time_us: u64,
        chunk: u64,
        centres_ned_m: &[Vector3<f64>],
        voxel_m: f64,
    ) -> Self {
        let mut map = SceneEntity::new(time_us, format!("map-{chunk}"));
        for c in centres_ned_m {
            map.cubes.push(CubePrimitive {
                pose: Pose::at_ned(c),
                size: Vec3::new(voxel_m, voxel_m, voxel_m),
                color: Self::MAP,
            });
        }
        Self {
            deletions: Vec::new(),
            entities: vec![map],
        }
    }

    /// A planned route as a line strip (its start first), entity "route", replacing the last.
    pub fn route(time_us: u64, points_ned_m: &[Vector3<f64>]) -> Self {
        let t = Time::from_us(time_us);
        let mut route = SceneEntity::new(time_us, "route");
        route.lines.push(LinePrimitive {
            line_type: line_type::LINE_STRIP,
            pose: Pose::at_ned(&Vector3::zeros()),
            thickness: 3.0,
            scale_invariant: true,
            points: points_ned_m
                .iter()
                .map(|p| Vec3::rounded(&ned_to_enu(p), 4))
                .collect(),
            color: Self::ROUTE,
            colors: Vec::new(),
            indices: Vec::new(),
        });
        Self {
            deletions: vec![SceneEntityDeletion {
                timestamp: t,
                deletion_type: 0,
                id: "route".into(),
            }],
            entities: vec![route],
        }
    }
}

impl LogSchema for SceneUpdate {
    const SCHEMA_NAME: &'static str = "foxglove.SceneUpdate";
    fn json_schema() -> Value {
        let any = || schema::array(schema::object("", "unused", vec![], &[]), "not used");
        let cube = |title: &str| {
            schema::object(
                title,
                "a box or ellipsoid",
                vec![
                    ("pose", pose_schema("centre and orientation")),
                    (
                        "size",
                        schema::vec3("foxglove.Vector3", "size along each axis, m"),
                    ),
                    ("color", color_schema("color")),
                ],
                &["pose", "size", "color"],
            )
        };
        let point = schema::vec3("foxglove.Point3", "a point");
        let line = schema::object(
            "foxglove.LinePrimitive",
            "a line strip, loop or list",
            vec![
                (
                    "type",
                    schema::integer_enum(
                        "foxglove.LineType",
                        "line type",
                        &[("LINE_STRIP", 0), ("LINE_LOOP", 1), ("LINE_LIST", 2)],
                    ),
                ),
                ("pose", pose_schema("origin of the points")),
                ("thickness", schema::number("line thickness")),
                (
                    "scale_invariant",
                    schema::boolean("thickness in screen pixels (true) or metres (false)"),
                ),
                ("points", schema::array(point, "points along the line")),
                ("color", color_schema("solid color")),
                (
                    "colors",
                    schema::array(color_schema("color"), "per-point colors"),
                ),
                (
                    "indices",
                    schema::array(schema::unsigned("index"), "indices into points"),
                ),
            ],
            &[
                "type",
                "pose",
                "thickness",
                "scale_invariant",
                "points",
                "color",
                "colors",
                "indices",
            ],
        );
        let text = schema::object(
            "foxglove.TextPrimitive",
            "a text label",
            vec![
                ("pose", pose_schema("centre of the text")),
                ("billboard", schema::boolean("always face the camera")),
                ("font_size", schema::number("font size")),
                (
                    "scale_invariant",
                    schema::boolean("font size in screen pixels"),
                ),
                ("color", color_schema("color")),
                ("text", schema::string("text")),
            ],
            &[
                "pose",
                "billboard",
                "font_size",
                "scale_invariant",
                "color",
                "text",
            ],
        );
        let entity = schema::object(
            "foxglove.SceneEntity",
            "A visual element in a 3D scene",
            vec![
                ("timestamp", schema::time("Timestamp of the entity")),
                ("frame_id", schema::string("Frame of reference")),
                ("id", schema::string("Identifier for the entity")),
                (
                    "lifetime",
                    serde_json::json!({
                        "type": "object", "title": "duration",
                        "description": "zero: until replaced or deleted",
                        "properties": {
                            "sec": { "type": "integer" },
                            "nsec": { "type": "integer", "minimum": 0, "maximum": 999_999_999 }
                        },
                        "required": ["sec", "nsec"]
                    }),
                ),
                (
                    "frame_locked",
                    schema::boolean("follow frame_id as it moves"),
                ),
                (
                    "metadata",
                    schema::array(
                        schema::object(
                            "foxglove.KeyValuePair",
                            "key and value",
                            vec![
                                ("key", schema::string("key")),
                                ("value", schema::string("value")),
                            ],
                            &["key", "value"],
                        ),
                        "metadata",
                    ),
                ),
                ("arrows", any()),
                (
                    "cubes",
                    schema::array(cube("foxglove.CubePrimitive"), "cubes"),
                ),
                (
                    "spheres",
                    schema::array(cube("foxglove.SpherePrimitive"), "spheres"),
                ),
                ("cylinders", any()),
                ("lines", schema::array(line, "lines")),
                ("triangles", any()),
                ("texts", schema::array(text, "texts")),
                ("models", any()),
            ],
            &[
                "timestamp",
                "frame_id",
                "id",
                "lifetime",
                "frame_locked",
                "metadata",
                "arrows",
                "cubes",
                "spheres",
                "cylinders",
                "lines",
                "triangles",
                "texts",
                "models",
            ],
        );
        let deletion = schema::object(
            "foxglove.SceneEntityDeletion",
            "Command to remove previously published entities",
            vec![
                (
                    "timestamp",
                    schema::time("only entities earlier than this are deleted"),
                ),
                (
                    "type",
                    schema::integer_enum(
                        "foxglove.SceneEntityDeletionType",
                        "deletion type",
                        &[("MATCHING_ID", 0), ("ALL", 1)],
                    ),
                ),
                ("id", schema::string("entity id for MATCHING_ID")),
            ],
            &["timestamp", "type", "id"],
        );
        schema::object(
            "foxglove.SceneUpdate",
            "An update to the entities displayed in a 3D scene",
            vec![
                (
                    "deletions",
                    schema::array(deletion, "Scene entities to delete"),
                ),
                (
                    "entities",
                    schema::array(entity, "Scene entities to add or replace"),
                ),
            ],
            &["deletions", "entities"],
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::schema::assert_holds_to_schema as holds_to_schema;

    #[test]
    fn north_east_down_becomes_east_north_up() {
        assert_eq!(
            ned_to_enu(&Vector3::new(1.0, 2.0, 3.0)),
            Vector3::new(2.0, 1.0, -3.0)
        );
    }

    #[test]
    fn a_vehicle_facing_east_faces_plus_x_in_enu() {
        let facing_east = UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let q = frd_to_ned_as_flu_to_enu(&facing_east);
        let forward = q * Vector3::x();
        let up = q * Vector3::z();
        assert!((forward - Vector3::x()).norm() < 1e-12, "{forward}");
        assert!((up - Vector3::z()).norm() < 1e-12, "{up}");
        // Level and facing north: forward is ENU +y, left is ENU -x (west).
        let q = frd_to_ned_as_flu_to_enu(&UnitQuaternion::identity());
        assert!((q * Vector3::x() - Vector3::y()).norm() < 1e-12);
        assert!((q * Vector3::y() + Vector3::x()).norm() < 1e-12);
    }

    #[test]
    fn a_right_roll_in_frd_is_a_right_roll_in_flu() {
        // Rolling right (FRD +roll) lowers the right wing: body left (FLU +y) points up a bit.
        let q = frd_to_ned_as_flu_to_enu(&UnitQuaternion::from_euler_angles(0.3, 0.0, 0.0));
        assert!((q * Vector3::y()).z > 0.2);
    }

    #[test]
    fn time_splits_microseconds() {
        assert_eq!(
            Time::from_us(12_345_678),
            Time {
                sec: 12,
                nsec: 345_678_000
            }
        );
    }

    #[test]
    fn foxglove_messages_match_their_schemas() {
        let q = UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3);
        let p = Vector3::new(1.0, 2.0, -3.0);
        holds_to_schema(&PoseInFrame::from_ned(1, &p, &q));
        holds_to_schema(&FrameTransform::body_from_ned(1, &p, &q));
        holds_to_schema(&LocationFix::new(1, 47.0, 8.0, 500.0, 0.5, 0.8));
        holds_to_schema(&Log::new(1, LogLevel::Warning, "autopilot", "hello"));
        let scene = MissionScene {
            waypoints: vec![(0, Vector3::zeros()), (1, p)],
            acceptance_radius_m: 0.5,
            fence_ned_m: vec![
                Vector3::new(-10.0, -10.0, 0.0),
                Vector3::new(10.0, -10.0, 0.0),
                Vector3::new(10.0, 10.0, 0.0),
            ],
            obstacles_ned_m: vec![(p, Vector3::new(1.0, 2.0, 3.0))],
        };
        holds_to_schema(&SceneUpdate::mission(1, &scene));
    }
}
