//! The backend conformance suite: what the host relies on from every backend, checked the
//! same way for the simulator, the null backend and any real arm. `backend_conformance!`
//! expands to one test per check; each check is also a plain function for other harnesses.

use tether_skill_api::host::HostHardware;
use tether_skill_api::{GripperCommand, Pose, Twist4};

use crate::backend::Backend;
use crate::context::HostContext;
use crate::task::Task;

/// A fresh backend for one check.
pub type Factory<'a> = &'a mut dyn FnMut() -> Box<dyn Backend>;

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// The TCP pose is finite with a unit quaternion.
pub fn pose_is_finite(make: Factory<'_>) {
    let b = make();
    let p = b.tcp_pose();
    assert!(p.position.iter().all(|v| v.is_finite()), "{p:?}");
    let n: f64 = p.orientation.iter().map(|q| q * q).sum::<f64>().sqrt();
    assert!((n - 1.0).abs() < 1e-6, "quaternion norm {n}");
}

/// `wait_until` returns at its deadline, and at once for one in the past.
pub fn clock_reaches_the_deadline(make: Factory<'_>) {
    let mut b = make();
    let t0 = b.now();
    b.wait_until(t0 + 0.2);
    let t1 = b.now();
    assert!(
        t1 >= t0 + 0.2 - 1e-3 && t1 < t0 + 0.25,
        "waited {t0} -> {t1}"
    );
    b.wait_until(t0);
    assert!(b.now() - t1 < 0.01, "a deadline in the past must not wait");
}

/// A base-frame twist held for one control period moves the TCP its way, about v x dt.
pub fn a_twist_moves_the_tcp_its_way(make: Factory<'_>) {
    let mut b = make();
    let p0 = b.tcp_pose().position;
    b.command_twist([0.05, 0.0, 0.0], 0.0).expect("twist");
    let t = b.now() + 0.4;
    b.wait_until(t);
    let p1 = b.tcp_pose().position;
    let dx = p1[0] - p0[0];
    assert!(
        (0.01..=0.03).contains(&dx),
        "moved {dx} m along x in 0.4 s at 5 cm/s"
    );
    assert!(
        (p1[1] - p0[1]).abs() < 0.002 && (p1[2] - p0[2]).abs() < 0.002,
        "{p0:?} -> {p1:?}"
    );
}

/// `stop` brings the arm to rest, and it stays where it stopped.
pub fn stop_brings_the_arm_to_rest(make: Factory<'_>) {
    let mut b = make();
    b.command_twist([0.0, 0.05, 0.0], 0.0).expect("twist");
    let t = b.now() + 0.2;
    b.wait_until(t);
    b.stop();
    assert!(b.tcp_speed() < 1e-3, "speed {} after stop", b.tcp_speed());
    let p = b.tcp_pose().position;
    let t = b.now() + 0.3;
    b.wait_until(t);
    assert!(dist(p, b.tcp_pose().position) < 1e-3, "drifted after stop");
}

/// A started move arrives at its target and reports done.
pub fn a_move_arrives(make: Factory<'_>) {
    let mut b = make();
    let p = b.tcp_pose();
    let target = Pose::from_xyz_yaw(
        p.position[0] + 0.03,
        p.position[1] - 0.02,
        p.position[2] + 0.01,
        p.yaw() + 0.1,
    );
    b.start_move(target).expect("move");
    assert!(b.wait_motion(5.0), "the move did not finish in 5 s");
    assert!(b.motion_done());
    let e = dist(b.tcp_pose().position, target.position);
    assert!(e < 0.002, "arrived {e} m from the target");
}

/// Gripper commands complete.
pub fn gripper_commands_complete(make: Factory<'_>) {
    let mut b = make();
    for c in [GripperCommand::Close, GripperCommand::Open] {
        b.command_gripper(c).expect("gripper");
        assert!(b.wait_motion(2.0), "{c:?} did not finish in 2 s");
    }
}

/// Every camera captures an RGB8 image of its calibrated size; an unknown camera is an error.
pub fn cameras_capture_at_their_calibrated_size(make: Factory<'_>) {
    let mut b = make();
    let cams = b.cameras();
    assert!(!cams.is_empty(), "a backend has at least one camera");
    for c in cams {
        let cal = b.calibration(&c).expect("calibration");
        assert!(
            cal.intrinsics.iter().all(|v| v.is_finite() && *v > 0.0),
            "{cal:?}"
        );
        let img = b.capture(&c).expect("capture");
        assert_eq!([img.width, img.height], cal.size, "{c}");
        assert_eq!(img.data.len(), (img.width * img.height * 3) as usize, "{c}");
    }
    assert!(b.capture("no_such_camera").is_err());
    assert!(b.calibration("no_such_camera").is_err());
}

/// Through the host, every camera's frames are numbered from 1 and stamped with the time
/// on the backend's clock they were captured at.
pub fn frames_are_numbered_and_stamped(make: Factory<'_>, task: &Task) {
    use tether_skill_api::host::HostHardware;
    let mut ctx = HostContext::new(make(), task, 0);
    let cams = ctx.backend().cameras();
    let cam = cams.first().expect("a backend has at least one camera");
    let t0 = ctx.now();
    let first = ctx.capture(cam).expect("capture");
    ctx.wait_until(t0 + 0.4);
    let second = ctx.capture(cam).expect("capture");
    assert_eq!((first.frame_id, second.frame_id), (1, 2));
    assert!((first.time - t0).abs() < 0.05, "{} at {t0}", first.time);
    assert!(
        second.time >= t0 + 0.4 - 1e-6 && second.time < t0 + 0.6,
        "captured at {}, the clock at {}",
        second.time,
        ctx.now()
    );
}

/// The host's safety layer over this backend: NaN, out-of-range and out-of-box commands are
/// refused (and counted), the arm stopped; a normal twist passes.
pub fn the_host_refuses_unsafe_commands(make: Factory<'_>, task: &Task) {
    let mut ctx = HostContext::new(make(), task, 0);
    let nan = Twist4 {
        vx: f64::NAN,
        ..Twist4::default()
    };
    assert!(ctx.send_twist(nan).is_err());
    let fast = Twist4 {
        vz: 100.0,
        ..Twist4::default()
    };
    assert!(ctx.send_twist(fast).is_err());
    let far = Pose::from_xyz_yaw(5.0, 0.0, 0.1, 0.0);
    assert!(ctx.move_to(far).is_err());
    assert_eq!(ctx.refusals(), 3);
    assert!(ctx.tcp_speed() < 1e-3, "the arm is stopped after a refusal");
    let slow = Twist4 {
        vz: 0.01,
        ..Twist4::default()
    };
    assert!(ctx.send_twist(slow).is_ok());
    assert_eq!(ctx.refusals(), 3);
}

/// Expands to a test module running every conformance check against the backends made by
/// `$make` (an expression of type `FnMut() -> Box<dyn Backend>`), with `$task` (a `Task`)
/// for the host-side checks.
#[macro_export]
macro_rules! backend_conformance {
    ($name:ident, $make:expr, $task:expr) => {
        mod $name {
            #[allow(unused_imports)]
            use super::*;
            use $crate::conformance as c;

            #[test]
            fn pose_is_finite() {
                c::pose_is_finite(&mut $make);
            }
            #[test]
            fn clock_reaches_the_deadline() {
                c::clock_reaches_the_deadline(&mut $make);
            }
            #[test]
            fn a_twist_moves_the_tcp_its_way() {
                c::a_twist_moves_the_tcp_its_way(&mut $make);
            }
            #[test]
            fn stop_brings_the_arm_to_rest() {
                c::stop_brings_the_arm_to_rest(&mut $make);
            }
            #[test]
            fn a_move_arrives() {
                c::a_move_arrives(&mut $make);
            }
            #[test]
            fn gripper_commands_complete() {
                c::gripper_commands_complete(&mut $make);
            }
            #[test]
            fn cameras_capture_at_their_calibrated_size() {
                c::cameras_capture_at_their_calibrated_size(&mut $make);
            }
            #[test]
            fn frames_are_numbered_and_stamped() {
                c::frames_are_numbered_and_stamped(&mut $make, &$task);
            }
            #[test]
            fn the_host_refuses_unsafe_commands() {
                c::the_host_refuses_unsafe_commands(&mut $make, &$task);
            }
        }
    };
}

#[cfg(test)]
mod tests {
    use crate::backend::Backend;
    use crate::backends::NullBackend;

    fn null() -> Box<dyn Backend> {
        Box::new(NullBackend::default())
    }

    crate::backend_conformance!(null_backend, null, crate::testing::point_task(1, "none"));
}
