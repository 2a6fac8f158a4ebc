//! The route start distribution around a clip: where the route policy's demonstrations start
//! (the collector draws from it) and where the primitives that hand over to `route` put the
//! gripper (pickup, go_next). One definition for both, so training and deployment agree.

use crate::{ClipEstimate, Hardware, Pose};

/// A box of start positions around a clip: centred `ahead` beyond the clip along its slot and
/// `height` above the table, `size` long along the table's x, y and z axes (the paper's "10cm
/// by 10cm by 2cm in the x, y, and z direction, centered 10cm above and 5cm in front of the
/// clip"), fingers along the slot.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct StartBox {
    /// Centre's distance beyond the clip along its slot (m).
    pub ahead: f64,
    /// Centre's height above the table (m).
    pub height: f64,
    /// Edge lengths along the table's x, y and z axes (m).
    pub size: [f64; 3],
}

impl Default for StartBox {
    /// The paper's: 10 x 10 x 2 cm, 5 cm beyond and 10 cm above the clip.
    fn default() -> Self {
        Self {
            ahead: 0.05,
            height: 0.10,
            size: [0.10, 0.10, 0.02],
        }
    }
}

impl StartBox {
    /// The point `offset` (m, table axes) from the box's centre, for a clip at `(x, y)` with
    /// slot yaw `yaw` (rad).
    pub fn point(&self, x: f64, y: f64, yaw: f64, offset: [f64; 3]) -> [f64; 3] {
        let (s, c) = yaw.sin_cos();
        [
            x + c * self.ahead + offset[0],
            y + s * self.ahead + offset[1],
            self.height + offset[2],
        ]
    }

    /// Half the edge lengths: offsets from the centre lie within plus or minus these (m).
    pub fn half_size(&self) -> [f64; 3] {
        self.size.map(|s| s / 2.0)
    }

    /// The box's centre around `clip`, fingers along its slot.
    pub fn centre(&self, clip: &ClipEstimate) -> Pose {
        let p = self.point(clip.position[0], clip.position[1], clip.yaw, [0.0; 3]);
        Pose::from_xyz_yaw(p[0], p[1], p[2], clip.yaw)
    }

    /// Whether `position` lies in the box around `clip`, each table axis widened by `margin`
    /// (m) on both sides.
    pub fn contains(&self, clip: &ClipEstimate, position: [f64; 3], margin: f64) -> bool {
        let c = self.point(clip.position[0], clip.position[1], clip.yaw, [0.0; 3]);
        let h = self.half_size();
        (0..3).all(|k| (position[k] - c[k]).abs() <= h[k] + margin)
    }

    /// Refuses a box no route start can mean (the `start_box` of primitive `owner`), naming
    /// the key.
    pub fn check(&self, owner: &str) -> Result<(), crate::SkillError> {
        if !(0.0..=0.2).contains(&self.ahead)
            || !(0.02..=0.3).contains(&self.height)
            || self.size.iter().any(|s| !(0.0..=0.2).contains(s))
        {
            return Err(crate::SkillError::config(format!(
                "{owner}: start_box {self:?} must lie 0-0.2 m ahead of the clip, 0.02-0.3 m high, \
                 each edge 0-0.2 m"
            ))
            .at_key("start_box"));
        }
        Ok(())
    }

    /// A pose drawn uniformly from the box around `clip`, from the host's seeded generator.
    pub fn sample(&self, clip: &ClipEstimate, hw: &mut Hardware<'_>) -> Pose {
        let offset = self.size.map(|s| (hw.random_unit() - 0.5) * s);
        let p = self.point(clip.position[0], clip.position[1], clip.yaw, offset);
        Pose::from_xyz_yaw(p[0], p[1], p[2], clip.yaw)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_box_is_beyond_the_clip_along_its_slot_and_axis_aligned_on_the_table() {
        let b = StartBox::default();
        let yaw = 30f64.to_radians();
        let c = b.point(0.1, 0.2, yaw, [0.0; 3]);
        assert!((c[0] - (0.1 + 0.05 * yaw.cos())).abs() < 1e-12);
        assert!((c[1] - (0.2 + 0.05 * yaw.sin())).abs() < 1e-12);
        assert!((c[2] - 0.10).abs() < 1e-12);
        // An offset along the table's x moves along x whatever the clip's yaw.
        let p = b.point(0.1, 0.2, yaw, [0.05, 0.0, 0.0]);
        assert!((p[0] - c[0] - 0.05).abs() < 1e-12 && (p[1] - c[1]).abs() < 1e-12);
        assert_eq!(b.half_size(), [0.05, 0.05, 0.01]);
    }

    #[test]
    fn a_point_is_in_the_box_around_its_clip_within_the_margin() {
        let b = StartBox {
            size: [0.02, 0.02, 0.01],
            ..StartBox::default()
        };
        let clip = ClipEstimate {
            position: [0.1, 0.0, 0.0],
            yaw: std::f64::consts::FRAC_PI_2,
            marker: [0, 0, 0],
        };
        // Turned 90 degrees: the box is 5 cm along +y of the table from the clip.
        assert!(b.contains(&clip, [0.1, 0.05, 0.1], 0.0));
        assert!(b.contains(&clip, [0.109, 0.059, 0.104], 0.0));
        assert!(!b.contains(&clip, [0.15, 0.0, 0.1], 0.0));
        assert!(!b.contains(&clip, [0.1, 0.05, 0.003], 0.01));
        assert!(b.contains(&clip, [0.118, 0.05, 0.1], 0.01));
        assert!(b.check("route").is_ok());
        let e = StartBox { ahead: -0.1, ..b }
            .check("route")
            .expect_err("behind the clip");
        assert!(
            e.to_string().contains("route") && e.to_string().contains("start_box"),
            "{e}"
        );
    }
}
