//! The smallest useful primitive with a validated configuration (the size check since ABI 0.2).
use tether_skill_api::{export_plugin, Hardware, Primitive, SkillError, Status, Twist4};

#[derive(serde::Deserialize, schemars::JsonSchema, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Config { amplitude: f64, ticks: u32 }

/// Wiggles the gripper sideways for `ticks` control periods.
pub struct Wiggle(Config, u32);
impl Primitive for Wiggle {
    const NAME: &'static str = "wiggle";
    const DESCRIPTION: &'static str = "wiggle the gripper sideways (test plugin)";
    type Config = Config;
    fn new(c: Config) -> Result<Self, SkillError> {
        let ok = (0.0..=0.05).contains(&c.amplitude);
        ok.then_some(Self(c, 0)).ok_or(SkillError::config("amplitude: 0-0.05 m/s").at_key("amplitude"))
    }
    fn tick(&mut self, hw: &mut Hardware<'_>) -> Result<Status, SkillError> {
        self.1 += 1;
        let vy = if self.1 % 2 == 0 { self.0.amplitude } else { -self.0.amplitude };
        hw.send_twist(Twist4 { vy, ..Twist4::default() })?;
        Ok(if self.1 >= self.0.ticks { Status::Succeeded } else { Status::Running })
    }
}
export_plugin! { primitives: [Wiggle], selectors: [] }
