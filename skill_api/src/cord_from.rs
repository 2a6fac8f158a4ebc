//! The way the cord comes into a clip, as the learned route's head takes it (`cord_from`).
//!
//! Where the cord crosses a later clip's slot decides the side a demonstrator hooks it from,
//! and from the wrist images alone the learned route reads that side little better than
//! chance (docs/experiments.md, sessions 27-33). The cord comes from the clip routed before
//! (fixed there), so the task's clip layout says from which side it runs in.

use crate::types::ClipEstimate;

/// The unit vector from clip `here` toward the clip routed before it (`before`; for the first
/// clip, toward -x of the table, where the cord's fixed end lies by default), in the gripper
/// frame of a TCP at yaw `tcp_yaw` (rad): x forward, y to the left.
pub fn cord_from(here: &ClipEstimate, before: Option<&ClipEstimate>, tcp_yaw: f64) -> [f64; 2] {
    let (dx, dy) = before.map_or((-1.0, 0.0), |b| {
        (
            b.position[0] - here.position[0],
            b.position[1] - here.position[1],
        )
    });
    let n = dx.hypot(dy);
    let (dx, dy) = if n > 1e-9 {
        (dx / n, dy / n)
    } else {
        (-1.0, 0.0)
    };
    let (s, c) = tcp_yaw.sin_cos();
    [c * dx + s * dy, -s * dx + c * dy]
}

/// [`cord_from`] for clip `index` of a layout whose estimates `clip` gives (the clip before it
/// is `index - 1`); None if the layout has no clip `index`.
pub fn cord_from_clip(
    clip: impl Fn(usize) -> Option<ClipEstimate>,
    index: usize,
    tcp_yaw: f64,
) -> Option<[f64; 2]> {
    let here = clip(index)?;
    let before = index.checked_sub(1).and_then(&clip);
    Some(cord_from(&here, before.as_ref(), tcp_yaw))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn clip(x: f64, y: f64) -> ClipEstimate {
        ClipEstimate {
            position: [x, y, 0.0],
            yaw: 0.0,
            marker: [0, 0, 0],
        }
    }

    #[test]
    fn points_back_along_the_row_in_the_gripper_frame() {
        let here = clip(0.1, 0.0);
        // The clip before straight behind: -x in a gripper facing +x.
        let v = cord_from(&here, Some(&clip(0.0, 0.0)), 0.0);
        assert!((v[0] + 1.0).abs() < 1e-12 && v[1].abs() < 1e-12, "{v:?}");
        // The same clip before, the gripper turned 90 degrees left (facing +y): -x of the
        // table is on its left.
        let v = cord_from(&here, Some(&clip(0.0, 0.0)), std::f64::consts::FRAC_PI_2);
        assert!(v[0].abs() < 1e-12 && (v[1] - 1.0).abs() < 1e-12, "{v:?}");
        // A clip before to the left (+y) and behind: the vector has a positive y, unit length.
        let v = cord_from(&here, Some(&clip(0.0, 0.1)), 0.0);
        assert!(v[1] > 0.7 && v[0] < -0.7 && ((v[0].hypot(v[1])) - 1.0).abs() < 1e-12);
        // The first clip: toward the fixed end, -x of the table.
        assert_eq!(cord_from(&here, None, 0.0), [-1.0, 0.0]);
        // Two clips at one spot (a malformed layout) give the first clip's answer, not NaN.
        assert_eq!(cord_from(&here, Some(&here), 0.0), [-1.0, 0.0]);
    }
}
