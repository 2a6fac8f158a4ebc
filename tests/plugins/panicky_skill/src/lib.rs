//! Misbehaving plugins: a primitive that panics in `tick` and one that never returns from it.
//! The host must survive, stop the arm and record a failure.

use tether_skill_api::{
    export_plugin, Decision, Hardware, Primitive, Selector, SelectorView, SkillError, Status,
    Twist4,
};

/// Starts the arm moving, then panics on the next tick.
struct Panicky {
    ticks: u32,
}

impl Primitive for Panicky {
    fn tick(&mut self, hw: &mut Hardware<'_>) -> Result<Status, SkillError> {
        self.ticks += 1;
        if self.ticks == 1 {
            hw.send_twist(Twist4 {
                vx: 0.1,
                ..Twist4::default()
            })?;
            return Ok(Status::Running);
        }
        panic!("deliberate panic in tick");
    }
}

/// Starts the arm moving, then never returns from its next tick.
struct Stuck {
    ticks: u32,
}

impl Primitive for Stuck {
    fn tick(&mut self, hw: &mut Hardware<'_>) -> Result<Status, SkillError> {
        self.ticks += 1;
        if self.ticks == 1 {
            hw.send_twist(Twist4 {
                vx: 0.1,
                ..Twist4::default()
            })?;
            return Ok(Status::Running);
        }
        loop {
            std::thread::sleep(std::time::Duration::from_secs(3600));
        }
    }
}

/// Runs one primitive once, then finishes.
struct RunOnce(&'static str);

impl Selector for RunOnce {
    fn decide(
        &mut self,
        view: &SelectorView<'_>,
        _hw: &mut Hardware<'_>,
    ) -> Result<Decision, SkillError> {
        Ok(if view.history().len() == 0 {
            Decision::Run(self.0.into())
        } else {
            Decision::Finish
        })
    }
}

export_plugin! {
    primitives: [
        "panicky": "panics on its first tick (test plugin)" => |_: &str| Ok(Panicky { ticks: 0 }),
        "stuck": "never returns from its second tick (test plugin)" => |_: &str| Ok(Stuck { ticks: 0 }),
    ],
    selectors: [
        "run_panicky": "runs panicky once (test plugin)" => |_: &str| Ok(RunOnce("panicky")),
        "run_stuck": "runs stuck once (test plugin)" => |_: &str| Ok(RunOnce("stuck")),
    ],
}
