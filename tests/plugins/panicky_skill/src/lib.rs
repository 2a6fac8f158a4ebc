//! A primitive that panics in `tick`: the host must survive, stop the arm and record a failure.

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

struct RunPanicky;

impl Selector for RunPanicky {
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

export_plugin! {
    primitives: ["panicky": "panics on its first tick (test plugin)" => |_: &str| Ok(Panicky { ticks: 0 })],
    selectors: ["run_panicky": "runs panicky once (test plugin)" => |_: &str| Ok(RunPanicky)],
}
