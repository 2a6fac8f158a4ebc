//! The host's side: loading plugin libraries, checking their ABI, and calling their skills
//! with a hardware context. The runtime uses only this module.

use std::path::{Path, PathBuf};

use abi_stable::library::{lib_header_from_path, LibraryError, RootModule};
use abi_stable::sabi_trait::TD_Opaque;
use abi_stable::std_types::{ROption, RResult, RStr, RString, RVec};

use crate::abi::{
    DecisionAbi, HardwareAbi, HardwareAbi_TO, HardwareMut, PrimitiveBox, PrimitiveFactory,
    SelectorBox, SelectorFactory, SelectorViewAbi, SkillLib_Ref, TickStatusAbi,
};
use crate::plugin::{Decision, Status};
use crate::types::{
    CameraCalibration, ClipEstimate, Features, GripperCommand, Image, Pose, SkillError, TaskInfo,
    Tensor, Twist4,
};
use crate::{ABI_VERSION, ROOT_MODULE_NAME};

/// The hardware as the host implements it; lent to plugins as a `Hardware` for each call.
pub trait HostHardware {
    /// Current TCP pose.
    fn tcp_pose(&self) -> Pose;
    /// Executes a gripper-frame twist for one control step (after the host's safety checks).
    fn send_twist(&mut self, twist: Twist4) -> Result<(), SkillError>;
    /// Moves the TCP to a pose, blocking until it arrives.
    fn move_to(&mut self, pose: Pose) -> Result<(), SkillError>;
    /// Opens or closes the fingers, blocking until they stop.
    fn gripper(&mut self, command: GripperCommand) -> Result<(), SkillError>;
    /// Whether the fingers hold something.
    fn holding(&self) -> bool;
    /// A fresh image from a camera.
    fn capture(&mut self, camera: &str) -> Result<Image, SkillError>;
    /// A camera's calibration.
    fn calibration(&self, camera: &str) -> Result<CameraCalibration, SkillError>;
    /// Index of the clip being routed.
    fn current_clip(&self) -> usize;
    /// Estimate of a clip's pose.
    fn clip(&self, index: usize) -> Option<ClipEstimate>;
    /// Number of clips.
    fn clip_count(&self) -> usize;
    /// The exact clip pose, where the backend grants it.
    fn privileged_clip_pose(&self, index: usize) -> Result<ClipEstimate, SkillError>;
    /// Seeded uniform random number in [0, 1).
    fn random_unit(&mut self) -> f64;
    /// Encoder features of a camera from the blackboard: the latest, or those of one frame.
    fn features(&self, camera: &str, frame_id: Option<u64>) -> Option<Features>;
    /// A log line from the plugin.
    fn log(&self, message: &str);
    /// Runs the host's model `model` on `inputs`; hosts without models refuse.
    fn infer(&mut self, model: &str, _inputs: Vec<Tensor>) -> Result<Vec<Tensor>, SkillError> {
        Err(SkillError::unavailable(format!(
            "this host has no models loaded (asked for {model:?}); pass --models DIR"
        )))
    }
    /// The manifest (TOML) of the host's model `model`.
    fn model_manifest(&self, model: &str) -> Result<String, SkillError> {
        Err(SkillError::unavailable(format!(
            "this host has no models loaded (asked for {model:?}); pass --models DIR"
        )))
    }
}

struct Lent<'a>(&'a mut dyn HostHardware);

impl HardwareAbi for Lent<'_> {
    fn tcp_pose(&self) -> Pose {
        self.0.tcp_pose()
    }
    fn send_twist(&mut self, twist: Twist4) -> RResult<(), SkillError> {
        self.0.send_twist(twist).into()
    }
    fn move_to(&mut self, pose: Pose) -> RResult<(), SkillError> {
        self.0.move_to(pose).into()
    }
    fn gripper(&mut self, command: GripperCommand) -> RResult<(), SkillError> {
        self.0.gripper(command).into()
    }
    fn holding(&self) -> bool {
        self.0.holding()
    }
    fn capture(&mut self, camera: RStr<'_>) -> RResult<Image, SkillError> {
        self.0.capture(camera.as_str()).into()
    }
    fn calibration(&self, camera: RStr<'_>) -> RResult<CameraCalibration, SkillError> {
        self.0.calibration(camera.as_str()).into()
    }
    fn current_clip(&self) -> u32 {
        self.0.current_clip() as u32
    }
    fn clip(&self, index: u32) -> ROption<ClipEstimate> {
        self.0.clip(index as usize).into()
    }
    fn clip_count(&self) -> u32 {
        self.0.clip_count() as u32
    }
    fn privileged_clip_pose(&self, index: u32) -> RResult<ClipEstimate, SkillError> {
        self.0.privileged_clip_pose(index as usize).into()
    }
    fn random_unit(&mut self) -> f64 {
        self.0.random_unit()
    }
    fn features(&self, camera: RStr<'_>, frame_id: ROption<u64>) -> ROption<Features> {
        self.0
            .features(camera.as_str(), frame_id.into_option())
            .into()
    }
    fn log(&self, message: RStr<'_>) {
        self.0.log(message.as_str())
    }
    fn infer(
        &mut self,
        model: RStr<'_>,
        inputs: RVec<Tensor>,
    ) -> RResult<RVec<Tensor>, SkillError> {
        self.0
            .infer(model.as_str(), inputs.into_vec())
            .map(RVec::from)
            .into()
    }
    fn model_manifest(&self, model: RStr<'_>) -> RResult<RString, SkillError> {
        self.0
            .model_manifest(model.as_str())
            .map(RString::from)
            .into()
    }
}

fn lend<R>(hw: &mut dyn HostHardware, f: impl FnOnce(HardwareMut<'_>) -> R) -> R {
    let mut lent = Lent(hw);
    f(HardwareAbi_TO::from_ptr(&mut lent, TD_Opaque))
}

/// A primitive instance created by a plugin.
pub struct PrimitiveHandle {
    inner: PrimitiveBox,
}

impl PrimitiveHandle {
    /// A handle over a primitive compiled into the host itself: every call takes the same
    /// ABI path (trait object, panic guard, lent hardware) as one from a plugin library.
    pub fn in_process<P: crate::Primitive>(primitive: P) -> Self {
        use crate::abi::PrimitiveAbi_TO;
        Self {
            inner: PrimitiveAbi_TO::from_value(
                crate::plugin::GuardedPrimitive(primitive),
                TD_Opaque,
            ),
        }
    }

    /// Calls the primitive's `start`.
    pub fn start(&mut self, hw: &mut dyn HostHardware) -> Result<(), SkillError> {
        lend(hw, |h| self.inner.start(h).into_result())
    }

    /// Calls the primitive's `tick`.
    pub fn tick(&mut self, hw: &mut dyn HostHardware) -> Result<Status, SkillError> {
        let status = lend(hw, |h| self.inner.tick(h).into_result())?;
        match status.as_enum() {
            Ok(TickStatusAbi::Running) => Ok(Status::Running),
            Ok(TickStatusAbi::Succeeded) => Ok(Status::Succeeded),
            Ok(TickStatusAbi::Failed(why)) => Ok(Status::Failed(why.to_string())),
            _ => Err(SkillError::other("the primitive returned a status this host does not know (built against a newer skill_api?)")),
        }
    }

    /// Calls the primitive's `abort`.
    pub fn abort(&mut self, hw: &mut dyn HostHardware) {
        lend(hw, |h| self.inner.abort(h))
    }
}

/// A selector instance created by a plugin.
pub struct SelectorHandle {
    inner: SelectorBox,
}

impl SelectorHandle {
    /// Calls the selector's `reset`.
    pub fn reset(&mut self, task: &TaskInfo) -> Result<(), SkillError> {
        self.inner.reset(task).into_result()
    }

    /// Asks the selector for its next decision.
    pub fn decide(
        &mut self,
        clip_index: usize,
        clip_count: usize,
        history: &[String],
        tcp_z: f64,
        hw: &mut dyn HostHardware,
    ) -> Result<Decision, SkillError> {
        let history: Vec<RString> = history.iter().map(|s| RString::from(s.as_str())).collect();
        let view = SelectorViewAbi {
            clip_index: clip_index as u32,
            clip_count: clip_count as u32,
            history: history.as_slice().into(),
            tcp_z,
        };
        let d = lend(hw, |h| self.inner.decide(view, h).into_result())?;
        match d.as_enum() {
            Ok(DecisionAbi::Run(name)) => Ok(Decision::Run(name.to_string())),
            Ok(DecisionAbi::Act(t, g)) => Ok(Decision::Act(*t, *g)),
            Ok(DecisionAbi::Finish) => Ok(Decision::Finish),
            _ => Err(SkillError::other("the selector returned a decision this host does not know (built against a newer skill_api?)")),
        }
    }

    /// Tells the selector how the primitive it chose ended.
    pub fn observe_outcome(&mut self, primitive: &str, succeeded: bool) {
        self.inner
            .observe_outcome(RStr::from_str(primitive), succeeded)
    }
}

/// A primitive a library offers.
#[derive(Clone, Copy)]
pub struct PrimitiveEntry(PrimitiveFactory);

impl PrimitiveEntry {
    /// The skill's name.
    pub fn name(&self) -> &'static str {
        self.0.name.as_str()
    }
    /// One line saying what it does.
    pub fn description(&self) -> &'static str {
        self.0.description.as_str()
    }
    /// Creates an instance from a TOML table (as text).
    pub fn create(&self, config_toml: &str) -> Result<PrimitiveHandle, SkillError> {
        (self.0.create)(RStr::from_str(config_toml))
            .into_result()
            .map(|inner| PrimitiveHandle { inner })
    }
}

/// A selector a library offers.
#[derive(Clone, Copy)]
pub struct SelectorEntry(SelectorFactory);

impl SelectorEntry {
    /// The selector's name.
    pub fn name(&self) -> &'static str {
        self.0.name.as_str()
    }
    /// One line saying what it does.
    pub fn description(&self) -> &'static str {
        self.0.description.as_str()
    }
    /// Creates an instance from a TOML table (as text).
    pub fn create(&self, config_toml: &str) -> Result<SelectorHandle, SkillError> {
        (self.0.create)(RStr::from_str(config_toml))
            .into_result()
            .map(|inner| SelectorHandle { inner })
    }
}

/// A loaded plugin library. Libraries are never unloaded, so handles never dangle.
pub struct PluginLibrary {
    /// Where it was loaded from.
    pub path: PathBuf,
    /// The skill_api ABI version it was built against.
    pub abi_version: String,
    /// Its primitives.
    pub primitives: Vec<PrimitiveEntry>,
    /// Its selectors.
    pub selectors: Vec<SelectorEntry>,
}

/// Why a library was not loaded.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LoadError {
    /// The file is not a loadable shared library (truncated, another architecture, missing
    /// dependency).
    #[error("{}: cannot be loaded as a shared library: {reason}", path.display())]
    Open {
        /// The file.
        path: PathBuf,
        /// The loader's message.
        reason: String,
    },
    /// A shared library, but not a tether plugin.
    #[error("{}: not a tether plugin (it exports no abi_stable root module; plugins are built with tether_skill_api::export_plugin!)", path.display())]
    NotAPlugin {
        /// The file.
        path: PathBuf,
    },
    /// An abi_stable library of some other interface.
    #[error("{}: not a tether plugin (its root module is {name:?}, not {ROOT_MODULE_NAME:?})", path.display())]
    ForeignInterface {
        /// The file.
        path: PathBuf,
        /// Its root module's name.
        name: String,
    },
    /// Built against an incompatible skill_api.
    #[error("{}: built against tether skill_api ABI {plugin}, this host speaks ABI {host}; rebuild the plugin against skill_api {host}", path.display())]
    IncompatibleAbi {
        /// The file.
        path: PathBuf,
        /// The plugin's ABI version.
        plugin: String,
        /// The host's ABI version.
        host: String,
    },
    /// abi_stable's layout check or the module's initialiser failed.
    #[error("{}: rejected by the ABI layout check: {reason}", path.display())]
    Layout {
        /// The file.
        path: PathBuf,
        /// abi_stable's report.
        reason: String,
    },
}

/// Whether a plugin built against ABI `plugin` can be loaded by a host speaking `host`:
/// the same major version (the same minor too before 1.0), and a minor no newer than the host's.
pub fn abi_compatible(plugin: &str, host: &str) -> bool {
    let parse = |v: &str| -> Option<(u64, u64)> {
        let mut it = v.split('.');
        Some((it.next()?.parse().ok()?, it.next()?.parse().ok()?))
    };
    match (parse(plugin), parse(host)) {
        (Some((pm, pn)), Some((hm, hn))) => pm == hm && if hm == 0 { pn == hn } else { pn <= hn },
        _ => false,
    }
}

/// Checks that `path` is a complete shared library before the system loader maps it: a
/// truncated file would otherwise be mapped past its end and kill the process with SIGBUS
/// when touched.
fn check_complete(path: &Path) -> Result<(), LoadError> {
    use object::{Object, ObjectSegment};
    let open = |reason: String| LoadError::Open {
        path: path.to_path_buf(),
        reason,
    };
    let data = std::fs::read(path).map_err(|e| open(e.to_string()))?;
    let file = object::File::parse(&*data).map_err(|e| {
        open(format!(
            "not a valid shared library ({e}); truncated or corrupt?"
        ))
    })?;
    let len = data.len() as u64;
    for seg in file.segments() {
        let (offset, size) = seg.file_range();
        if offset.checked_add(size).is_none_or(|end| end > len) {
            return Err(open(format!(
                "truncated: a segment needs bytes {offset}..{} but the file has {len}; rebuild or re-copy it",
                offset.saturating_add(size)
            )));
        }
    }
    Ok(())
}

/// Loads the plugin library at `path` and lists its skills.
pub fn load_library(path: &Path) -> Result<PluginLibrary, LoadError> {
    check_complete(path)?;
    let p = || path.to_path_buf();
    let header = lib_header_from_path(path).map_err(|e| match e {
        LibraryError::OpenError { .. } => LoadError::Open {
            path: p(),
            reason: e.to_string(),
        },
        LibraryError::GetSymbolError { .. } => LoadError::NotAPlugin { path: p() },
        other => LoadError::Layout {
            path: p(),
            reason: other.to_string(),
        },
    })?;
    let name = header.root_mod_consts().name().as_str();
    if name != <SkillLib_Ref as RootModule>::NAME {
        return Err(LoadError::ForeignInterface {
            path: p(),
            name: name.to_string(),
        });
    }
    let theirs = header.version_strings().version.as_str().to_string();
    if !abi_compatible(&theirs, ABI_VERSION) {
        return Err(LoadError::IncompatibleAbi {
            path: p(),
            plugin: theirs,
            host: ABI_VERSION.to_string(),
        });
    }
    let module = header
        .init_root_module::<SkillLib_Ref>()
        .map_err(|e| LoadError::Layout {
            path: p(),
            reason: e.to_string(),
        })?;
    let primitives = module.primitives()()
        .into_iter()
        .map(PrimitiveEntry)
        .collect();
    let selectors = module.selectors()()
        .into_iter()
        .map(SelectorEntry)
        .collect();
    Ok(PluginLibrary {
        path: p(),
        abi_version: theirs,
        primitives,
        selectors,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn abi_compatibility_follows_semver() {
        assert!(abi_compatible("0.1.0", "0.1.3"));
        assert!(abi_compatible("0.1.7", "0.1.0"), "patches never break");
        assert!(!abi_compatible("0.2.0", "0.1.0"));
        assert!(
            !abi_compatible("0.1.0", "0.2.0"),
            "before 1.0 the minor is the major"
        );
        assert!(abi_compatible("1.2.0", "1.4.0"));
        assert!(
            !abi_compatible("1.5.0", "1.4.0"),
            "a plugin may not need a newer host"
        );
        assert!(!abi_compatible("2.0.0", "1.4.0"));
        assert!(!abi_compatible("garbage", "0.1.0"));
    }
}
