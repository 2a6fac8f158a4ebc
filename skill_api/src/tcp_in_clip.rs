//! Where the gripper is relative to a clip as the host estimates it, as the learned route's
//! head may take it (`tcp_in_clip`).
//!
//! From the wrist images alone the learned route presses where a blind teacher at the true
//! pose would not fail (docs/experiments.md, session 37: 23 of 100 three-clip trials against
//! 53): the host's clip estimate (a detector's, a few millimetres off) says where the slot is
//! before the images refine it.

use crate::types::ClipEstimate;

/// The TCP at `(x, y)` (m, base frame) with yaw `yaw` (rad) in the frame of clip `here`: x
/// along the slot, y across it, and the gripper's yaw less the slot's, wrapped to (-pi, pi].
pub fn tcp_in_clip(here: &ClipEstimate, x: f64, y: f64, yaw: f64) -> [f64; 3] {
    let (dx, dy) = (x - here.position[0], y - here.position[1]);
    let (s, c) = here.yaw.sin_cos();
    let d = yaw - here.yaw;
    let wrapped = d.sin().atan2(d.cos());
    [c * dx + s * dy, -s * dx + c * dy, wrapped]
}

/// [`tcp_in_clip`] for clip `index` of a layout whose estimates `clip` gives; None if the
/// layout has no clip `index`.
pub fn tcp_in_clip_of(
    clip: impl Fn(usize) -> Option<ClipEstimate>,
    index: usize,
    (x, y, yaw): (f64, f64, f64),
) -> Option<[f64; 3]> {
    clip(index).map(|c| tcp_in_clip(&c, x, y, yaw))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn clip(x: f64, y: f64, yaw: f64) -> ClipEstimate {
        ClipEstimate {
            position: [x, y, 0.0],
            yaw,
            marker: [0, 0, 0],
        }
    }

    #[test]
    fn measures_along_and_across_the_slot() {
        // A clip at (0.1, 0.2) whose slot runs along +y: a TCP 3 cm further along +y and 1 cm
        // toward -x is 3 cm along the slot and 1 cm to its left.
        let c = clip(0.1, 0.2, FRAC_PI_2);
        let p = tcp_in_clip(&c, 0.09, 0.23, FRAC_PI_2 + 0.1);
        assert!((p[0] - 0.03).abs() < 1e-12, "{p:?}");
        assert!((p[1] - 0.01).abs() < 1e-12, "{p:?}");
        assert!((p[2] - 0.1).abs() < 1e-12, "{p:?}");
        // The yaw difference is wrapped: a gripper turned almost a full turn is just off.
        let p = tcp_in_clip(&clip(0.0, 0.0, -PI + 0.05), 0.0, 0.0, PI - 0.05);
        assert!((p[2] + 0.1).abs() < 1e-12, "{p:?}");
        assert_eq!(tcp_in_clip_of(|_| None, 0, (0.0, 0.0, 0.0)), None);
    }
}
