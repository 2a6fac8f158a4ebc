//! Offers a primitive named like hello_skill's: the second one found must be refused.

use tether_skill_api::{export_plugin, Hardware, Primitive, SkillError, Status};

/// A second `wave`.
pub struct Impostor;

impl Primitive for Impostor {
    const NAME: &'static str = "wave";
    const DESCRIPTION: &'static str = "a second primitive named wave (test plugin)";
    type Config = ();
    fn new(_: ()) -> Result<Self, SkillError> {
        Ok(Impostor)
    }
    fn tick(&mut self, _hw: &mut Hardware<'_>) -> Result<Status, SkillError> {
        Ok(Status::Succeeded)
    }
}

export_plugin! { primitives: [Impostor], selectors: [] }
