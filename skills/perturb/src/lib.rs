//! `perturb`: grasp the cable at the current clip's marker and stretch it along one direction
//! to take up slack, then release (the paper's Perturb_cable).

use serde::Deserialize;
use tether_marker_detect::{grasp_at_marker, GraspOutcome, GraspParams};
use tether_skill_api::{
    export_plugin, GripperCommand, Hardware, Pose, Primitive, SkillError, Status,
};

/// Configuration (`[primitives.perturb]`).
#[derive(Debug, Clone, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// How to find and grasp the marker.
    pub grasp: GraspParams,
    /// How far to stretch (m).
    pub distance: f64,
    /// Height while stretching (m).
    pub height: f64,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            grasp: GraspParams::default(),
            distance: 0.08,
            height: 0.02,
        }
    }
}

/// The perturb primitive.
pub struct Perturb {
    config: Config,
}

impl Primitive for Perturb {
    const NAME: &'static str = "perturb";
    const DESCRIPTION: &'static str =
        "grasp at the marker, stretch the cable along one direction, release";
    type Config = Config;

    fn new(config: Config) -> Result<Self, SkillError> {
        config.grasp.check()?;
        if !(0.0..=0.3).contains(&config.distance) || !(0.0..=0.3).contains(&config.height) {
            return Err(SkillError::config(format!(
                "distance {} m and height {} m must be in 0-0.3 m",
                config.distance, config.height
            )));
        }
        Ok(Self { config })
    }

    fn tick(&mut self, hw: &mut Hardware<'_>) -> Result<Status, SkillError> {
        let (at, yaw) = match grasp_at_marker(hw, &self.config.grasp)? {
            GraspOutcome::Holding(at, yaw) => (at, yaw),
            GraspOutcome::NotSeen(why) => return Ok(Status::Failed(format!("perturb: {why}"))),
            GraspOutcome::Missed(_) => {
                return Ok(Status::Failed("perturb: missed the cable".into()))
            }
        };
        // Stretch away from the cable's routed part: from the previous clip through the grasp.
        let i = hw.current_clip();
        let from = i
            .checked_sub(1)
            .and_then(|p| hw.clip(p))
            .map(|c| c.position)
            .unwrap_or([at[0] - 1.0, at[1], at[2]]);
        let (dx, dy) = (at[0] - from[0], at[1] - from[1]);
        let n = dx.hypot(dy).max(1e-9);
        let d = self.config.distance;
        hw.move_to(Pose::from_xyz_yaw(
            at[0] + dx / n * d,
            at[1] + dy / n * d,
            self.config.height,
            yaw,
        ))?;
        hw.gripper(GripperCommand::Open)?;
        let here = hw.tcp_pose();
        hw.move_to(Pose::from_xyz_yaw(
            here.position[0],
            here.position[1],
            0.1,
            yaw,
        ))?;
        Ok(Status::Succeeded)
    }
}

export_plugin! { primitives: [Perturb], selectors: [] }
