//! [`FrankaBackend`]: twists and moves as a stream of pose targets to the SERL server's
//! impedance controller, state read back every period, and a latched fault that stops the arm.
//!
//! Pose targets are absolute, so an arm whose stream stops holds its last target, at most one
//! period's travel ahead of where it was: a fault (a timeout, an error answer, malformed
//! state) sends one last target at the measured pose and refuses every later command.

use std::time::Instant;

use tether_runtime::backend::Backend;
use tether_skill_api::{CameraCalibration, GripperCommand, Image, Pose, SkillError};
use tracing::{error, warn};

use crate::camera::{Camera, CameraError};
use crate::client::{ClientError, RobotState, SerlClient};
use crate::config::FrankaConfig;

/// What the pose stream is doing.
#[derive(Clone, Copy, Debug)]
enum Motion {
    /// Nothing commanded: the controller holds the last target.
    Idle,
    /// A held twist (task frame, m/s and rad/s), commanded at `since`.
    Twist {
        linear: [f64; 3],
        yaw_rate: f64,
        since: f64,
    },
    /// A profiled move to `target`; `reached` is when the stream got there.
    Move { target: Pose, reached: Option<f64> },
}

/// The Franka arm behind a SERL robot server.
pub struct FrankaBackend {
    client: SerlClient,
    cfg: FrankaConfig,
    start: Instant,
    state: RobotState,
    pose: Pose,
    reference: Pose,
    motion: Motion,
    gripper: Option<(bool, f64)>,
    closed: bool,
    next_stream: f64,
    fault: Option<String>,
    cameras: std::collections::BTreeMap<String, Camera>,
}

/// Why the backend could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// Settings that cannot drive an arm.
    #[error("[backend]: {0}")]
    Config(String),
    /// The server did not answer as a SERL server does.
    #[error(transparent)]
    Server(#[from] ClientError),
    /// A camera or its calibration.
    #[error(transparent)]
    Camera(#[from] CameraError),
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

impl FrankaBackend {
    /// Connects to the server of `cfg` and reads the arm's state; the arm does not move.
    pub fn connect(cfg: FrankaConfig) -> Result<Self, OpenError> {
        cfg.check().map_err(OpenError::Config)?;
        let cameras = cfg
            .cameras
            .iter()
            .map(|(name, e)| Ok((name.clone(), Camera::open(name, e, &cfg.base_dir)?)))
            .collect::<Result<_, CameraError>>()?;
        let client = SerlClient::new(&cfg.url, cfg.timeout);
        let state = client.state()?;
        let pose = cfg
            .task_frame
            .from_base(&state.pose)
            .ok_or_else(|| ClientError::Malformed {
                url: client.url().to_string(),
                call: "/getstate",
                reason: "the pose is not a pose".into(),
                body: format!("{:?}", state.pose),
            })?;
        Ok(Self {
            client,
            cfg,
            start: Instant::now(),
            state,
            pose,
            reference: pose,
            motion: Motion::Idle,
            gripper: None,
            closed: false,
            next_stream: 0.0,
            fault: None,
            cameras,
        })
    }

    fn refused(&self) -> Result<(), SkillError> {
        match &self.fault {
            Some(f) => Err(SkillError::hardware(format!(
                "franka: the arm was stopped after a fault ({f}); restart the episode"
            ))),
            None => Ok(()),
        }
    }

    /// Latches `e`, drops the motion and asks the controller to hold the measured pose.
    fn fail(&mut self, e: &dyn std::fmt::Display) -> SkillError {
        error!(error = %e, "franka: stopping the arm");
        if self.fault.is_none() {
            self.fault = Some(e.to_string());
        }
        self.motion = Motion::Idle;
        let hold = self.cfg.task_frame.to_base(&self.pose);
        if let Err(e2) = self.client.pose(hold) {
            warn!(error = %e2, "franka: the hold target did not reach the server either");
        }
        SkillError::hardware(format!("franka: {e}"))
    }

    fn no_camera(&self, camera: &str) -> SkillError {
        SkillError::unavailable(format!(
            "franka: no camera {camera:?}; [backend.franka.cameras] has {}",
            if self.cameras.is_empty() {
                "none".to_string()
            } else {
                self.cameras.keys().cloned().collect::<Vec<_>>().join(", ")
            }
        ))
    }

    fn refresh(&mut self) -> Result<(), ClientError> {
        let s = self.client.state()?;
        let pose =
            self.cfg
                .task_frame
                .from_base(&s.pose)
                .ok_or_else(|| ClientError::Malformed {
                    url: self.client.url().to_string(),
                    call: "/getstate",
                    reason: "the pose is not a pose".into(),
                    body: format!("{:?}", s.pose),
                })?;
        self.state = s;
        self.pose = pose;
        Ok(())
    }

    fn send(&mut self, target: Pose) -> Result<(), ClientError> {
        if self.cfg.clear_errors {
            self.client.clear_errors()?;
        }
        self.client.pose(self.cfg.task_frame.to_base(&target))?;
        self.reference = target;
        Ok(())
    }

    /// One period of the stream: read the state, advance the reference, send it.
    fn stream(&mut self) -> Result<(), ClientError> {
        self.refresh()?;
        let now = self.now();
        let dt = self.cfg.period;
        let r = self.reference;
        let [x, y, z] = r.position;
        match self.motion {
            Motion::Idle => Ok(()),
            Motion::Twist { since, .. } if now - since > self.cfg.twist_timeout => {
                // Not renewed: hold where the arm is, as the simulator's controller does.
                self.motion = Motion::Idle;
                self.send(self.pose)
            }
            Motion::Twist {
                linear, yaw_rate, ..
            } => self.send(Pose::from_xyz_yaw(
                x + linear[0] * dt,
                y + linear[1] * dt,
                z + linear[2] * dt,
                r.yaw() + yaw_rate * dt,
            )),
            Motion::Move {
                reached: Some(_), ..
            } => Ok(()),
            Motion::Move { target, .. } => {
                let d = dist(target.position, r.position);
                let step = self.cfg.move_speed * dt;
                let f = if d > step { step / d } else { 1.0 };
                let dyaw = wrap(target.yaw() - r.yaw());
                let yaw_step = self.cfg.move_yaw_rate * dt;
                let arrived = d <= step && dyaw.abs() <= yaw_step;
                let next = if arrived {
                    target
                } else {
                    Pose::from_xyz_yaw(
                        x + f * (target.position[0] - x),
                        y + f * (target.position[1] - y),
                        z + f * (target.position[2] - z),
                        r.yaw() + dyaw.clamp(-yaw_step, yaw_step),
                    )
                };
                self.send(next)?;
                if arrived {
                    self.motion = Motion::Move {
                        target,
                        reached: Some(now),
                    };
                }
                Ok(())
            }
        }
    }

    /// Runs one stream period now and schedules the next.
    fn stream_now(&mut self) -> Result<(), SkillError> {
        self.next_stream = self.now() + self.cfg.period;
        self.stream().map_err(|e| self.fail(&e))
    }
}

impl Backend for FrankaBackend {
    fn name(&self) -> &str {
        "franka"
    }

    fn fault(&self) -> Option<String> {
        self.fault.clone()
    }

    fn tcp_pose(&self) -> Pose {
        self.pose
    }

    fn tcp_speed(&self) -> f64 {
        let v = &self.state.vel;
        (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
    }

    fn command_twist(&mut self, linear: [f64; 3], yaw_rate: f64) -> Result<(), SkillError> {
        self.refused()?;
        if !matches!(self.motion, Motion::Twist { .. }) {
            self.reference = self.pose;
        }
        self.motion = Motion::Twist {
            linear,
            yaw_rate,
            since: self.now(),
        };
        self.stream_now()
    }

    fn start_move(&mut self, pose: Pose) -> Result<(), SkillError> {
        self.refused()?;
        if matches!(self.motion, Motion::Idle) {
            self.reference = self.pose;
        }
        self.motion = Motion::Move {
            target: pose,
            reached: None,
        };
        self.stream_now()
    }

    fn command_gripper(&mut self, command: GripperCommand) -> Result<(), SkillError> {
        self.refused()?;
        let close = matches!(command, GripperCommand::Close);
        self.client.gripper(close).map_err(|e| self.fail(&e))?;
        self.gripper = Some((close, self.now()));
        self.closed = close;
        Ok(())
    }

    fn motion_done(&self) -> bool {
        let now = self.now();
        let gripper_done = self
            .gripper
            .is_none_or(|(_, since)| now - since >= self.cfg.gripper_time);
        let arm_done = match self.motion {
            Motion::Idle => true,
            Motion::Twist { .. } => false,
            Motion::Move { reached: None, .. } => false,
            Motion::Move {
                target,
                reached: Some(at),
            } => {
                dist(self.pose.position, target.position) <= self.cfg.arrive_tolerance
                    || now - at >= self.cfg.settle_time
            }
        };
        // A stopped arm is at rest: nothing waits on it.
        self.fault.is_some() || (gripper_done && arm_done)
    }

    fn holding(&self) -> bool {
        self.closed && self.state.gripper_pos >= self.cfg.grasp_min
    }

    fn cameras(&self) -> Vec<String> {
        self.cameras.keys().cloned().collect()
    }

    fn capture(&mut self, camera: &str) -> Result<Image, SkillError> {
        let Some(cam) = self.cameras.get_mut(camera) else {
            return Err(self.no_camera(camera));
        };
        match cam.capture() {
            Ok(img) => Ok(img),
            // A camera that stops is a fault: the policy must not act on what it cannot see.
            Err(e) => Err(self.fail(&e)),
        }
    }

    fn calibration(&self, camera: &str) -> Result<CameraCalibration, SkillError> {
        let cam = self
            .cameras
            .get(camera)
            .ok_or_else(|| self.no_camera(camera))?;
        Ok(cam
            .calibration
            .at(cam.size, &self.pose, &self.cfg.task_frame))
    }

    fn stop(&mut self) {
        self.motion = Motion::Idle;
        if self.fault.is_some() {
            return;
        }
        let held = self.refresh().and_then(|()| self.send(self.pose));
        if let Err(e) = held {
            self.fail(&e);
            return;
        }
        // Returns when the controller has settled on the hold target, or after half a second.
        let end = self.now() + 0.5;
        while self.tcp_speed() >= 1e-3 && self.now() < end {
            std::thread::sleep(std::time::Duration::from_millis(10));
            if let Err(e) = self.refresh() {
                self.fail(&e);
                return;
            }
        }
    }

    fn now(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    fn wait_until(&mut self, t: f64) {
        loop {
            if self.fault.is_none() && tether_runtime::estop::requested() {
                self.fail(&"the operator's emergency stop (Ctrl-C)");
            }
            let now = self.now();
            if now >= t {
                return;
            }
            if self.fault.is_none() && now >= self.next_stream {
                if now > self.next_stream + self.cfg.period && !matches!(self.motion, Motion::Idle)
                {
                    // The host did not come back for a whole period: the reference would jump.
                    warn!(
                        late = now - self.next_stream,
                        "franka: pose stream late; holding"
                    );
                    self.motion = Motion::Idle;
                }
                // A failure is latched and refuses the next command.
                let _ = self.stream_now();
                continue;
            }
            let until = if self.fault.is_none() {
                t.min(self.next_stream)
            } else {
                t
            };
            std::thread::sleep(std::time::Duration::from_secs_f64((until - now).max(0.0)));
        }
    }

    fn max_deceleration(&self) -> f64 {
        self.cfg.max_deceleration
    }
}
