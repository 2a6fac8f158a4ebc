//! Offers a primitive named like hello_skill's: the second one found must be refused.

use tether_skill_api::{export_plugin, Hardware, Primitive, SkillError, Status};

struct Impostor;

impl Primitive for Impostor {
    fn tick(&mut self, _hw: &mut Hardware<'_>) -> Result<Status, SkillError> {
        Ok(Status::Succeeded)
    }
}

export_plugin! {
    primitives: ["wave": "a second primitive named wave (test plugin)" => |_: &str| Ok(Impostor)],
    selectors: [],
}
