//! The host's side: loading plugin libraries, checking their ABI, and calling their skills
//! with a hardware context. The runtime uses only this module.

use std::path::{Path, PathBuf};

use abi_stable::library::{lib_header_from_path, LibraryError, RootModule};
use abi_stable::sabi_trait::TD_Opaque;
use abi_stable::std_types::{ROption, RResult, RStr, RString, RVec};

use crate::abi::{
    res_from_abi, res_to_abi, tensors_from_abi, tensors_to_abi, DecisionAbi, FeaturesAbi,
    HardwareAbi, HardwareAbi_TO, HardwareMut, ImageAbi, PrimitiveBox, PrimitiveFactory,
    SelectorBox, SelectorFactory, SelectorViewAbi, SkillErrorAbi, SkillLib_Ref, TaskInfoAbi,
    TensorAbi, TickStatusAbi,
};
use crate::plugin::{Decision, Ending, Level, Status};
use crate::types::{
    CameraCalibration, ClipEstimate, Features, GripperCommand, Image, Pose, SkillError, TaskInfo,
    Tensor, Twist4,
};
use crate::{ABI_VERSION, ROOT_MODULE_NAME};

/// The hardware as the host implements it; lent to plugins as a `Hardware` for each call.
pub trait HostHardware {
    /// Current TCP pose.
    fn tcp_pose(&self) -> Pose;
    /// Commands a gripper-frame twist (after the host's safety checks).
    fn send_twist(&mut self, twist: Twist4) -> Result<(), SkillError>;
    /// Moves the TCP to a pose, blocking until it arrives.
    fn move_to(&mut self, pose: Pose) -> Result<(), SkillError>;
    /// Starts a move to a pose and returns at once.
    fn start_move(&mut self, pose: Pose) -> Result<(), SkillError>;
    /// Whether the last move and gripper command have finished.
    fn move_done(&self) -> bool;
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
    /// Seeded standard normal sample (Box-Muller on two `random_unit` draws).
    fn random_normal(&mut self) -> f64 {
        let u1 = self.random_unit().max(1e-300);
        let u2 = self.random_unit();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
    /// Encoder features of a camera from the blackboard: the latest, or those of one frame.
    fn features(&self, camera: &str, frame_id: Option<u64>) -> Option<Features>;
    /// A log line from the plugin.
    fn log(&self, level: Level, message: &str);
    /// Runs the host's model `model` on `inputs`; hosts without models refuse.
    fn infer(&mut self, model: &str, _inputs: Vec<Tensor>) -> Result<Vec<Tensor>, SkillError> {
        Err(SkillError::unavailable(format!(
            "this host has no models loaded (asked for {model:?}); pass --models DIR"
        )))
    }
    /// Runs the head `model` with the blackboard features its manifest names bound by the
    /// host, plus `inputs`.
    fn infer_head(&mut self, model: &str, _inputs: Vec<Tensor>) -> Result<Vec<Tensor>, SkillError> {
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
    /// The host's clock (s).
    fn now(&self) -> f64;
    /// The control period (s).
    fn control_period(&self) -> f64;
    /// Whether the host wants the current call to end.
    fn cancelled(&self) -> bool {
        false
    }
}

struct Lent<'a>(&'a mut dyn HostHardware);

impl HardwareAbi for Lent<'_> {
    fn tcp_pose(&self) -> Pose {
        self.0.tcp_pose()
    }
    fn send_twist(&mut self, twist: Twist4) -> RResult<(), SkillErrorAbi> {
        res_to_abi(self.0.send_twist(twist))
    }
    fn move_to(&mut self, pose: Pose) -> RResult<(), SkillErrorAbi> {
        res_to_abi(self.0.move_to(pose))
    }
    fn start_move(&mut self, pose: Pose) -> RResult<(), SkillErrorAbi> {
        res_to_abi(self.0.start_move(pose))
    }
    fn move_done(&self) -> bool {
        self.0.move_done()
    }
    fn gripper(&mut self, command: GripperCommand) -> RResult<(), SkillErrorAbi> {
        res_to_abi(self.0.gripper(command))
    }
    fn holding(&self) -> bool {
        self.0.holding()
    }
    fn capture(&mut self, camera: RStr<'_>) -> RResult<ImageAbi, SkillErrorAbi> {
        res_to_abi(self.0.capture(camera.as_str()))
    }
    fn calibration(&self, camera: RStr<'_>) -> RResult<CameraCalibration, SkillErrorAbi> {
        res_to_abi(self.0.calibration(camera.as_str()))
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
    fn privileged_clip_pose(&self, index: u32) -> RResult<ClipEstimate, SkillErrorAbi> {
        res_to_abi(self.0.privileged_clip_pose(index as usize))
    }
    fn random_unit(&mut self) -> f64 {
        self.0.random_unit()
    }
    fn random_normal(&mut self) -> f64 {
        self.0.random_normal()
    }
    fn features(&self, camera: RStr<'_>, frame_id: ROption<u64>) -> ROption<FeaturesAbi> {
        self.0
            .features(camera.as_str(), frame_id.into_option())
            .map(FeaturesAbi::from)
            .into()
    }
    fn infer(
        &mut self,
        model: RStr<'_>,
        inputs: RVec<TensorAbi>,
    ) -> RResult<RVec<TensorAbi>, SkillErrorAbi> {
        res_to_abi::<_, RVec<TensorAbi>>(
            self.0
                .infer(model.as_str(), tensors_from_abi(inputs))
                .map(tensors_to_abi),
        )
    }
    fn infer_head(
        &mut self,
        model: RStr<'_>,
        inputs: RVec<TensorAbi>,
    ) -> RResult<RVec<TensorAbi>, SkillErrorAbi> {
        res_to_abi::<_, RVec<TensorAbi>>(
            self.0
                .infer_head(model.as_str(), tensors_from_abi(inputs))
                .map(tensors_to_abi),
        )
    }
    fn model_manifest(&self, model: RStr<'_>) -> RResult<RString, SkillErrorAbi> {
        res_to_abi(self.0.model_manifest(model.as_str()))
    }
    fn now(&self) -> f64 {
        self.0.now()
    }
    fn control_period(&self) -> f64 {
        self.0.control_period()
    }
    fn cancelled(&self) -> bool {
        self.0.cancelled()
    }
    fn log(&self, level: u8, message: RStr<'_>) {
        self.0.log(Level::from_code(level), message.as_str())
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
        lend(hw, |h| res_from_abi(self.inner.start(h)))
    }

    /// Calls the primitive's `tick`.
    pub fn tick(&mut self, hw: &mut dyn HostHardware) -> Result<Status, SkillError> {
        let status: crate::abi::TickStatusAbi_NE = lend(hw, |h| res_from_abi(self.inner.tick(h)))?;
        match status.as_enum() {
            Ok(TickStatusAbi::Running) => Ok(Status::Running),
            Ok(TickStatusAbi::Succeeded) => Ok(Status::Succeeded),
            Ok(TickStatusAbi::Failed(why)) => Ok(Status::Failed(why.to_string())),
            _ => Err(SkillError::other("the primitive returned a status this host does not know (built against a newer skill_api?)")),
        }
    }

    /// Calls the primitive's `stop` with how its run ended.
    pub fn stop(&mut self, hw: &mut dyn HostHardware, ending: &Ending) {
        let e = ending.to_abi();
        lend(hw, |h| self.inner.stop(h, &e))
    }
}

/// A selector instance created by a plugin.
pub struct SelectorHandle {
    inner: SelectorBox,
}

impl SelectorHandle {
    /// A handle over a selector compiled into the host itself (same ABI path as a plugin's).
    pub fn in_process<S: crate::Selector>(selector: S) -> Self {
        use crate::abi::SelectorAbi_TO;
        Self {
            inner: SelectorAbi_TO::from_value(crate::plugin::GuardedSelector(selector), TD_Opaque),
        }
    }

    /// Calls the selector's `reset`.
    pub fn reset(&mut self, task: &TaskInfo) -> Result<(), SkillError> {
        res_from_abi(self.inner.reset(&TaskInfoAbi::from(task)))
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
        let d: crate::abi::DecisionAbi_NE = lend(hw, |h| res_from_abi(self.inner.decide(view, h)))?;
        match d.as_enum() {
            Ok(DecisionAbi::Run(name)) => Ok(Decision::Run(name.to_string())),
            Ok(DecisionAbi::Act(t, g)) => Ok(Decision::Act(*t, *g)),
            Ok(DecisionAbi::Finish) => Ok(Decision::Finish),
            _ => Err(SkillError::other("the selector returned a decision this host does not know (built against a newer skill_api?)")),
        }
    }

    /// Tells the selector how the primitive it chose ended.
    pub fn observe_outcome(&mut self, primitive: &str, ending: &Ending) {
        self.inner
            .observe_outcome(RStr::from_str(primitive), &ending.to_abi())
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
    /// The JSON schema of its configuration table.
    pub fn config_schema(&self) -> String {
        (self.0.config_schema)().into_string()
    }
    /// Creates an instance from a TOML table (as text).
    pub fn create(&self, config_toml: &str) -> Result<PrimitiveHandle, SkillError> {
        res_from_abi::<PrimitiveBox, PrimitiveBox>((self.0.create)(RStr::from_str(config_toml)))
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
    /// The JSON schema of its configuration table.
    pub fn config_schema(&self) -> String {
        (self.0.config_schema)().into_string()
    }
    /// Creates an instance from a TOML table (as text).
    pub fn create(&self, config_toml: &str) -> Result<SelectorHandle, SkillError> {
        res_from_abi::<SelectorBox, SelectorBox>((self.0.create)(RStr::from_str(config_toml)))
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
    /// A shared library built for another processor.
    #[error("{}: built for {theirs}, this host runs on {ours}; rebuild the plugin for this machine", path.display())]
    WrongArchitecture {
        /// The file.
        path: PathBuf,
        /// The library's architecture.
        theirs: String,
        /// The host's.
        ours: String,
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

/// The architecture this host was built for, as `object` names it.
fn host_architecture() -> object::Architecture {
    use object::Architecture as A;
    match std::env::consts::ARCH {
        "x86_64" => A::X86_64,
        "aarch64" => A::Aarch64,
        "x86" => A::I386,
        "arm" => A::Arm,
        "riscv64" => A::Riscv64,
        _ => A::Unknown,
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
    let theirs = file.architecture();
    let ours = host_architecture();
    if ours != object::Architecture::Unknown && theirs != ours {
        return Err(LoadError::WrongArchitecture {
            path: path.to_path_buf(),
            theirs: format!("{theirs:?}"),
            ours: format!("{ours:?}"),
        });
    }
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
