//! A new primitive and a selector that uses it, built by the tests: proves a plugin loads
//! from --plugin-dir with no change to the runtime.

use tether_skill_api::{
    export_plugin, Decision, GripperCommand, Hardware, Primitive, Selector, SelectorView,
    SkillError, Status, Twist4,
};

/// Nudges the gripper up for `ticks` control steps.
struct Wave {
    ticks: u32,
    done: u32,
}

impl Primitive for Wave {
    fn tick(&mut self, hw: &mut Hardware<'_>) -> Result<Status, SkillError> {
        if self.done >= self.ticks {
            return Ok(Status::Succeeded);
        }
        self.done += 1;
        hw.send_twist(Twist4 {
            vz: 0.02,
            ..Twist4::default()
        })?;
        Ok(Status::Running)
    }
}

fn wave(config: &str) -> Result<Wave, SkillError> {
    let ticks = config
        .lines()
        .find_map(|l| l.strip_prefix("ticks = "))
        .map(|v| {
            v.trim()
                .parse::<u32>()
                .map_err(|e| SkillError::config(format!("wave: ticks: {e}")))
        })
        .transpose()?
        .unwrap_or(3);
    Ok(Wave { ticks, done: 0 })
}

/// Runs `wave` twice, then finishes.
struct WaveTwice;

impl Selector for WaveTwice {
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
struct ActTwenty(u32);

impl Selector for ActTwenty {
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

export_plugin! {
    primitives: ["wave": "nudge the gripper up a few times (test plugin)" => wave],
    selectors: [
        "wave_twice": "run wave twice, then finish (test plugin)" => |_: &str| Ok(WaveTwice),
        "act_twenty": "act directly for 20 control periods, then finish (test plugin)" => |_: &str| Ok(ActTwenty(0)),
    ],
}
