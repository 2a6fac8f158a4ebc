//! `pickup`: grasp the cable at the current clip's coloured marker, found by thresholding the
//! top camera image (OpenCV, HSV) and ray-cast onto the table through the camera's
//! calibration at a fixed height. Images only, never the simulator's truth.

use serde::Deserialize;
use tether_marker_detect::{grasp_at_marker, GraspOutcome, GraspParams};
use tether_skill_api::{export_plugin, Hardware, Pose, Primitive, SkillError, StartBox, Status};

/// Configuration (`[primitives.pickup]`).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// How to find and grasp the marker.
    pub grasp: GraspParams,
    /// Height to lift the cable to after grasping (m).
    pub lift: f64,
    /// Then carry it to a start drawn from the route start box of the current clip (where the
    /// learned route's demonstrations start), instead of leaving it over the marker.
    pub carry_to_route_start: bool,
}

/// The pickup primitive (one tick: the whole scripted motion).
pub struct Pickup {
    config: Config,
}

impl Pickup {
    /// From the task file's table.
    pub fn create(toml_text: &str) -> Result<Self, SkillError> {
        let mut config: Config =
            toml::from_str(toml_text).map_err(|e| SkillError::config(format!("pickup: {e}")))?;
        if config.lift == 0.0 {
            config.lift = 0.05;
        }
        Ok(Self { config })
    }
}

impl Primitive for Pickup {
    fn tick(&mut self, hw: &mut Hardware<'_>) -> Result<Status, SkillError> {
        Ok(match grasp_at_marker(hw, &self.config.grasp)? {
            GraspOutcome::Holding(at, yaw) => {
                hw.move_to(Pose::from_xyz_yaw(at[0], at[1], self.config.lift, yaw))?;
                if self.config.carry_to_route_start {
                    if let Some(clip) = hw.clip(hw.current_clip()) {
                        let start = StartBox::default().sample(&clip, hw);
                        hw.move_to(start)?;
                    }
                }
                Status::Succeeded
            }
            GraspOutcome::NotSeen(why) => Status::Failed(format!("pickup: {why}")),
            GraspOutcome::Missed(at) => Status::Failed(format!(
                "pickup: missed the cable at ({:.3}, {:.3})",
                at[0], at[1]
            )),
        })
    }
}

export_plugin! {
    primitives: ["pickup": "grasp the cable at the current clip's marker seen by the top camera" => Pickup::create],
    selectors: [],
}
