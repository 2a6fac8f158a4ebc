//! The backend's settings: a task's `[backend]` table (or `--backend-url`).

use serde::Deserialize;

/// How to reach and drive the arm.
#[derive(Clone, Debug, PartialEq, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct FrankaConfig {
    /// The SERL robot server (`http://HOST:5000`).
    pub url: String,
    /// Longest wait for one HTTP call (s); a slower answer is a fault and stops the arm.
    pub timeout: f64,
    /// Period of the pose-target stream (s): SERL's own client sends 10 Hz.
    pub period: f64,
    /// Speed of a profiled `move_to` (m/s).
    pub move_speed: f64,
    /// Yaw rate of a profiled `move_to` (rad/s).
    pub move_yaw_rate: f64,
    /// A move has arrived when the TCP is this close to its target (m) ...
    pub arrive_tolerance: f64,
    /// ... or this long after the target stream reached it (s), the controller's steady error.
    pub settle_time: f64,
    /// A twist not renewed within this time is dropped and the arm held (s).
    pub twist_timeout: f64,
    /// How long a gripper command takes (s).
    pub gripper_time: f64,
    /// Closed fingers further apart than this (the server's `gripper_pos`, 0 closed - 1 open)
    /// hold something.
    pub grasp_min: f64,
    /// How hard the arm brakes (m/s^2), for the host's stopping-distance check.
    pub max_deceleration: f64,
    /// Calls `/clearerr` before every pose target, as SERL's own client does.
    pub clear_errors: bool,
    /// Where the task frame (the table's, in which clips and the workspace box are given) lies
    /// in the robot's base frame.
    pub task_frame: crate::frame::TaskFrame,
    /// The cameras by name (`[backend.franka.cameras.top] source = 0, calibration =
    /// "top.yml"`); the names the models and primitives ask for (`wrist45`, `wrist225`, `top`,
    /// `side`).
    pub cameras: std::collections::BTreeMap<String, crate::camera::CameraEntry>,
    /// The directory relative paths are in (the task file's; not read from the table).
    #[serde(skip)]
    #[schemars(skip)]
    pub base_dir: std::path::PathBuf,
}

impl Default for FrankaConfig {
    fn default() -> Self {
        Self {
            url: "http://127.0.0.1:5000".into(),
            timeout: 0.1,
            period: 0.1,
            move_speed: 0.1,
            move_yaw_rate: 0.5,
            arrive_tolerance: 0.002,
            settle_time: 1.0,
            twist_timeout: 0.5,
            gripper_time: 0.6,
            grasp_min: 0.03,
            max_deceleration: 1.0,
            clear_errors: true,
            task_frame: crate::frame::TaskFrame::default(),
            cameras: Default::default(),
            base_dir: std::path::PathBuf::from("."),
        }
    }
}

impl FrankaConfig {
    /// Why these settings cannot drive an arm, if they cannot.
    pub fn check(&self) -> Result<(), String> {
        if !(self.url.starts_with("http://") || self.url.starts_with("https://")) {
            return Err(format!("url {:?} must start with http://", self.url));
        }
        let positive = [
            ("timeout", self.timeout),
            ("period", self.period),
            ("move_speed", self.move_speed),
            ("move_yaw_rate", self.move_yaw_rate),
            ("arrive_tolerance", self.arrive_tolerance),
            ("twist_timeout", self.twist_timeout),
            ("max_deceleration", self.max_deceleration),
        ];
        for (k, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{k} = {v} must be positive"));
            }
        }
        if self.period > 0.2 {
            return Err(format!(
                "period = {} s: the pose stream must run at 5 Hz or faster",
                self.period
            ));
        }
        if self.move_speed > 0.5 {
            return Err(format!(
                "move_speed = {} m/s is above 0.5 m/s",
                self.move_speed
            ));
        }
        if !(0.0..=1.0).contains(&self.grasp_min) {
            return Err(format!("grasp_min = {} must be in 0-1", self.grasp_min));
        }
        Ok(())
    }
}
