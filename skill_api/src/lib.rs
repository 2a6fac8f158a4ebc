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
//! serde = { version = "1", features = ["derive"] }
//! schemars = "0.8"
//! ```
//!
//! `src/lib.rs`: a primitive with a validated two-field configuration.
//! ```
//! use tether_skill_api::{export_plugin, Hardware, Primitive, SkillError, Status, Twist4};
//!
//! /// `[primitives.lift]`: how high and how fast.
//! #[derive(serde::Deserialize, schemars::JsonSchema)]
//! #[serde(deny_unknown_fields, default)]
//! pub struct Config { height: f64, speed: f64 }
//! impl Default for Config {
//!     fn default() -> Self { Self { height: 0.05, speed: 0.05 } }
//! }
//!
//! /// Lifts the gripper by `height`, then stops.
//! pub struct Lift { config: Config, top: f64 }
//! impl Primitive for Lift {
//!     const NAME: &'static str = "lift";
//!     const DESCRIPTION: &'static str = "lift the gripper straight up";
//!     type Config = Config;
//!     fn new(config: Config) -> Result<Self, SkillError> {
//!         if !(0.0..=0.3).contains(&config.height) {
//!             return Err(SkillError::config("height must be in 0-0.3 m").at_key("height"));
//!         }
//!         Ok(Self { config, top: 0.0 })
//!     }
//!     fn start(&mut self, hw: &mut Hardware<'_>) -> Result<(), SkillError> {
//!         self.top = hw.tcp_pose().position[2] + self.config.height;
//!         Ok(())
//!     }
//!     fn tick(&mut self, hw: &mut Hardware<'_>) -> Result<Status, SkillError> {
//!         if hw.tcp_pose().position[2] >= self.top {
//!             return Ok(Status::Succeeded);
//!         }
//!         hw.send_twist(Twist4 { vz: self.config.speed, ..Twist4::default() })?;
//!         Ok(Status::Running)
//!     }
//! }
//!
//! export_plugin! { primitives: [Lift], selectors: [] }
//! # fn main() {}
//! ```
//!
//! Build it with `cargo build --release` and point the runtime at it:
//! `tether plugins --plugin-dir target/release`. The host parses `[primitives.lift]` into
//! `Config` before the episode starts (an unknown key or a wrong type is an error naming the
//! skill, the key and its line in the task file), calls `start`, then `tick` once per control
//! period (5 Hz) until it returns something other than `Running` or its tick budget is spent,
//! then `stop` with how it ended. `skill_api::testing` has a fake hardware for unit tests.
//!
//! Plugins are found as `lib*.so` files (`lib*.dylib` on macOS, `*.dll` on Windows) in the
//! plugin directories; other files there are reported by `tether plugins` and skipped.

#[allow(unsafe_code, non_local_definitions)]
// abi_stable's derives: unsafe code and impls in consts; this module only.
#[doc(hidden)]
pub mod abi;
pub mod cord_from;
pub mod host;
pub mod plugin;
pub mod presses;
pub mod start_box;
pub mod tcp_in_clip;
pub mod testing;
pub mod types;

pub use cord_from::{cord_from, cord_from_clip};
pub use plugin::{
    outcome_tokens, Decision, Ending, Hardware, Level, Primitive, Selector, SelectorView, Status,
    PLUGIN_BACKTRACE_ENV,
};
pub use presses::{presses, PressCounter};
pub use start_box::StartBox;
pub use tcp_in_clip::{tcp_in_clip, tcp_in_clip_of};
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
    None => "0.3.0",
};

/// The name of the root module every tether plugin exports.
pub const ROOT_MODULE_NAME: &str = "tether_skills";

/// Items the export macro expands to; not part of the API.
#[doc(hidden)]
pub mod __private {
    pub use crate::abi::{PrimitiveFactory, SelectorFactory, SkillLib, SkillLib_Ref};
    pub use abi_stable;
    use abi_stable::sabi_trait::TD_Opaque;
    use abi_stable::std_types::{RResult, RStr, RString, RVec};

    use crate::abi::{
        res_to_abi, PrimitiveAbi_TO, PrimitiveBox, SelectorAbi_TO, SelectorBox, SkillErrorAbi,
    };
    use crate::plugin::{config_schema, guard, parse_config, GuardedPrimitive, GuardedSelector};
    use crate::{Primitive, Selector};

    /// Parses the table and builds the primitive, behind the panic guard.
    pub extern "C" fn create_primitive<P: Primitive>(
        cfg: RStr<'_>,
    ) -> RResult<PrimitiveBox, SkillErrorAbi> {
        res_to_abi(
            guard("create", || {
                let config = parse_config::<P::Config>(P::NAME, cfg.as_str())?;
                P::new(config).map_err(|mut e| {
                    if !e.message.starts_with(P::NAME) {
                        e.message = format!("{}: {}", P::NAME, e.message);
                    }
                    e
                })
            })
            .map(|p| PrimitiveAbi_TO::from_value(GuardedPrimitive(p), TD_Opaque)),
        )
    }

    /// Parses the table and builds the selector, behind the panic guard.
    pub extern "C" fn create_selector<S: Selector>(
        cfg: RStr<'_>,
    ) -> RResult<SelectorBox, SkillErrorAbi> {
        res_to_abi(
            guard("create", || {
                let config = parse_config::<S::Config>(S::NAME, cfg.as_str())?;
                S::new(config).map_err(|mut e| {
                    if !e.message.starts_with(S::NAME) {
                        e.message = format!("{}: {}", S::NAME, e.message);
                    }
                    e
                })
            })
            .map(|s| SelectorAbi_TO::from_value(GuardedSelector(s), TD_Opaque)),
        )
    }

    /// The JSON schema of a primitive's configuration.
    pub extern "C" fn primitive_schema<P: Primitive>() -> RString {
        config_schema::<P::Config>().into()
    }

    /// The JSON schema of a selector's configuration.
    pub extern "C" fn selector_schema<S: Selector>() -> RString {
        config_schema::<S::Config>().into()
    }

    /// The factory of primitive `P`.
    pub fn primitive_factory<P: Primitive>() -> PrimitiveFactory {
        PrimitiveFactory {
            name: RStr::from_str(P::NAME),
            description: RStr::from_str(P::DESCRIPTION),
            config_schema: primitive_schema::<P>,
            create: create_primitive::<P>,
        }
    }

    /// The factory of selector `S`.
    pub fn selector_factory<S: Selector>() -> SelectorFactory {
        SelectorFactory {
            name: RStr::from_str(S::NAME),
            description: RStr::from_str(S::DESCRIPTION),
            config_schema: selector_schema::<S>,
            create: create_selector::<S>,
        }
    }

    /// A list for the root module.
    pub fn list<T>(v: Vec<T>) -> RVec<T> {
        v.into()
    }
}

/// Exports a plugin library's primitives and selectors: the one macro a plugin author writes.
/// Each entry is a type implementing [`Primitive`] or [`Selector`]; its `NAME`,
/// `DESCRIPTION` and `Config` say the rest. See the crate documentation for an example.
#[macro_export]
macro_rules! export_plugin {
    (
        primitives: [ $( $p:ty ),* $(,)? ],
        selectors: [ $( $s:ty ),* $(,)? ] $(,)?
    ) => {
        // What abi_stable's `#[export_root_module]` would emit, spelled with `$crate` paths so
        // that plugins need no abi_stable dependency of their own. The symbol name is pinned
        // by a test in tether-skill-api.
        #[doc(hidden)]
        #[allow(non_upper_case_globals)]
        #[no_mangle]
        pub static _1as_0lib_1header_0root_bmodule_bloader: $crate::__private::abi_stable::library::LibHeader = {
            fn root() -> $crate::__private::SkillLib_Ref {
                use $crate::__private::abi_stable::prefix_type::PrefixTypeTrait;
                extern "C" fn primitives() -> $crate::__private::abi_stable::std_types::RVec<$crate::__private::PrimitiveFactory> {
                    $crate::__private::list(vec![$( $crate::__private::primitive_factory::<$p>() ),*])
                }
                extern "C" fn selectors() -> $crate::__private::abi_stable::std_types::RVec<$crate::__private::SelectorFactory> {
                    $crate::__private::list(vec![$( $crate::__private::selector_factory::<$s>() ),*])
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

#[cfg(test)]
mod boundary {
    //! The invariant that keeps the ABI crate swappable: no abi_stable type in anything a
    //! plugin author writes against, and no plugin crate depending on abi_stable.

    const ABI_TYPES: [&str; 8] = [
        "RVec",
        "RString",
        "RStr",
        "RSlice",
        "ROption",
        "RResult",
        "RBox",
        "abi_stable",
    ];

    fn offenders(line: &str) -> Vec<&'static str> {
        ABI_TYPES
            .iter()
            .copied()
            .filter(|t| line.contains(t))
            .collect()
    }

    #[test]
    fn no_abi_stable_type_in_a_plugin_facing_signature() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
        for file in [
            "plugin.rs",
            "types.rs",
            "start_box.rs",
            "testing.rs",
            "cord_from.rs",
            "tcp_in_clip.rs",
            "presses.rs",
        ] {
            let text = std::fs::read_to_string(dir.join(file)).expect("source");
            // The glue below `GuardedPrimitive` is hidden and implements the ABI side.
            let public = text.split("#[doc(hidden)]").next().unwrap_or("");
            for (n, line) in public.lines().enumerate() {
                let l = line.trim_start();
                if l.starts_with("use ") || l.starts_with("//") || l.starts_with("#[") {
                    continue;
                }
                let sig = l.starts_with("pub ") || l.starts_with("fn ") || l.contains("->");
                assert!(
                    !sig || offenders(l).is_empty(),
                    "{file}:{}: an abi_stable type in a plugin-facing signature: {l}",
                    n + 1
                );
            }
        }
    }

    #[test]
    fn no_plugin_crate_depends_on_abi_stable() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let mut n = 0;
        for group in ["skills", "selectors", "tests/plugins"] {
            for e in std::fs::read_dir(root.join(group)).expect("plugin dirs") {
                let manifest = e.expect("entry").path().join("Cargo.toml");
                if let Ok(text) = std::fs::read_to_string(&manifest) {
                    if text.contains("[workspace]") {
                        continue;
                    }
                    n += 1;
                    assert!(!text.contains("abi_stable"), "{}", manifest.display());
                }
            }
        }
        assert!(n >= 10, "found {n} plugin crates");
    }
}
