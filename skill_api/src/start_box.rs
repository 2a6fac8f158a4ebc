//! The route start distribution around a clip, shared by the primitives that put the gripper
//! where the route policy was trained to start.

use crate::{ClipEstimate, Hardware, Pose};

/// A box of start positions in a clip's frame: centred `ahead` beyond the clip along its slot
/// and `height` above the table, `size` wide (x along the slot, y across, z), fingers along
/// the slot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StartBox {
    /// Centre's distance beyond the clip along its slot (m).
    pub ahead: f64,
    /// Centre's height above the table (m).
    pub height: f64,
    /// Edge lengths (m): along the slot, across it, up.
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
    /// A pose drawn uniformly from the box around `clip`, from the host's seeded generator.
    pub fn sample(&self, clip: &ClipEstimate, hw: &mut Hardware<'_>) -> Pose {
        let dx = self.ahead + (hw.random_unit() - 0.5) * self.size[0];
        let dy = (hw.random_unit() - 0.5) * self.size[1];
        let dz = (hw.random_unit() - 0.5) * self.size[2];
        let (s, c) = clip.yaw.sin_cos();
        Pose::from_xyz_yaw(
            clip.position[0] + c * dx - s * dy,
            clip.position[1] + s * dx + c * dy,
            self.height + dz,
            clip.yaw,
        )
    }
}
