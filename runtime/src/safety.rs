//! Safety limits, enforced by the host on every command: frame mapping, NaN and range checks,
//! speed clamp, workspace box. Never trusted to plugins.

use nalgebra::{Isometry3, Matrix3, Matrix6, Vector3, Vector6};

use crate::task::{Limits, Workspace};

/// A 6-D twist (angular, linear) expressed in some frame.
pub type Twist6 = Vector6<f64>;

/// The 6x6 adjoint of a rigid transform T = (R, p): maps a twist (w, v) in the child frame to
/// the parent frame, (R w, [p]x R w + R v).
pub fn adjoint(t: &Isometry3<f64>) -> Matrix6<f64> {
    let r = t.rotation.to_rotation_matrix().into_inner();
    let p = t.translation.vector;
    let px = Matrix3::new(0.0, -p.z, p.y, p.z, 0.0, -p.x, -p.y, p.x, 0.0);
    let mut ad = Matrix6::zeros();
    ad.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    ad.fixed_view_mut::<3, 3>(3, 0).copy_from(&(px * r));
    ad.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
    ad
}

/// Maps a gripper-frame 4-D twist (vx, vy, vz, wz) to the TCP point's velocity and yaw rate in
/// the base frame, through the adjoint of the TCP pose (paper, appendix A).
pub fn gripper_to_base(tcp: &Isometry3<f64>, v: [f64; 4]) -> ([f64; 3], f64) {
    let g = Twist6::new(0.0, 0.0, v[3], v[0], v[1], v[2]);
    let s = adjoint(tcp) * g; // spatial twist: angular, and linear velocity of the point at the base origin
    let w = Vector3::new(s[0], s[1], s[2]);
    let v_origin = Vector3::new(s[3], s[4], s[5]);
    let v_tcp = v_origin + w.cross(&tcp.translation.vector); // the same motion seen at the TCP
    ([v_tcp.x, v_tcp.y, v_tcp.z], w.z)
}

/// The inverse of [`gripper_to_base`]: the gripper-frame 4-D twist (vx, vy, vz, wz) that moves
/// the TCP at `linear` (base frame, m/s) and turns it at `yaw_rate` (rad/s).
pub fn base_to_gripper(tcp: &Isometry3<f64>, linear: [f64; 3], yaw_rate: f64) -> [f64; 4] {
    // The TCP point's velocity is the gripper-frame one rotated into the base frame, and the
    // yaw rate is the same in both (the tool's z stays vertical): undo the rotation.
    let v = tcp.rotation.inverse() * Vector3::new(linear[0], linear[1], linear[2]);
    [v.x, v.y, v.z, yaw_rate]
}

/// Why a command was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refused {
    /// A component is NaN or infinite.
    #[error("non-finite command {0:?}: rejected, arm stopped")]
    NonFinite(Vec<f64>),
    /// Far outside the limits: a bug, not a request to go fast.
    #[error("command {speed:.3} exceeds {factor} x the limit {limit:.3}: rejected as out of range, arm stopped")]
    OutOfRange {
        /// Requested magnitude.
        speed: f64,
        /// The limit.
        limit: f64,
        /// The rejection factor.
        factor: f64,
    },
    /// A target pose outside the workspace box.
    #[error("target {0:?} is outside the workspace box: rejected")]
    OutsideWorkspace([f64; 3]),
}

/// A base-frame command after the checks: possibly clamped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Checked {
    /// TCP linear velocity (m/s).
    pub linear: [f64; 3],
    /// Yaw rate (rad/s).
    pub yaw_rate: f64,
    /// Whether the speed clamp or the box changed it.
    pub clamped: bool,
}

/// The fastest speed toward a wall `distance` away that still stops at it: held for `dt`,
/// then braked at `decel` (solves v dt + v^2 / 2a = d).
pub fn stopping_speed(distance: f64, dt: f64, decel: f64) -> f64 {
    let d = distance.max(0.0);
    decel * (-dt + (dt * dt + 2.0 * d / decel).sqrt())
}

/// Checks and limits a base-frame twist for one control period `dt` starting at `position`,
/// for an arm that brakes at `decel` (m/s^2): the TCP must be able to stop inside the box.
pub fn check_twist(
    linear: [f64; 3],
    yaw_rate: f64,
    position: [f64; 3],
    dt: f64,
    decel: f64,
    limits: &Limits,
    ws: &Workspace,
) -> Result<Checked, Refused> {
    let all = [linear[0], linear[1], linear[2], yaw_rate];
    if all.iter().any(|v| !v.is_finite()) {
        return Err(Refused::NonFinite(all.to_vec()));
    }
    let mut v = Vector3::from(linear);
    let speed = v.norm();
    if speed > limits.reject_factor * limits.max_speed {
        return Err(Refused::OutOfRange {
            speed,
            limit: limits.max_speed,
            factor: limits.reject_factor,
        });
    }
    if yaw_rate.abs() > limits.reject_factor * limits.max_yaw_rate {
        return Err(Refused::OutOfRange {
            speed: yaw_rate.abs(),
            limit: limits.max_yaw_rate,
            factor: limits.reject_factor,
        });
    }
    let mut clamped = false;
    if speed > limits.max_speed {
        v *= limits.max_speed / speed;
        clamped = true;
    }
    let w = yaw_rate.clamp(-limits.max_yaw_rate, limits.max_yaw_rate);
    clamped |= w != yaw_rate;
    // Keep the TCP inside the box over the control period and the braking after it: a TCP
    // cut only to reach the wall at the end of the period overshoots it by v^2 / 2a.
    for k in 0..3 {
        let room = if v[k] > 0.0 {
            ws.max[k] - position[k]
        } else {
            position[k] - ws.min[k]
        };
        let allowed = stopping_speed(room, dt, decel);
        if v[k].abs() > allowed {
            v[k] = allowed.copysign(v[k]);
            clamped = true;
        }
    }
    Ok(Checked {
        linear: [v.x, v.y, v.z],
        yaw_rate: w,
        clamped,
    })
}

/// Checks a move target against the workspace box.
pub fn check_target(position: [f64; 3], ws: &Workspace) -> Result<(), Refused> {
    if position.iter().any(|v| !v.is_finite()) {
        return Err(Refused::NonFinite(position.to_vec()));
    }
    if (0..3).any(|k| position[k] < ws.min[k] || position[k] > ws.max[k]) {
        return Err(Refused::OutsideWorkspace(position));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn tcp(x: f64, y: f64, z: f64, yaw_deg: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_deg.to_radians()),
        )
    }

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        (0..3).all(|k| (a[k] - b[k]).abs() < 1e-12)
    }

    /// Hand-worked: gripper yawed 90 degrees, so its +x is the base's +y.
    #[test]
    fn forward_in_a_yawed_gripper_is_sideways_in_the_base() {
        let (v, w) = gripper_to_base(&tcp(0.3, -0.2, 0.1, 90.0), [0.1, 0.0, 0.0, 0.0]);
        assert!(close(v, [0.0, 0.1, 0.0]), "{v:?}");
        assert_eq!(w, 0.0);
        let (v, _) = gripper_to_base(&tcp(0.0, 0.0, 0.1, 90.0), [0.0, 0.1, 0.0, 0.0]);
        assert!(close(v, [-0.1, 0.0, 0.0]), "{v:?}");
    }

    /// Hand-worked: a pure yaw rate about the TCP does not move the TCP point, though the
    /// spatial twist at the base origin has a linear part -p x w.
    #[test]
    fn pure_rotation_about_the_tcp_leaves_it_in_place() {
        let t = tcp(1.0, 0.0, 0.0, 0.0);
        let s = adjoint(&t) * Twist6::new(0.0, 0.0, 1.0, 0.0, 0.0, 0.0);
        assert!(
            (s - Twist6::new(0.0, 0.0, 1.0, 0.0, -1.0, 0.0)).norm() < 1e-12,
            "[p]x R w = (1,0,0) x (0,0,1) = (0,-1,0): {s}"
        );
        let (v, w) = gripper_to_base(&t, [0.0, 0.0, 0.0, 1.0]);
        assert!(close(v, [0.0, 0.0, 0.0]) && w == 1.0, "{v:?} {w}");
    }

    #[test]
    fn base_to_gripper_undoes_gripper_to_base() {
        for (yaw, g) in [
            (0.0, [0.1, 0.0, 0.0, 0.0]),
            (37.0, [0.02, -0.03, 0.01, 0.4]),
            (-120.0, [0.0, 0.05, -0.02, -0.3]),
        ] {
            let t = tcp(0.2, -0.1, 0.15, yaw);
            let (v, w) = gripper_to_base(&t, g);
            let back = base_to_gripper(&t, v, w);
            assert!(
                (0..4).all(|k| (back[k] - g[k]).abs() < 1e-12),
                "yaw {yaw}: {back:?} != {g:?}"
            );
        }
        // Hand-worked: base +y is the 90-degree gripper's +x.
        let g = base_to_gripper(&tcp(0.0, 0.0, 0.1, 90.0), [0.0, 0.1, 0.0], 0.0);
        assert!(close([g[0], g[1], g[2]], [0.1, 0.0, 0.0]), "{g:?}");
    }

    #[test]
    fn down_stays_down_for_any_yaw() {
        for yaw in [0.0, 37.0, 180.0, -120.0] {
            let (v, _) = gripper_to_base(&tcp(0.2, 0.1, 0.3, yaw), [0.0, 0.0, -0.05, 0.0]);
            assert!(close(v, [0.0, 0.0, -0.05]), "yaw {yaw}: {v:?}");
        }
    }

    #[test]
    fn unsafe_commands_are_rejected_or_clamped() {
        let (l, ws) = (Limits::default(), Workspace::default());
        assert!(matches!(
            check_twist(
                [f64::NAN, 0.0, 0.0],
                0.0,
                [0.0, 0.0, 0.1],
                0.2,
                2.0,
                &l,
                &ws
            ),
            Err(Refused::NonFinite(_))
        ));
        assert!(matches!(
            check_twist([10.0, 0.0, 0.0], 0.0, [0.0, 0.0, 0.1], 0.2, 2.0, &l, &ws),
            Err(Refused::OutOfRange { .. })
        ));
        let c = check_twist([0.3, 0.4, 0.0], 5.0, [0.0, 0.0, 0.1], 0.2, 2.0, &l, &ws)
            .expect("clamped, not refused");
        assert!(
            c.clamped
                && ((c.linear[0].hypot(c.linear[1])) - l.max_speed).abs() < 1e-12
                && c.yaw_rate == l.max_yaw_rate
        );
        // At the box's top, an upward command is cut so that holding it for the period and
        // braking at 2 m/s^2 ends at the wall: v 0.2 + v^2 / 4 = 0.01.
        let c = check_twist(
            [0.0, 0.0, 0.2],
            0.0,
            [0.0, 0.0, ws.max[2] - 0.01],
            0.2,
            2.0,
            &l,
            &ws,
        )
        .expect("ok");
        let v = c.linear[2];
        assert!((v * 0.2 + v * v / 4.0 - 0.01).abs() < 1e-12, "{c:?}");
        // Moving away from a wall is never cut.
        let c = check_twist(
            [0.0, 0.0, -0.2],
            0.0,
            [0.0, 0.0, ws.max[2]],
            0.2,
            2.0,
            &l,
            &ws,
        )
        .expect("ok");
        assert_eq!(c.linear[2], -0.2);
        assert!(
            check_target([0.0, 0.0, 1.0], &ws).is_err()
                && check_target([0.0, 0.0, 0.1], &ws).is_ok()
        );
    }
}
