//! Misbehaving plugins: a primitive that panics in `tick` and one that never returns from it.
//! The host must survive, stop the arm and record a failure.

use tether_skill_api::{
    export_plugin, Decision, Hardware, Primitive, Selector, SelectorView, SkillError, Status,
    Twist4,
};

/// Starts the arm moving, then panics on the next tick.
pub struct Panicky {
    ticks: u32,
}

impl Primitive for Panicky {
    const NAME: &'static str = "panicky";
    const DESCRIPTION: &'static str = "panics on its second tick (test plugin)";
    type Config = ();
    fn new(_: ()) -> Result<Self, SkillError> {
        Ok(Panicky { ticks: 0 })
    }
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
pub struct Stuck {
    ticks: u32,
}

impl Primitive for Stuck {
    const NAME: &'static str = "stuck";
    const DESCRIPTION: &'static str = "never returns from its second tick (test plugin)";
    type Config = ();
    fn new(_: ()) -> Result<Self, SkillError> {
        Ok(Stuck { ticks: 0 })
    }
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

/// Runs `panicky` once, then finishes.
pub struct RunPanicky;

impl Selector for RunPanicky {
    const NAME: &'static str = "run_panicky";
    const DESCRIPTION: &'static str = "runs panicky once (test plugin)";
    type Config = ();
    fn new(_: ()) -> Result<Self, SkillError> {
        Ok(RunPanicky)
    }
    fn decide(
        &mut self,
        view: &SelectorView<'_>,
        _hw: &mut Hardware<'_>,
    ) -> Result<Decision, SkillError> {
        Ok(if view.history().len() == 0 {
            Decision::Run("panicky".into())
        } else {
            Decision::Finish
        })
    }
}

/// Runs `stuck` once, then finishes.
pub struct RunStuck;

impl Selector for RunStuck {
    const NAME: &'static str = "run_stuck";
    const DESCRIPTION: &'static str = "runs stuck once (test plugin)";
    type Config = ();
    fn new(_: ()) -> Result<Self, SkillError> {
        Ok(RunStuck)
    }
    fn decide(
        &mut self,
        view: &SelectorView<'_>,
        _hw: &mut Hardware<'_>,
    ) -> Result<Decision, SkillError> {
        Ok(if view.history().len() == 0 {
            Decision::Run("stuck".into())
        } else {
            Decision::Finish
        })
    }
}

export_plugin! { primitives: [Panicky, Stuck], selectors: [RunPanicky, RunStuck] }
