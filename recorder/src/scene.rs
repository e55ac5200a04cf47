//! Foxglove's 3D view of a run: the vehicle's pose as `foxglove.FrameTransform`, the reference
//! path and each iteration's flown path as `foxglove.SceneUpdate` lines, made from the states as
//! they are recorded (and streamed live: the same messages, channels and schemas).
//!
//! Frames (Foxglove's 3D panel expects a z-up world; rlilc flies NED, SPEC section 1):
//!
//! - `world`: east, north, up (ENU), the display frame;
//! - `ned`: north, east, down, the frame of every position rlilc records; its transform from
//!   `world` is constant, a half turn about the axis between north and east (quaternion x = y =
//!   1/sqrt(2), z = w = 0), so a point (n, e, d) of `ned` is (e, n, -d) in `world`;
//! - `base_link` (`<vehicle>/base_link` in a fleet): the vehicle, body axes front, right, down
//!   (FRD), at its recorded position (ground truth) and attitude (ZYX Euler roll, pitch, yaw) in
//!   `ned`.
//!
//! The schemas are Foxglove's own JSON Schemas (`recorder/schemas/foxglove/`, vendored with their
//! source and licence noted), written into the file as the channels' schemas.

use crate::json::Record;
use rlilc_contract::trajectory::RefPoint;
use rlilc_contract::wire::{State, state_flags};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// The display frame: east, north, up.
pub const WORLD_FRAME: &str = "world";
/// The frame of rlilc's positions: north, east, down.
pub const NED_FRAME: &str = "ned";
/// The vehicle's body frame (front, right, down), one vehicle's name.
pub const BODY_FRAME: &str = "base_link";

/// A path keeps one point every this many samples (10 per second at 100 Hz): a 60 s iteration is
/// 601 points, sharp enough at the scale of a flight and small enough to send often.
pub const PATH_STRIDE: u32 = 10;

/// The path of the iteration in flight is sent again after this many samples (every 2.5 s), and
/// the `world` -> `ned` transform and the reference path too, so a viewer that joins late (the
/// live view) or seeks (a recording) finds them soon.
pub const REFRESH_SAMPLES: u32 = 250;

/// `foxglove.Time` (and `foxglove.Duration`): seconds and nanoseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Time {
    /// Whole seconds.
    pub sec: u32,
    /// Nanoseconds, 0 to 999,999,999.
    pub nsec: u32,
}

impl Time {
    /// From nanoseconds since the Unix epoch (past 2106 held at its last second).
    pub fn from_ns(ns: u64) -> Self {
        let sec = (ns / 1_000_000_000).min(u32::MAX as u64) as u32;
        Self { sec, nsec: (ns % 1_000_000_000) as u32 }
    }
}

/// `foxglove.Vector3`, also `foxglove.Point3`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

impl From<[f64; 3]> for Vector3 {
    fn from([x, y, z]: [f64; 3]) -> Self {
        Self { x, y, z }
    }
}

/// `foxglove.Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Quaternion {
    /// No rotation.
    pub const IDENTITY: Self = Self { x: 0.0, y: 0.0, z: 0.0, w: 1.0 };

    /// `ned` in `world`: a half turn about (1, 1, 0) / sqrt(2), which swaps x and y and flips z.
    pub const NED_IN_ENU: Self =
        Self { x: std::f64::consts::FRAC_1_SQRT_2, y: std::f64::consts::FRAC_1_SQRT_2, z: 0.0, w: 0.0 };

    /// The body's orientation from ZYX Euler angles (roll about x, pitch about y, yaw about z,
    /// applied yaw first): q = q_z(yaw) q_y(pitch) q_x(roll).
    pub fn from_euler_zyx([roll, pitch, yaw]: [f64; 3]) -> Self {
        let (sr, cr) = (roll / 2.0).sin_cos();
        let (sp, cp) = (pitch / 2.0).sin_cos();
        let (sy, cy) = (yaw / 2.0).sin_cos();
        Self {
            w: cr * cp * cy + sr * sp * sy,
            x: sr * cp * cy - cr * sp * sy,
            y: cr * sp * cy + sr * cp * sy,
            z: cr * cp * sy - sr * sp * cy,
        }
    }
}

/// `foxglove.FrameTransform`: where a child frame is in its parent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FrameTransform {
    /// When (the message's log time).
    pub timestamp: Time,
    /// The parent frame.
    pub parent_frame_id: String,
    /// The child frame.
    pub child_frame_id: String,
    /// The child's origin in the parent [m].
    pub translation: Vector3,
    /// The child's orientation in the parent.
    pub rotation: Quaternion,
}

/// `foxglove.Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Pose {
    /// Position [m].
    pub position: Vector3,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `foxglove.Color`, each channel 0 to 1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Color {
    /// Red.
    pub r: f64,
    /// Green.
    pub g: f64,
    /// Blue.
    pub b: f64,
    /// Opacity.
    pub a: f64,
}

/// `foxglove.LinePrimitive`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LinePrimitive {
    /// `foxglove.LineType`: 0 line strip.
    #[serde(rename = "type")]
    pub kind: u32,
    /// Origin of the points in the entity's frame.
    pub pose: Pose,
    /// Thickness (pixels when `scale_invariant`).
    pub thickness: f64,
    /// Thickness in pixels rather than metres.
    pub scale_invariant: bool,
    /// The points [m].
    pub points: Vec<Vector3>,
    /// The line's colour.
    pub color: Color,
    /// Per-point colours (none: `color`).
    pub colors: Vec<Color>,
    /// Point indices (none: all in order).
    pub indices: Vec<u32>,
}

/// `foxglove.KeyValuePair`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct KeyValuePair {
    /// Key.
    pub key: String,
    /// Value.
    pub value: String,
}

/// `foxglove.SceneEntity` with lines only (Foxglove's schema requires every primitive list:
/// the others are empty).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SceneEntity {
    /// When.
    pub timestamp: Time,
    /// The frame its primitives are in.
    pub frame_id: String,
    /// Its id: an update with the same id replaces it.
    pub id: String,
    /// How long it is shown (0: until replaced).
    pub lifetime: Time,
    /// Moves with its frame.
    pub frame_locked: bool,
    /// What it is.
    pub metadata: Vec<KeyValuePair>,
    /// Arrows (none).
    pub arrows: Vec<Value>,
    /// Cubes (none).
    pub cubes: Vec<Value>,
    /// Spheres (none).
    pub spheres: Vec<Value>,
    /// Cylinders (none).
    pub cylinders: Vec<Value>,
    /// Its lines.
    pub lines: Vec<LinePrimitive>,
    /// Triangles (none).
    pub triangles: Vec<Value>,
    /// Texts (none).
    pub texts: Vec<Value>,
    /// Models (none).
    pub models: Vec<Value>,
}

/// `foxglove.SceneUpdate`: entities to show (and none deleted).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SceneUpdate {
    /// Deletions (none).
    pub deletions: Vec<Value>,
    /// Entities added or replaced.
    pub entities: Vec<SceneEntity>,
}

/// A vendored Foxglove JSON Schema, parsed.
fn vendored(text: &str) -> Value {
    serde_json::from_str(text).expect("the vendored schema is JSON (a unit test reads each)")
}

impl Record for FrameTransform {
    fn type_name() -> &'static str {
        "foxglove.FrameTransform"
    }
    fn schema() -> Value {
        vendored(include_str!("../schemas/foxglove/FrameTransform.json"))
    }
}

impl Record for SceneUpdate {
    fn type_name() -> &'static str {
        "foxglove.SceneUpdate"
    }
    fn schema() -> Value {
        vendored(include_str!("../schemas/foxglove/SceneUpdate.json"))
    }
}

/// What the scene has to send.
#[derive(Debug, Clone, PartialEq)]
pub enum SceneMessage {
    /// On the transforms channel.
    Transform(FrameTransform),
    /// On the scene channel.
    Update(SceneUpdate),
}

/// One vehicle's 3D scene, fed its states in order.
#[derive(Debug, Clone)]
pub struct Scene {
    body_frame: String,
    reference: Vec<Vector3>,
    /// The iteration being drawn and its path so far.
    flying: Option<u32>,
    flown: Vec<Vector3>,
    /// Flight samples since the last refresh.
    since_refresh: u32,
}

impl Scene {
    /// A vehicle's scene: `reference` is the reference at every sample of an iteration (the
    /// controller's own table, `contract::trajectory`); `fleet_vehicle` its id in a fleet.
    pub fn new(reference: &[RefPoint], fleet_vehicle: Option<&str>) -> Self {
        let reference = reference
            .iter()
            .enumerate()
            .filter(|(n, _)| (*n as u32).is_multiple_of(PATH_STRIDE) || *n + 1 == reference.len())
            .map(|(_, p)| p.position_m.into())
            .collect();
        Self {
            body_frame: match fleet_vehicle {
                Some(v) => format!("{v}/{BODY_FRAME}"),
                None => BODY_FRAME.to_string(),
            },
            reference,
            flying: None,
            flown: Vec::new(),
            since_refresh: REFRESH_SAMPLES,
        }
    }

    /// The messages `state`, stamped `log_ns` (its log time), adds to the scene: the vehicle's
    /// pose; the frame tree and the reference path when due; the flown path when due and when
    /// an iteration ends.
    pub fn on_state(&mut self, state: &State, log_ns: u64, out: &mut Vec<SceneMessage>) {
        let at = Time::from_ns(log_ns);
        let idle = state.flags & state_flags::IDLE != 0;
        if self.flying.is_some_and(|k| idle || k != state.iteration) {
            out.push(SceneMessage::Update(self.flown_path(at)));
            self.flying = None;
            self.flown.clear();
        }
        if self.since_refresh >= REFRESH_SAMPLES {
            out.push(SceneMessage::Transform(FrameTransform {
                timestamp: at,
                parent_frame_id: WORLD_FRAME.into(),
                child_frame_id: NED_FRAME.into(),
                translation: Vector3::default(),
                rotation: Quaternion::NED_IN_ENU,
            }));
            out.push(SceneMessage::Update(self.reference_path(at)));
        }
        out.push(SceneMessage::Transform(FrameTransform {
            timestamp: at,
            parent_frame_id: NED_FRAME.into(),
            child_frame_id: self.body_frame.clone(),
            translation: state.true_position_m.into(),
            rotation: Quaternion::from_euler_zyx(state.attitude_rad),
        }));
        let refresh = self.since_refresh >= REFRESH_SAMPLES;
        self.since_refresh = if refresh { 1 } else { self.since_refresh + 1 };
        if idle {
            return;
        }
        if self.flying.is_none() {
            self.flying = Some(state.iteration);
        }
        if state.sample.is_multiple_of(PATH_STRIDE) {
            self.flown.push(state.true_position_m.into());
        }
        if refresh && self.flown.len() > 1 {
            out.push(SceneMessage::Update(self.flown_path(at)));
        }
    }

    fn reference_path(&self, at: Time) -> SceneUpdate {
        let grey = Color { r: 0.75, g: 0.75, b: 0.75, a: 1.0 };
        update(entity(at, "reference", "the reference path (every 10th sample)", line(&self.reference, grey)))
    }

    fn flown_path(&self, at: Time) -> SceneUpdate {
        let k = self.flying.unwrap_or_default();
        // The first iterations red, learned ones green: the colour says how far learning got.
        let learned = (k as f64 / 10.0).min(1.0);
        let color = Color { r: 1.0 - learned, g: 0.3 + 0.7 * learned, b: 0.2, a: 1.0 };
        let id = format!("iteration {k}");
        update(entity(at, &id, "the flown path, ground truth (every 10th sample)", line(&self.flown, color)))
    }
}

fn line(points: &[Vector3], color: Color) -> LinePrimitive {
    LinePrimitive {
        kind: 0,
        pose: Pose { position: Vector3::default(), orientation: Quaternion::IDENTITY },
        thickness: 2.0,
        scale_invariant: true,
        points: points.to_vec(),
        color,
        colors: Vec::new(),
        indices: Vec::new(),
    }
}

fn entity(at: Time, id: &str, what: &str, line: LinePrimitive) -> SceneEntity {
    SceneEntity {
        timestamp: at,
        frame_id: NED_FRAME.into(),
        id: id.into(),
        lifetime: Time::default(),
        frame_locked: false,
        metadata: vec![KeyValuePair { key: "what".into(), value: what.into() }],
        arrows: Vec::new(),
        cubes: Vec::new(),
        spheres: Vec::new(),
        cylinders: Vec::new(),
        lines: vec![line],
        triangles: Vec::new(),
        texts: Vec::new(),
        models: Vec::new(),
    }
}

fn update(entity: SceneEntity) -> SceneUpdate {
    SceneUpdate { deletions: Vec::new(), entities: vec![entity] }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    /// Rotates `v` by `q` (q v q*).
    fn rotate(q: Quaternion, [x, y, z]: [f64; 3]) -> [f64; 3] {
        let (qx, qy, qz, w) = (q.x, q.y, q.z, q.w);
        // t = 2 (q_vec x v); v' = v + w t + q_vec x t
        let t = [2.0 * (qy * z - qz * y), 2.0 * (qz * x - qx * z), 2.0 * (qx * y - qy * x)];
        [
            x + w * t[0] + (qy * t[2] - qz * t[1]),
            y + w * t[1] + (qz * t[0] - qx * t[2]),
            z + w * t[2] + (qx * t[1] - qy * t[0]),
        ]
    }

    fn check(actual: [f64; 3], expected: [f64; 3]) {
        for i in 0..3 {
            assert_abs_diff_eq!(actual[i], expected[i], epsilon = 1e-12);
        }
    }

    #[test]
    fn ned_is_north_east_down_in_the_enu_world() {
        let q = Quaternion::NED_IN_ENU;
        check(rotate(q, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0]); // north
        check(rotate(q, [0.0, 1.0, 0.0]), [1.0, 0.0, 0.0]); // east
        check(rotate(q, [0.0, 0.0, 1.0]), [0.0, 0.0, -1.0]); // down
        check(rotate(q, [144.0, 38.2, -120.0]), [38.2, 144.0, 120.0]); // the landing's start, 120 m up
    }

    #[test]
    fn the_body_turns_as_its_euler_angles_say() {
        use std::f64::consts::FRAC_PI_2;
        // Yaw a quarter turn: the nose points east.
        check(rotate(Quaternion::from_euler_zyx([0.0, 0.0, FRAC_PI_2]), [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0]);
        // Pitch up a quarter turn (nose up in NED: toward -z).
        check(rotate(Quaternion::from_euler_zyx([0.0, FRAC_PI_2, 0.0]), [1.0, 0.0, 0.0]), [0.0, 0.0, -1.0]);
        // Roll right a quarter turn: the right wing points down.
        check(rotate(Quaternion::from_euler_zyx([FRAC_PI_2, 0.0, 0.0]), [0.0, 1.0, 0.0]), [0.0, 0.0, 1.0]);
        let q = Quaternion::from_euler_zyx([0.3, -0.2, 2.0]);
        assert_abs_diff_eq!(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w, 1.0, epsilon = 1e-12);
        assert_eq!(Quaternion::from_euler_zyx([0.0; 3]), Quaternion::IDENTITY);
    }

    #[test]
    fn times_split_into_seconds_and_nanoseconds() {
        assert_eq!(Time::from_ns(1_800_000_000_123_456_789), Time { sec: 1_800_000_000, nsec: 123_456_789 });
        assert_eq!(Time::from_ns(u64::MAX).sec, u32::MAX);
    }

    fn flight(iteration: u32, sample: u32) -> State {
        State {
            iteration,
            sample,
            true_position_m: [sample as f64, 0.0, -1.0],
            flags: state_flags::GROUND_TRUTH,
            ..State::default()
        }
    }

    #[test]
    fn a_scene_sends_poses_paths_and_the_frame_tree() {
        let reference: Vec<RefPoint> =
            (0..=25).map(|n| RefPoint { position_m: [n as f64, 0.0, 0.0], ..RefPoint::default() }).collect();
        let mut scene = Scene::new(&reference, Some("quad1"));
        let mut out = Vec::new();
        scene.on_state(&flight(0, 0), 5, &mut out);
        // The frame tree, the reference (every 10th sample and the last), the vehicle.
        assert_eq!(out.len(), 3, "{out:?}");
        let SceneMessage::Transform(tree) = &out[0] else { panic!("{out:?}") };
        assert_eq!((tree.parent_frame_id.as_str(), tree.child_frame_id.as_str()), ("world", "ned"));
        let SceneMessage::Update(reference) = &out[1] else { panic!("{out:?}") };
        let xs: Vec<f64> = reference.entities[0].lines[0].points.iter().map(|p| p.x).collect();
        assert_eq!(xs, [0.0, 10.0, 20.0, 25.0]);
        let SceneMessage::Transform(pose) = &out[2] else { panic!("{out:?}") };
        assert_eq!((pose.child_frame_id.as_str(), pose.timestamp.nsec), ("quad1/base_link", 5));
        for n in 1..=30 {
            out.clear();
            scene.on_state(&flight(0, n), 5 + n as u64, &mut out);
            assert_eq!(out.len(), 1, "a pose only, sample {n}");
        }
        // The next iteration: iteration 0's path (samples 0, 10, 20, 30) is sent whole.
        out.clear();
        scene.on_state(&flight(1, 0), 100, &mut out);
        let SceneMessage::Update(path) = &out[0] else { panic!("{out:?}") };
        assert_eq!(path.entities[0].id, "iteration 0");
        assert_eq!(path.entities[0].lines[0].points.len(), 4);
    }

    /// The layout shipped in docs/ opens on channels a recording has: every plotted message path
    /// names a field of its channel's schema (an index within the array), the 3D panel follows
    /// the body frame and shows the scene's channels, and every panel it lays out is configured.
    #[test]
    fn the_foxglove_layout_shows_what_a_recording_holds() {
        use crate::channels::Topic;
        let layout: Value = serde_json::from_str(include_str!("../../docs/foxglove-layout.json")).unwrap();
        let panels = layout["configById"].as_object().unwrap();
        let mut plotted = 0;
        for (id, config) in panels {
            for path in config["paths"].as_array().into_iter().flatten() {
                let path = path["value"].as_str().unwrap();
                let (topic, fields) = path[1..].split_once('.').map(|(t, f)| (format!("/{t}"), f)).unwrap();
                let topic = Topic::from_name(&topic).unwrap_or_else(|| panic!("{id}: no channel {topic}"));
                let mut schema = topic.schema();
                for step in fields.split('.') {
                    let (name, index) = match step.split_once('[') {
                        Some((name, i)) => (name, Some(i.trim_end_matches(']').parse::<u64>().unwrap())),
                        None => (step, None),
                    };
                    schema = schema["properties"][name].clone();
                    assert!(schema.is_object(), "{id}: {path}: no field {name}");
                    if let Some(i) = index {
                        assert!(i < schema["maxItems"].as_u64().unwrap(), "{id}: {path}: index {i}");
                        schema = schema["items"].clone();
                    }
                }
                let kind = schema["type"].to_string();
                assert!(kind.contains("number") || kind.contains("integer"), "{id}: {path} is not a number");
                plotted += 1;
            }
        }
        assert!(plotted >= 7, "{plotted} series");
        let scene = &panels["3D!rlilc-scene"];
        assert_eq!(scene["followTf"], BODY_FRAME);
        for topic in scene["topics"].as_object().unwrap().keys() {
            assert!(Topic::from_name(topic).is_some_and(Topic::is_scene), "3D panel: {topic}");
        }
        fn leaves(node: &Value, out: &mut Vec<String>) {
            match node {
                Value::String(id) => out.push(id.clone()),
                node => ["first", "second"].iter().for_each(|k| leaves(&node[*k], out)),
            }
        }
        let mut laid_out = Vec::new();
        leaves(&layout["layout"], &mut laid_out);
        assert_eq!(laid_out.len(), panels.len());
        assert!(laid_out.iter().all(|id| panels.contains_key(id)), "{laid_out:?}");
        assert!(laid_out[0].starts_with("3D!"), "it opens with the 3D view");
    }
}
