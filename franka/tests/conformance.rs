//! The Franka backend against a fake SERL server: the grasp check, a server that is down, and
//! the faults that must stop the arm. The host's backend conformance suite runs in
//! `cameras.rs`, where the backend has cameras (from a video file).

use tether_franka::fake::{FakeSerl, Fault};
use tether_franka::frame::TaskFrame;
use tether_franka::{FrankaBackend, FrankaConfig};
use tether_runtime::backend::Backend;
use tether_skill_api::{GripperCommand, Pose};

/// A fake with the TCP 15 cm above the task frame's origin, and a backend connected to it.
fn connected() -> (FakeSerl, FrankaBackend) {
    let frame = TaskFrame::default();
    let fake = FakeSerl::start(frame.to_base(&Pose::from_xyz_yaw(0.0, 0.0, 0.15, 0.0)))
        .expect("fake server");
    let cfg = FrankaConfig {
        url: fake.url().to_string(),
        task_frame: frame,
        ..FrankaConfig::default()
    };
    let b = FrankaBackend::connect(cfg).expect("connect");
    (fake, b)
}

#[test]
fn closed_fingers_on_a_cord_hold_it_and_on_nothing_do_not() {
    for (closed_at, holds) in [(0.08, true), (0.0, false)] {
        let (fake, mut b) = connected();
        fake.set_closed_at(closed_at);
        b.command_gripper(GripperCommand::Close).expect("close");
        assert!(b.wait_motion(2.0));
        let t = b.now() + 0.3;
        b.wait_until(t);
        assert_eq!(b.holding(), holds, "closed at {closed_at}");
    }
}

#[test]
fn the_server_down_at_start_is_named() {
    let url = {
        let fake = FakeSerl::start([0.5, 0.0, 0.15, 1.0, 0.0, 0.0, 0.0]).expect("fake");
        fake.url().to_string()
    };
    let e = FrankaBackend::connect(FrankaConfig {
        url: url.clone(),
        ..FrankaConfig::default()
    })
    .err()
    .expect("nobody listens there now");
    let m = e.to_string();
    assert!(m.contains(&url) && m.contains("/getstate"), "{m}");
}

/// Each fault mid-motion stops the arm: the fake gets no pose target after it but one at the
/// measured pose, every later command is refused with the fault named.
#[test]
fn a_fault_mid_motion_stops_the_arm_and_refuses_later_commands() {
    for (fault, says) in [
        (Fault::Error500, "500"),
        (Fault::Stall, "no answer"),
        (Fault::Garbage, "malformed"),
    ] {
        let (fake, mut b) = connected();
        b.command_twist([0.05, 0.0, 0.0], 0.0).expect("twist");
        let t = b.now() + 0.3;
        b.wait_until(t);
        fake.set_fault(fault);
        let t = b.now() + 0.5;
        b.wait_until(t);
        let f = b
            .fault()
            .unwrap_or_else(|| panic!("{fault:?} went unnoticed"))
            .to_string();
        assert!(f.contains(says), "{fault:?}: {f}");
        let e = b
            .command_twist([0.05, 0.0, 0.0], 0.0)
            .expect_err("refused after a fault");
        assert!(e.message.contains("stopped after a fault"), "{e:?}");
        assert!(b
            .start_move(Pose::from_xyz_yaw(0.0, 0.0, 0.2, 0.0))
            .is_err());
        fake.set_fault(Fault::None);
        // Nothing after the fault moves the arm on: the targets it got since are holds at most
        // one period's travel from where the arm was.
        let at = fake.pose();
        let t = b.now() + 0.3;
        b.wait_until(t);
        let after = fake.pose();
        let moved = ((after[0] - at[0]).powi(2) + (after[1] - at[1]).powi(2)).sqrt();
        assert!(moved < 0.006, "{fault:?}: moved {moved} m after the fault");
        assert!(
            fake.calls().iter().filter(|c| c.route == "/pose").count() > 2,
            "the twist was streamed"
        );
    }
}
