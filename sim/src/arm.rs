//! The arm as seen from the TCP: a 4-DoF Cartesian controller with speed and acceleration
//! limits, and the parallel gripper's fingers.

use serde::{Deserialize, Serialize};

use crate::geom::{rotate_z, wrap_angle, Obb, Pose4, Vec3};
use crate::params::{ArmLimits, GripperParams};

/// A 4-DoF twist in the table (base) frame: linear velocity (m/s) and yaw rate (rad/s).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist4 {
    /// Linear velocity (m/s).
    pub linear: Vec3,
    /// Rotation rate about +z (rad/s).
    pub yaw_rate: f64,
}

impl Twist4 {
    /// A twist from components.
    pub fn new(vx: f64, vy: f64, vz: f64, wz: f64) -> Self {
        Self {
            linear: Vec3::new(vx, vy, vz),
            yaw_rate: wz,
        }
    }

    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.linear.iter().all(|v| v.is_finite()) && self.yaw_rate.is_finite()
    }
}

/// What the arm controller is doing.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Mode {
    Hold,
    Twist { cmd: Twist4, age: f64 },
    MoveTo { target: Pose4 },
}

/// The TCP controller. The TCP is the point midway between the fingertips; the arm is stiff
/// against the cord, so the cord never moves it.
#[derive(Clone, Debug)]
pub struct Arm {
    pose: Pose4,
    velocity: Twist4,
    mode: Mode,
    limits: ArmLimits,
    /// The floor in force at the last step: a target below it is reached at the floor.
    floor_z: f64,
}

impl Arm {
    /// An arm at rest at `pose`.
    pub fn new(pose: Pose4, limits: ArmLimits) -> Self {
        Self {
            pose,
            velocity: Twist4::default(),
            mode: Mode::Hold,
            limits,
            floor_z: f64::NEG_INFINITY,
        }
    }

    /// Current TCP pose.
    pub fn pose(&self) -> Pose4 {
        self.pose
    }

    /// Current TCP velocity (base frame).
    pub fn velocity(&self) -> Twist4 {
        self.velocity
    }

    /// The limits in force.
    pub fn limits(&self) -> &ArmLimits {
        &self.limits
    }

    /// Follows `cmd` (clamped to the limits) until the next command or the twist timeout.
    /// A non-finite command stops the arm.
    pub fn command_twist(&mut self, cmd: Twist4) {
        self.mode = if cmd.is_finite() {
            Mode::Twist { cmd, age: 0.0 }
        } else {
            Mode::Hold
        };
    }

    /// Moves to `target` along a straight line with a trapezoidal speed profile.
    pub fn move_to(&mut self, target: Pose4) {
        self.mode = Mode::MoveTo { target };
    }

    /// Brakes to a stop and holds.
    pub fn stop(&mut self) {
        self.mode = Mode::Hold;
    }

    /// Whether a `move_to` has arrived (within 0.5 mm and 0.5 degrees, nearly at rest), or no
    /// motion is under way. A target below what the fingers rest on counts as reached on it,
    /// as an impedance controller stops on contact.
    pub fn is_idle(&self) -> bool {
        let slow = self.velocity.linear.norm() < 1e-3 && self.velocity.yaw_rate.abs() < 1e-2;
        match self.mode {
            Mode::MoveTo { mut target } => {
                target.position.z = target.position.z.max(self.floor_z);
                slow && (target.position - self.pose.position).norm() < 5e-4
                    && wrap_angle(target.yaw - self.pose.yaw).abs() < 0.0087
            }
            Mode::Hold => slow,
            Mode::Twist { .. } => false,
        }
    }

    /// Advances the controller by `h` seconds; `floor_z` is the lowest TCP height allowed
    /// (table or clip tops under the fingers): the fingers stop on what they touch.
    pub fn step(&mut self, h: f64, floor_z: f64) {
        self.floor_z = floor_z;
        let lim = &self.limits;
        let (want, want_yaw) = match &mut self.mode {
            Mode::Hold => (Vec3::zeros(), 0.0),
            Mode::Twist { cmd, age } => {
                *age += h;
                if *age > lim.twist_timeout {
                    self.mode = Mode::Hold;
                    (Vec3::zeros(), 0.0)
                } else {
                    let mut v = cmd.linear;
                    let n = v.norm();
                    if n > lim.max_speed {
                        v *= lim.max_speed / n;
                    }
                    (v, cmd.yaw_rate.clamp(-lim.max_yaw_rate, lim.max_yaw_rate))
                }
            }
            Mode::MoveTo { target } => {
                let d = target.position - self.pose.position;
                let dist = d.norm();
                // Speed that still allows braking to rest at the target.
                let speed = (2.0 * lim.max_accel * dist)
                    .sqrt()
                    .min(lim.max_speed)
                    .min(dist / h);
                let v = if dist > 1e-9 {
                    d * (speed / dist)
                } else {
                    Vec3::zeros()
                };
                let dyaw = wrap_angle(target.yaw - self.pose.yaw);
                let rate = (2.0 * lim.max_yaw_accel * dyaw.abs())
                    .sqrt()
                    .min(lim.max_yaw_rate)
                    .min(dyaw.abs() / h);
                (v, rate.copysign(dyaw))
            }
        };
        let dv = want - self.velocity.linear;
        let max_dv = lim.max_accel * h;
        let dv = if dv.norm() > max_dv {
            dv * (max_dv / dv.norm())
        } else {
            dv
        };
        self.velocity.linear += dv;
        let dw = (want_yaw - self.velocity.yaw_rate)
            .clamp(-lim.max_yaw_accel * h, lim.max_yaw_accel * h);
        self.velocity.yaw_rate += dw;
        self.pose.position += self.velocity.linear * h;
        self.pose.yaw = wrap_angle(self.pose.yaw + self.velocity.yaw_rate * h);
        if self.pose.position.z < floor_z {
            self.pose.position.z = floor_z;
            self.velocity.linear.z = self.velocity.linear.z.max(0.0);
        }
    }
}

/// The two fingers of the parallel gripper.
#[derive(Clone, Debug)]
pub struct Gripper {
    /// Current gap between the finger pads (m).
    pub width: f64,
    /// Gap the fingers are moving to (m).
    pub target_width: f64,
    /// Parameters.
    pub params: GripperParams,
}

impl Gripper {
    /// An open gripper.
    pub fn new(params: GripperParams) -> Self {
        Self {
            width: params.open_width,
            target_width: params.open_width,
            params,
        }
    }

    /// Moves the fingers towards the target gap; returns true while they move.
    pub fn step(&mut self, h: f64, stop_at: f64) -> bool {
        let target = self.target_width.max(stop_at);
        let dmax = self.params.finger_speed * h;
        let d = (target - self.width).clamp(-dmax, dmax);
        self.width += d;
        d.abs() > 0.0
    }

    /// The finger boxes at TCP pose `tcp` (index 0 on the gripper's +y side).
    pub fn fingers(&self, tcp: &Pose4) -> [Obb; 2] {
        let p = &self.params;
        let half = Vec3::new(
            0.5 * p.finger_width,
            0.5 * p.finger_thickness,
            0.5 * p.finger_length,
        );
        let make = |side: f64| {
            let local = Vec3::new(
                0.0,
                side * (0.5 * self.width + 0.5 * p.finger_thickness),
                0.5 * p.finger_length,
            );
            Obb::new(tcp.position + rotate_z(&local, tcp.yaw), half, tcp.yaw)
        };
        [make(1.0), make(-1.0)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn twist_respects_speed_and_acceleration_limits() {
        let mut arm = Arm::new(Pose4::new(0.0, 0.0, 0.1, 0.0), ArmLimits::default());
        arm.command_twist(Twist4::new(10.0, 0.0, 0.0, 0.0));
        arm.step(0.01, 0.0);
        assert!(
            (arm.velocity().linear.x - 0.02).abs() < 1e-12,
            "2 m/s^2 for 10 ms"
        );
        for _ in 0..60 {
            arm.command_twist(Twist4::new(10.0, 0.0, 0.0, 0.0));
            arm.step(0.01, 0.0);
        }
        assert!((arm.velocity().linear.norm() - 0.5).abs() < 1e-9);
    }

    #[test]
    fn twist_times_out_and_brakes() {
        let mut arm = Arm::new(Pose4::new(0.0, 0.0, 0.1, 0.0), ArmLimits::default());
        arm.command_twist(Twist4::new(0.1, 0.0, 0.0, 0.0));
        for _ in 0..200 {
            arm.step(0.005, 0.0);
        }
        assert!(
            arm.velocity().linear.norm() < 1e-12,
            "stale twist must not keep the arm moving"
        );
    }

    #[test]
    fn move_to_arrives_and_settles() {
        let mut arm = Arm::new(Pose4::new(0.0, 0.0, 0.1, 0.0), ArmLimits::default());
        let target = Pose4::new(0.2, -0.1, 0.05, 1.0);
        arm.move_to(target);
        let mut t = 0.0;
        while !arm.is_idle() && t < 5.0 {
            arm.step(0.0005, 0.0);
            t += 0.0005;
        }
        assert!(arm.is_idle(), "not arrived after {t} s: {:?}", arm.pose());
        assert!((arm.pose().position - target.position).norm() < 5e-4);
    }

    #[test]
    fn a_move_blocked_by_the_floor_arrives_on_it() {
        let mut arm = Arm::new(Pose4::new(0.0, 0.0, 0.05, 0.0), ArmLimits::default());
        arm.move_to(Pose4::new(0.01, 0.0, 0.0, 0.0));
        for _ in 0..4000 {
            arm.step(0.0005, 0.016);
        }
        assert!(arm.is_idle(), "stopped on the clip top: {:?}", arm.pose());
        assert!((arm.pose().position.z - 0.016).abs() < 1e-9);
    }

    #[test]
    fn floor_stops_descent() {
        let mut arm = Arm::new(Pose4::new(0.0, 0.0, 0.01, 0.0), ArmLimits::default());
        arm.command_twist(Twist4::new(0.0, 0.0, -0.5, 0.0));
        for _ in 0..100 {
            arm.step(0.001, 0.002);
        }
        assert_eq!(arm.pose().position.z, 0.002);
    }
}
