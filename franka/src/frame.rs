//! The task frame in the robot's base frame, and the fingers-down tool convention.
//!
//! Tasks give poses as a position and a yaw about +z of a gripper pointing down at the table
//! (`Pose::from_xyz_yaw`); the Franka reports its flange-to-TCP orientation in its base frame,
//! where pointing down is a half turn about x.

use nalgebra::{UnitQuaternion, Vector3};
use serde::Deserialize;
use tether_skill_api::Pose;

/// Where the task frame lies in the robot's base frame.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TaskFrame {
    /// The task frame's origin in the base frame (m).
    pub origin: [f64; 3],
    /// The task frame's rotation about the base's z (degrees).
    pub yaw_deg: f64,
}

impl Default for TaskFrame {
    fn default() -> Self {
        // The paper's cell: the table's origin 0.5 m in front of the robot's base, on its
        // surface.
        Self {
            origin: [0.5, 0.0, 0.0],
            yaw_deg: 0.0,
        }
    }
}

/// The fingers-down turn between a task pose's frame and the Franka's TCP frame.
pub fn down() -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
}

impl TaskFrame {
    fn rotation(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.yaw_deg.to_radians())
    }

    /// The task frame in the base frame, as a transform.
    pub fn task_to_base(&self) -> nalgebra::Isometry3<f64> {
        nalgebra::Isometry3::from_parts(Vector3::from(self.origin).into(), self.rotation())
    }

    /// The SERL `/pose` array `[x, y, z, qx, qy, qz, qw]` (base frame) of a task-frame pose.
    pub fn to_base(&self, p: &Pose) -> [f64; 7] {
        let r = self.rotation();
        let t = r * Vector3::from(p.position) + Vector3::from(self.origin);
        let [x, y, z, w] = p.orientation;
        let q = r * UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z)) * down();
        let c = q.coords; // (i, j, k, w)
        [t.x, t.y, t.z, c[0], c[1], c[2], c[3]]
    }

    /// The task-frame pose of a SERL pose array (base frame); `None` unless it is finite with a
    /// non-zero quaternion.
    pub fn from_base(&self, a: &[f64]) -> Option<Pose> {
        if a.len() != 7 || a.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let q = nalgebra::Quaternion::new(a[6], a[3], a[4], a[5]);
        if q.norm() < 1e-6 {
            return None;
        }
        let r = self.rotation();
        let p = r.inverse() * (Vector3::new(a[0], a[1], a[2]) - Vector3::from(self.origin));
        let q = r.inverse() * UnitQuaternion::from_quaternion(q) * down().inverse();
        let c = q.coords;
        Some(Pose {
            position: [p.x, p.y, p.z],
            orientation: [c[0], c[1], c[2], c[3]],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pose_survives_the_round_trip_and_points_down_in_the_base_frame() {
        let f = TaskFrame {
            origin: [0.45, -0.1, 0.02],
            yaw_deg: 30.0,
        };
        let p = Pose::from_xyz_yaw(0.1, 0.05, 0.12, 0.4);
        let a = f.to_base(&p);
        let q = f.from_base(&a).expect("finite");
        for i in 0..3 {
            assert!((q.position[i] - p.position[i]).abs() < 1e-12, "{q:?}");
        }
        assert!(
            (q.yaw() - p.yaw()).abs() < 1e-9,
            "{} vs {}",
            q.yaw(),
            p.yaw()
        );
        // Fingers down: the tool's z axis is the base's -z.
        let r = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(a[6], a[3], a[4], a[5]));
        let z = r * Vector3::z();
        assert!((z.z + 1.0).abs() < 1e-12, "{z:?}");
        assert!(f.from_base(&[f64::NAN; 7]).is_none());
        assert!(f.from_base(&[0.0; 7]).is_none());
    }
}
