//! A new primitive and selectors that use it, built by the tests: proves a plugin loads from
//! --plugin-dir with no change to the runtime, and that its typed configuration is checked.

use tether_skill_api::{
    export_plugin, Decision, GripperCommand, Hardware, Primitive, Selector, SelectorView,
    SkillError, Status, Twist4,
};

/// `[primitives.wave]`: how many control periods, how fast.
#[derive(serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct WaveConfig {
    ticks: u32,
    speed: f64,
}
impl Default for WaveConfig {
    fn default() -> Self {
        Self {
            ticks: 3,
            speed: 0.02,
        }
    }
}

/// Nudges the gripper up for `ticks` control periods.
pub struct Wave {
    config: WaveConfig,
    done: u32,
}
impl Primitive for Wave {
    const NAME: &'static str = "wave";
    const DESCRIPTION: &'static str = "nudge the gripper up a few times (test plugin)";
    type Config = WaveConfig;
    fn new(config: WaveConfig) -> Result<Self, SkillError> {
        if !(0.0..=0.1).contains(&config.speed) {
            return Err(SkillError::config("speed must be in 0-0.1 m/s").at_key("speed"));
        }
        Ok(Self { config, done: 0 })
    }
    fn start(&mut self, _hw: &mut Hardware<'_>) -> Result<(), SkillError> {
        self.done = 0;
        Ok(())
    }
    fn tick(&mut self, hw: &mut Hardware<'_>) -> Result<Status, SkillError> {
        if self.done >= self.config.ticks {
            return Ok(Status::Succeeded);
        }
        self.done += 1;
        hw.send_twist(Twist4 {
            vz: self.config.speed,
            ..Twist4::default()
        })?;
        Ok(Status::Running)
    }
}

/// Runs `wave` twice, then finishes.
pub struct WaveTwice;
impl Selector for WaveTwice {
    const NAME: &'static str = "wave_twice";
    const DESCRIPTION: &'static str = "run wave twice, then finish (test plugin)";
    type Config = ();
    fn new(_: ()) -> Result<Self, SkillError> {
        Ok(WaveTwice)
    }
    fn decide(
        &mut self,
        view: &SelectorView<'_>,
        _hw: &mut Hardware<'_>,
    ) -> Result<Decision, SkillError> {
        Ok(if view.history().filter(|p| *p == "wave").count() < 2 {
            Decision::Run("wave".into())
        } else {
            Decision::Finish
        })
    }
}

/// Acts directly (a slow climb, fingers open) for 20 decisions, then finishes: a flat policy.
pub struct ActTwenty(u32);
impl Selector for ActTwenty {
    const NAME: &'static str = "act_twenty";
    const DESCRIPTION: &'static str =
        "act directly for 20 control periods, then finish (test plugin)";
    type Config = ();
    fn new(_: ()) -> Result<Self, SkillError> {
        Ok(ActTwenty(0))
    }
    fn reset(&mut self, _task: &tether_skill_api::TaskInfo) -> Result<(), SkillError> {
        self.0 = 0;
        Ok(())
    }
    fn decide(
        &mut self,
        _view: &SelectorView<'_>,
        _hw: &mut Hardware<'_>,
    ) -> Result<Decision, SkillError> {
        self.0 += 1;
        Ok(if self.0 <= 20 {
            Decision::Act(
                Twist4 {
                    vz: 0.01,
                    ..Twist4::default()
                },
                GripperCommand::Open,
            )
        } else {
            Decision::Finish
        })
    }
}

export_plugin! { primitives: [Wave], selectors: [WaveTwice, ActTwenty] }

#[cfg(test)]
mod tests {
    use super::*;
    use tether_skill_api::testing::{check_selector, FakeHardware};

    #[test]
    fn wave_climbs_for_its_ticks_and_the_selectors_conform() {
        let mut hw = FakeHardware::default();
        assert_eq!(hw.run::<Wave>("ticks = 2", 10), Ok(Status::Succeeded));
        assert_eq!(hw.commands.len(), 2);
        assert!(hw.run::<Wave>("speed = 5.0", 10).is_err());
        check_selector::<WaveTwice>("").expect("conforms");
        check_selector::<ActTwenty>("").expect("conforms");
    }
}
