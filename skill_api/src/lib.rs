//! # tether-skill-api
//!
//! The stable binary interface between the tether runtime and its plugins. A plugin is a
//! `cdylib` crate that implements [`Primitive`] and/or [`Selector`] and registers them with
//! [`export_plugin!`]; the runtime loads it from a directory, with no rebuild of the runtime.
//!
//! Every call into a plugin is guarded: a panic becomes a [`SkillError`] of kind
//! [`ErrorKind::Panic`] and never crosses the boundary. Every command a plugin sends goes
//! through the host's safety checks (speed clamp, workspace box, NaN rejection).
//!
//! The ABI is versioned by [`ABI_VERSION`] (semver) on top of abi_stable's layout checks.
//! abi_stable stays an implementation detail of this crate: plugins depend only on
//! `tether-skill-api`.
//!
//! ## A complete primitive plugin
//!
//! `Cargo.toml`:
//! ```toml
//! [package]
//! name = "my_skills"
//! version = "0.1.0"
//! edition = "2021"
//!
//! [lib]
//! crate-type = ["cdylib"]
//!
//! [dependencies]
//! tether-skill-api = { path = "../skill_api" }
//! toml = "0.8"
//! serde = { version = "1", features = ["derive"] }
//! ```
//!
//! `src/lib.rs`:
//! ```
//! use tether_skill_api::{export_plugin, Hardware, Primitive, SkillError, Status, Twist4};
//!
//! /// Lifts the gripper by a configurable height, then stops.
//! struct Lift {
//!     height: f64,
//!     start_z: f64,
//! }
//!
//! impl Lift {
//!     /// Built from the primitive's table in the task file, e.g. `[primitives.lift] height = 0.05`.
//!     fn create(config_toml: &str) -> Result<Self, SkillError> {
//!         let table: toml::Table = config_toml.parse().map_err(|e| SkillError::config(format!("lift: {e}")))?;
//!         let height = table.get("height").and_then(|v| v.as_float()).unwrap_or(0.05);
//!         if !(0.0..=0.3).contains(&height) {
//!             return Err(SkillError::config(format!("lift: height {height} m must be in 0-0.3 m")));
//!         }
//!         Ok(Self { height, start_z: 0.0 })
//!     }
//! }
//!
//! impl Primitive for Lift {
//!     fn start(&mut self, hw: &mut Hardware<'_>) -> Result<(), SkillError> {
//!         self.start_z = hw.tcp_pose().position[2];
//!         Ok(())
//!     }
//!
//!     fn tick(&mut self, hw: &mut Hardware<'_>) -> Result<Status, SkillError> {
//!         if hw.tcp_pose().position[2] >= self.start_z + self.height {
//!             return Ok(Status::Succeeded);
//!         }
//!         // Twists are in the gripper frame; the host maps them to the base frame and clamps them.
//!         hw.send_twist(Twist4 { vz: 0.05, ..Twist4::default() })?;
//!         Ok(Status::Running)
//!     }
//! }
//!
//! export_plugin! {
//!     primitives: ["lift": "lift the gripper straight up" => Lift::create],
//!     selectors: [],
//! }
//! # fn main() {}
//! ```
//!
//! Build it with `cargo build --release` and point the runtime at it:
//! `tether plugins --plugin-dir target/release`.

#[allow(unsafe_code, non_local_definitions)]
// abi_stable's derives: unsafe code and impls in consts; this module only.
pub mod abi;
pub mod host;
pub mod plugin;
pub mod start_box;
pub mod types;

pub use plugin::{Decision, Hardware, Primitive, Selector, SelectorView, Status};
pub use start_box::StartBox;
pub use types::{
    CameraCalibration, ClipEstimate, ErrorKind, Features, GripperCommand, Image, Pose, SkillError,
    TaskInfo, Tensor, Twist4,
};

/// The semver version of this ABI. Loading refuses a plugin built against an incompatible one.
///
/// `TETHER_SKILL_API_TEST_ABI_VERSION`, set at compile time, overrides it: the loader's tests use
/// it to build a plugin "from the future". Never set it otherwise.
pub const ABI_VERSION: &str = match option_env!("TETHER_SKILL_API_TEST_ABI_VERSION") {
    Some(v) => v,
    None => "0.1.1",
};

/// The name of the root module every tether plugin exports.
pub const ROOT_MODULE_NAME: &str = "tether_skills";

/// Items the export macro expands to; not part of the API.
#[doc(hidden)]
pub mod __private {
    pub use crate::abi::{PrimitiveFactory, SelectorFactory, SkillLib, SkillLib_Ref};
    pub use abi_stable;
    use abi_stable::sabi_trait::TD_Opaque;
    use abi_stable::std_types::{RResult, RStr};

    use crate::abi::{PrimitiveAbi_TO, PrimitiveBox, SelectorAbi_TO, SelectorBox};
    use crate::plugin::{guard, GuardedPrimitive, GuardedSelector};
    use crate::{Primitive, Selector, SkillError};

    /// Runs a plugin's primitive constructor behind the panic guard.
    pub fn create_primitive<P: Primitive>(
        cfg: RStr<'_>,
        ctor: impl FnOnce(&str) -> Result<P, SkillError>,
    ) -> RResult<PrimitiveBox, SkillError> {
        guard("create", || ctor(cfg.as_str()))
            .map(|p| PrimitiveAbi_TO::from_value(GuardedPrimitive(p), TD_Opaque))
    }

    /// Runs a plugin's selector constructor behind the panic guard.
    pub fn create_selector<S: Selector>(
        cfg: RStr<'_>,
        ctor: impl FnOnce(&str) -> Result<S, SkillError>,
    ) -> RResult<SelectorBox, SkillError> {
        guard("create", || ctor(cfg.as_str()))
            .map(|s| SelectorAbi_TO::from_value(GuardedSelector(s), TD_Opaque))
    }
}

/// Exports a plugin library's primitives and selectors: the one macro a plugin author writes.
///
/// Each entry is `"name": "one-line description" => constructor`, where the constructor is a
/// `fn(&str) -> Result<T, SkillError>` receiving the skill's TOML table from the task file.
/// See the crate documentation for a complete example.
#[macro_export]
macro_rules! export_plugin {
    (
        primitives: [ $( $pname:literal : $pdesc:literal => $pctor:expr ),* $(,)? ],
        selectors: [ $( $sname:literal : $sdesc:literal => $sctor:expr ),* $(,)? ] $(,)?
    ) => {
        // What abi_stable's `#[export_root_module]` would emit, spelled with `$crate` paths so
        // that plugins need no abi_stable dependency of their own. The symbol name is pinned
        // by a test in tether-skill-api.
        #[doc(hidden)]
        #[allow(non_upper_case_globals)]
        #[no_mangle]
        pub static _1as_0lib_1header_0root_bmodule_bloader: $crate::__private::abi_stable::library::LibHeader = {
            use $crate::__private::abi_stable::std_types::{RResult, RStr, RVec};
            fn root() -> $crate::__private::SkillLib_Ref {
                use $crate::__private::abi_stable::prefix_type::PrefixTypeTrait;
                extern "C" fn primitives() -> RVec<$crate::__private::PrimitiveFactory> {
                    #[allow(unused_mut)]
                    let mut all = RVec::new();
                    $({
                        extern "C" fn create(cfg: RStr<'_>) -> RResult<$crate::abi::PrimitiveBox, $crate::SkillError> {
                            $crate::__private::create_primitive(cfg, $pctor)
                        }
                        all.push($crate::__private::PrimitiveFactory { name: RStr::from_str($pname), description: RStr::from_str($pdesc), create });
                    })*
                    all
                }
                extern "C" fn selectors() -> RVec<$crate::__private::SelectorFactory> {
                    #[allow(unused_mut)]
                    let mut all = RVec::new();
                    $({
                        extern "C" fn create(cfg: RStr<'_>) -> RResult<$crate::abi::SelectorBox, $crate::SkillError> {
                            $crate::__private::create_selector(cfg, $sctor)
                        }
                        all.push($crate::__private::SelectorFactory { name: RStr::from_str($sname), description: RStr::from_str($sdesc), create });
                    })*
                    all
                }
                $crate::__private::SkillLib { primitives, selectors }.leak_into_prefix()
            }
            extern "C" fn erased() -> $crate::__private::abi_stable::library::RootModuleResult {
                $crate::__private::abi_stable::library::__call_root_module_loader(root)
            }
            unsafe {
                $crate::__private::abi_stable::library::LibHeader::from_constructor::<$crate::__private::SkillLib_Ref>(
                    erased,
                    $crate::__private::abi_stable::library::CheckTypeLayout::Yes,
                )
            }
        };
    };
}

#[cfg(test)]
mod tests {
    #[test]
    fn export_macro_uses_abi_stables_symbol_name() {
        assert_eq!(
            abi_stable::library::ROOT_MODULE_LOADER_NAME,
            "_1as_0lib_1header_0root_bmodule_bloader"
        );
    }
}
