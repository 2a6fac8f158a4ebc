//! `go_next`: release the cable (or keep it, if configured), and move the TCP near the next
//! clip with a random offset from the route start distribution.

use serde::Deserialize;
use tether_skill_api::{
    export_plugin, GripperCommand, Hardware, Pose, Primitive, SkillError, StartBox, Status,
};

/// Configuration (`[primitives.go_next]` in a task file).
#[derive(Debug, Clone, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Keep the cable in hand while moving (the paper notes its go_next did).
    pub carry_cable: bool,
    /// Centre of the start box: this far beyond the clip along its slot (m).
    pub ahead: f64,
    /// Centre of the start box: this high above the table (m).
    pub height: f64,
    /// Size of the start box (m) along the table's x, y and z axes.
    pub box_size: [f64; 3],
    /// Height to lift to before travelling (m).
    pub travel_height: f64,
}

impl Default for Config {
    fn default() -> Self {
        let start = StartBox::default();
        Self {
            carry_cable: false,
            ahead: start.ahead,
            height: start.height,
            box_size: start.size,
            travel_height: 0.12,
        }
    }
}

/// The go_next primitive.
pub struct GoNext {
    config: Config,
}

impl Primitive for GoNext {
    const NAME: &'static str = "go_next";
    const DESCRIPTION: &'static str =
        "release the cable and move near the next clip (random offset in the route start box)";
    type Config = Config;

    fn new(config: Config) -> Result<Self, SkillError> {
        if !(0.0..=0.4).contains(&config.travel_height) {
            return Err(SkillError::config(format!(
                "travel_height {} m must be in 0-0.4 m",
                config.travel_height
            ))
            .at_key("travel_height"));
        }
        Ok(Self { config })
    }

    fn tick(&mut self, hw: &mut Hardware<'_>) -> Result<Status, SkillError> {
        let c = &self.config;
        if !c.carry_cable {
            hw.gripper(GripperCommand::Open)?;
        }
        let here = hw.tcp_pose();
        hw.move_to(Pose::from_xyz_yaw(
            here.position[0],
            here.position[1],
            here.position[2].max(c.travel_height),
            here.yaw(),
        ))?;
        let next = hw.current_clip() + 1;
        let Some(clip) = hw.clip(next) else {
            return Ok(Status::Succeeded); // the last clip: release and lift is all
        };
        let start = StartBox {
            ahead: c.ahead,
            height: c.height,
            size: c.box_size,
        };
        let pose = start.sample(&clip, hw);
        hw.move_to(pose)?;
        Ok(Status::Succeeded)
    }
}

export_plugin! { primitives: [GoNext], selectors: [] }
