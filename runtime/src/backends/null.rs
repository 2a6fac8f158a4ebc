//! The null backend: a kinematic arm on a virtual clock, with no cord and blank cameras. It
//! answers every hardware call the way a robot would, so that the host, the scheduler and
//! plugins can be exercised (and the conformance suite checked) without any physics.

use tether_skill_api::{CameraCalibration, GripperCommand, Image, Pose, SkillError};

use crate::backend::Backend;

/// Speed of a `start_move` (m/s): a move takes time, as on a robot.
const MOVE_SPEED: f64 = 0.25;
/// Integration step of the virtual clock (s).
const DT: f64 = 0.002;
/// A twist not renewed within this time stops the arm, like the simulator's controller (s).
const TWIST_TIMEOUT: f64 = 0.5;

const CAMERAS: [&str; 4] = ["wrist45", "wrist225", "top", "side"];

/// A kinematic arm with instant fingers and grey cameras.
pub struct NullBackend {
    pose: Pose,
    twist: Option<([f64; 3], f64, f64)>,
    target: Option<Pose>,
    closed: bool,
    speed: f64,
    time: f64,
}

impl Default for NullBackend {
    fn default() -> Self {
        Self::new(Pose::from_xyz_yaw(0.0, 0.0, 0.15, 0.0))
    }
}

impl NullBackend {
    /// An arm resting at `start`, fingers open.
    pub fn new(start: Pose) -> Self {
        Self {
            pose: start,
            twist: None,
            target: None,
            closed: false,
            speed: 0.0,
            time: 0.0,
        }
    }

    fn advance(&mut self, dt: f64) {
        let [x, y, z] = self.pose.position;
        let yaw = self.pose.yaw();
        self.speed = 0.0;
        if let Some((v, w, since)) = self.twist {
            if self.time - since > TWIST_TIMEOUT {
                self.twist = None;
            } else {
                self.pose =
                    Pose::from_xyz_yaw(x + v[0] * dt, y + v[1] * dt, z + v[2] * dt, yaw + w * dt);
                self.speed = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            }
        } else if let Some(t) = self.target {
            let d = [t.position[0] - x, t.position[1] - y, t.position[2] - z];
            let dist = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let step = MOVE_SPEED * dt;
            if dist <= step {
                self.pose = t;
                self.target = None;
            } else {
                let k = step / dist;
                self.pose = Pose::from_xyz_yaw(x + d[0] * k, y + d[1] * k, z + d[2] * k, t.yaw());
                self.speed = MOVE_SPEED;
            }
        }
        self.time += dt;
    }
}

fn calibration_of(camera: &str) -> Option<CameraCalibration> {
    let (size, eye) = match camera {
        "top" => (256, Pose::from_xyz_yaw(0.0, 0.0, 1.0, 0.0)),
        "wrist45" | "wrist225" | "side" => (128, Pose::from_xyz_yaw(0.0, -0.6, 0.3, 0.0)),
        _ => return None,
    };
    let f = size as f64;
    Some(CameraCalibration {
        intrinsics: [f, f, f / 2.0, f / 2.0],
        size: [size, size],
        camera_to_base: eye,
    })
}

impl Backend for NullBackend {
    fn name(&self) -> &str {
        "null"
    }

    fn tcp_pose(&self) -> Pose {
        self.pose
    }

    fn tcp_speed(&self) -> f64 {
        self.speed
    }

    fn command_twist(&mut self, linear: [f64; 3], yaw_rate: f64) -> Result<(), SkillError> {
        self.target = None;
        self.twist = Some((linear, yaw_rate, self.time));
        Ok(())
    }

    fn start_move(&mut self, pose: Pose) -> Result<(), SkillError> {
        if !pose.position.iter().all(|v| v.is_finite()) || !pose.yaw().is_finite() {
            return Err(SkillError::hardware(format!(
                "non-finite move target {pose:?}"
            )));
        }
        self.twist = None;
        self.target = Some(pose);
        Ok(())
    }

    fn command_gripper(&mut self, command: GripperCommand) -> Result<(), SkillError> {
        self.closed = command == GripperCommand::Close;
        Ok(())
    }

    fn motion_done(&self) -> bool {
        self.target.is_none() && self.twist.is_none()
    }

    fn holding(&self) -> bool {
        false // nothing to hold
    }

    fn cameras(&self) -> Vec<String> {
        CAMERAS.iter().map(|c| c.to_string()).collect()
    }

    fn capture(&mut self, camera: &str) -> Result<Image, SkillError> {
        let cal = self.calibration(camera)?;
        let [w, h] = cal.size;
        Ok(Image {
            width: w,
            height: h,
            data: vec![128u8; (w * h * 3) as usize],
            camera: camera.into(),
            frame_id: 0,
            time: 0.0,
        })
    }

    fn calibration(&self, camera: &str) -> Result<CameraCalibration, SkillError> {
        calibration_of(camera).ok_or_else(|| {
            SkillError::unavailable(format!(
                "no camera {camera:?}; the null backend's cameras are {}",
                CAMERAS.join(", ")
            ))
        })
    }

    fn stop(&mut self) {
        self.twist = None;
        self.target = None;
        self.speed = 0.0;
    }

    fn now(&self) -> f64 {
        self.time
    }

    fn max_deceleration(&self) -> f64 {
        1e3 // it stops at once
    }

    fn wait_until(&mut self, t: f64) {
        while self.time < t - 0.5 * DT {
            self.advance(DT);
        }
    }
}
