//! A primitive that panics in `tick`: the host must survive, stop the arm and record a failure.

use tether_skill_api::{
    export_plugin, Decision, Hardware, Primitive, Selector, SelectorView, SkillError, Status,
};

struct Panicky;

impl Primitive for Panicky {
    fn tick(&mut self, _hw: &mut Hardware<'_>) -> Result<Status, SkillError> {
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
    primitives: ["panicky": "panics on its first tick (test plugin)" => |_: &str| Ok(Panicky)],
    selectors: ["run_panicky": "runs panicky once (test plugin)" => |_: &str| Ok(RunPanicky)],
}
