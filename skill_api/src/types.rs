//! The data plugins see: plain Rust. The small fixed-size values (`Pose`, `Twist4`,
//! `GripperCommand`, `ClipEstimate`, `CameraCalibration`) are `#[repr(C)]` and cross the
//! boundary as they are; those that own buffers (`Image`, `Features`, `Tensor`, `TaskInfo`,
//! `SkillError`) have `#[repr(C)]` mirrors in the hidden `abi` module and are converted there.

use abi_stable::StableAbi;

/// A pose in the robot's base (table) frame: position in metres, unit quaternion (x, y, z, w).
#[repr(C)]
#[derive(StableAbi, Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Position (m).
    pub position: [f64; 3],
    /// Orientation as a unit quaternion, (x, y, z, w).
    pub orientation: [f64; 4],
}

impl Pose {
    /// A pose at `(x, y, z)` rotated by `yaw` (rad) about +z.
    pub fn from_xyz_yaw(x: f64, y: f64, z: f64, yaw: f64) -> Self {
        let (s, c) = (0.5 * yaw).sin_cos();
        Self {
            position: [x, y, z],
            orientation: [0.0, 0.0, s, c],
        }
    }

    /// Rotation about +z (rad), for the 4-DoF poses this system uses.
    pub fn yaw(&self) -> f64 {
        let [x, y, z, w] = self.orientation;
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }

    /// The pose as a nalgebra isometry (frame -> base).
    pub fn to_isometry(&self) -> nalgebra::Isometry3<f64> {
        let [x, y, z, w] = self.orientation;
        nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::new(self.position[0], self.position[1], self.position[2]),
            nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z)),
        )
    }

    /// A pose from a nalgebra isometry.
    pub fn from_isometry(iso: &nalgebra::Isometry3<f64>) -> Self {
        let t = iso.translation.vector;
        let q = iso.rotation.coords; // (i, j, k, w)
        Self {
            position: [t.x, t.y, t.z],
            orientation: [q.x, q.y, q.z, q.w],
        }
    }
}

/// A 4-DoF twist *in the gripper frame*: linear velocity (m/s) and yaw rate (rad/s). The
/// host maps it to the base frame and enforces every safety limit.
///
/// The gripper frame is the TCP frame of `Hardware::tcp_pose`: origin at the TCP, z along the
/// base z (up: the tool only yaws), x the base x turned by the TCP yaw about z, y = z x x. So
/// `vx` moves the way the yaw points, `vz > 0` lifts, and `wz` is the yaw rate; the host maps
/// the twist through the adjoint of the TCP pose (a yaw about the TCP leaves it in place).
#[repr(C)]
#[derive(StableAbi, Clone, Copy, Debug, Default, PartialEq)]
pub struct Twist4 {
    /// Velocity along the gripper's x axis (m/s).
    pub vx: f64,
    /// Velocity along the gripper's y axis (m/s).
    pub vy: f64,
    /// Velocity along the gripper's z axis (m/s).
    pub vz: f64,
    /// Rotation rate about the gripper's z axis (rad/s).
    pub wz: f64,
}

/// What the fingers should do.
#[repr(u8)]
#[derive(StableAbi, Clone, Copy, Debug, PartialEq, Eq)]
pub enum GripperCommand {
    /// Open the fingers (releases the cable).
    Open,
    /// Close the fingers (grasps the cable between them, if any).
    Close,
}

/// The estimated pose of a clip, as a detector or the task file gives it (never the truth).
#[repr(C)]
#[derive(StableAbi, Clone, Copy, Debug, PartialEq)]
pub struct ClipEstimate {
    /// Slot centre on the table (m).
    pub position: [f64; 3],
    /// Yaw of the slot axis (rad).
    pub yaw: f64,
    /// Marker colour of this clip (RGB).
    pub marker: [u8; 3],
}

/// An RGB8 image from one camera.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Width (pixels).
    pub width: u32,
    /// Height (pixels).
    pub height: u32,
    /// Row-major RGB bytes.
    pub data: Vec<u8>,
    /// Camera name (`wrist45`, `wrist225`, `top`, `side`).
    pub camera: String,
    /// Frame counter of this camera.
    pub frame_id: u64,
    /// When it was captured: seconds on the backend's clock (simulated time in a simulator,
    /// wall time since the backend opened on a robot).
    pub time: f64,
}

/// Encoder features of one camera frame, as published on the host's blackboard.
#[derive(Clone, Debug, PartialEq)]
pub struct Features {
    /// Camera name.
    pub camera: String,
    /// Frame counter of the image they were computed from.
    pub frame_id: u64,
    /// When that image was captured (seconds on the backend's clock).
    pub time: f64,
    /// The feature vector.
    pub data: Vec<f32>,
}

/// A named float tensor passed to and returned by the host's model runner (`Hardware::infer`).
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    /// The graph input or output name.
    pub name: String,
    /// Dimensions, outermost first.
    pub shape: Vec<i64>,
    /// Row-major values.
    pub data: Vec<f32>,
}

impl Tensor {
    /// A tensor named `name` with `shape` over `data`.
    pub fn new(name: &str, shape: &[i64], data: Vec<f32>) -> Self {
        Self {
            name: name.into(),
            shape: shape.to_vec(),
            data,
        }
    }
}

/// Pinhole calibration of a camera: intrinsics (pixels) and the camera pose in the base frame
/// (OpenCV axes: x right, y down, z forward).
#[repr(C)]
#[derive(StableAbi, Clone, Copy, Debug, PartialEq)]
pub struct CameraCalibration {
    /// Focal lengths and principal point: fx, fy, cx, cy (pixels).
    pub intrinsics: [f64; 4],
    /// Image size (pixels).
    pub size: [u32; 2],
    /// Camera-to-base transform.
    pub camera_to_base: Pose,
}

impl CameraCalibration {
    /// Where the ray through pixel `(u, v)` meets the horizontal plane at height `z` (base
    /// frame), if it does in front of the camera.
    pub fn pixel_to_plane(&self, u: f64, v: f64, z: f64) -> Option<[f64; 3]> {
        let [fx, fy, cx, cy] = self.intrinsics;
        let iso = self.camera_to_base.to_isometry();
        let d = iso.rotation * nalgebra::Vector3::new((u - cx) / fx, (v - cy) / fy, 1.0);
        let o = iso.translation.vector;
        if d.z.abs() < 1e-12 {
            return None;
        }
        let t = (z - o.z) / d.z;
        (t > 0.0).then(|| {
            let p = o + d * t;
            [p.x, p.y, p.z]
        })
    }
}

/// What a selector is told about the task when an episode starts.
#[derive(Clone, Debug, PartialEq)]
pub struct TaskInfo {
    /// Task name (the task file's stem).
    pub name: String,
    /// Clip estimates in routing order.
    pub clips: Vec<ClipEstimate>,
}

/// Why a plugin call failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The plugin's configuration table is wrong.
    Config,
    /// The hardware (or simulator) refused or failed a command.
    Hardware,
    /// The plugin panicked; the panic was caught at the boundary.
    Panic,
    /// A required model, camera or capability is missing.
    Unavailable,
    /// The host cancelled the call (operator stop, watchdog).
    Cancelled,
    /// Anything else.
    Other,
}

/// An error from a plugin or from the host, carried across the boundary.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SkillError {
    /// What kind of failure.
    pub kind: ErrorKind,
    /// A message for the user.
    pub message: String,
    /// For a configuration error, the key it is about, dotted from the skill's table
    /// (`grasp.height`), so that the host can point at its line in the task file.
    pub key: Option<String>,
}

impl SkillError {
    /// An error of `kind` with `message`.
    pub fn new(kind: ErrorKind, message: impl Into<String>) -> Self {
        Self {
            kind,
            message: message.into(),
            key: None,
        }
    }

    /// The same error, about the configuration key `key`.
    pub fn at_key(mut self, key: impl Into<String>) -> Self {
        self.key = Some(key.into());
        self
    }

    /// A configuration error.
    pub fn config(message: impl Into<String>) -> Self {
        Self::new(ErrorKind::Config, message)
    }

    /// A hardware error.
    pub fn hardware(message: impl Into<String>) -> Self {
        Self::new(ErrorKind::Hardware, message)
    }

    /// A missing capability, model or camera.
    pub fn unavailable(message: impl Into<String>) -> Self {
        Self::new(ErrorKind::Unavailable, message)
    }

    /// Any other failure.
    pub fn other(message: impl Into<String>) -> Self {
        Self::new(ErrorKind::Other, message)
    }
}

impl std::fmt::Display for SkillError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}: {}", self.kind, self.message)
    }
}

impl std::error::Error for SkillError {}
