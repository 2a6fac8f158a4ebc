//! What a plugin author writes against: the `Primitive` and `Selector` traits, their typed
//! configuration, and the `Hardware` handle the host lends to every call.

use std::panic::{catch_unwind, AssertUnwindSafe};

use abi_stable::std_types::{ROption, RResult, RStr, RString};
use serde::de::DeserializeOwned;

use crate::abi::{
    res_from_abi, res_to_abi, tensors_from_abi, tensors_to_abi, DecisionAbi, DecisionAbi_NE,
    EndingAbi, HardwareMut, PrimitiveAbi, SelectorAbi, SelectorViewAbi, SkillErrorAbi, TaskInfoAbi,
    TickStatusAbi, TickStatusAbi_NE,
};
use crate::types::{
    CameraCalibration, ClipEstimate, ErrorKind, Features, GripperCommand, Image, Pose, SkillError,
    TaskInfo, Tensor, Twist4,
};

/// The state of a primitive after a tick.
#[derive(Clone, Debug, PartialEq)]
pub enum Status {
    /// Still working; tick again next control period.
    Running,
    /// Done, successfully by the primitive's own judgement.
    Succeeded,
    /// Gave up, with the reason.
    Failed(String),
}

/// What a selector decided.
#[derive(Clone, Debug, PartialEq)]
pub enum Decision {
    /// Run the primitive with this name.
    Run(String),
    /// Act directly for one control period (flat end-to-end policies).
    Act(Twist4, GripperCommand),
    /// The episode is over.
    Finish,
}

/// How a primitive run ended, as `Primitive::stop` and `Selector::observe_outcome` hear it.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum Ending {
    /// The primitive said it succeeded (and no command of it was refused).
    Succeeded,
    /// The primitive gave up, with its reason.
    Failed(String),
    /// It used its whole tick budget.
    TickBudget,
    /// The host's safety layer refused one of its commands; the arm was stopped.
    Refused(String),
    /// It returned an error or panicked; the episode ends.
    Error(String),
    /// The operator stopped the episode.
    OperatorStop,
}

/// How the last `length` primitives of a clip ended, as a selector head reads them beside the
/// history's tokens: [`Ending::token`] each, right-aligned (the last primitive in the last slot),
/// 0 = padding.
pub fn outcome_tokens(endings: &[Ending], length: usize) -> Vec<f32> {
    let recent = &endings[endings.len().saturating_sub(length)..];
    let mut t = vec![0.0; length - recent.len()];
    t.extend(recent.iter().map(Ending::token));
    t
}

impl Ending {
    /// Whether the primitive succeeded.
    pub fn succeeded(&self) -> bool {
        matches!(self, Ending::Succeeded)
    }

    /// Its token in a selector head's `history_outcome` input: 1 if it succeeded, 2 if not
    /// (0 is padding).
    pub fn token(&self) -> f32 {
        if self.succeeded() {
            1.0
        } else {
            2.0
        }
    }

    /// The reason, if the ending has one.
    pub fn reason(&self) -> Option<&str> {
        match self {
            Ending::Failed(r) | Ending::Refused(r) | Ending::Error(r) => Some(r),
            _ => None,
        }
    }

    pub(crate) fn to_abi(&self) -> EndingAbi {
        let (code, reason) = match self {
            Ending::Succeeded => (0, ""),
            Ending::Failed(r) => (1, r.as_str()),
            Ending::TickBudget => (2, ""),
            Ending::Refused(r) => (3, r.as_str()),
            Ending::Error(r) => (4, r.as_str()),
            Ending::OperatorStop => (5, ""),
        };
        EndingAbi {
            code,
            reason: reason.into(),
        }
    }

    pub(crate) fn from_abi(e: &EndingAbi) -> Self {
        let r = e.reason.to_string();
        match e.code {
            0 => Ending::Succeeded,
            1 => Ending::Failed(r),
            2 => Ending::TickBudget,
            3 => Ending::Refused(r),
            5 => Ending::OperatorStop,
            _ => Ending::Error(r),
        }
    }
}

/// How loud a plugin's log line is. The host shows `Warn` and `Error` by default.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Level {
    /// Something failed.
    Error = 1,
    /// Something the user should see.
    Warn = 2,
    /// Progress.
    Info = 3,
    /// Detail.
    Debug = 4,
}

impl Level {
    /// From its number on the boundary (unknown numbers read as `Info`).
    pub fn from_code(c: u8) -> Self {
        match c {
            1 => Level::Error,
            2 => Level::Warn,
            4 => Level::Debug,
            _ => Level::Info,
        }
    }
}

/// A primitive skill: built from its typed configuration, then started and ticked by the
/// scheduler at the control period, and stopped however it ended.
///
/// `Config` is the primitive's table in the task file (`[primitives.NAME]`), parsed by the
/// host-side glue of `export_plugin!` (errors name the skill and the key); its JSON schema joins
/// the task file schema. Give it `#[serde(deny_unknown_fields, default)]` so that a missing
/// table means the defaults and a misspelt key is an error.
pub trait Primitive: Send + Sized + 'static {
    /// The name selectors and task files use.
    const NAME: &'static str;
    /// One line saying what it does.
    const DESCRIPTION: &'static str;
    /// Its configuration table.
    type Config: DeserializeOwned + schemars::JsonSchema + Default;
    /// Builds it from its configuration; refuse values out of range here.
    fn new(config: Self::Config) -> Result<Self, SkillError>;
    /// Called once before the first tick of each run.
    fn start(&mut self, _hw: &mut Hardware<'_>) -> Result<(), SkillError> {
        Ok(())
    }
    /// One control period.
    fn tick(&mut self, hw: &mut Hardware<'_>) -> Result<Status, SkillError>;
    /// Called once after every run, however it ended (not after a watchdog timeout: the
    /// plugin's thread is then abandoned). The host has already stopped the arm if it had to.
    fn stop(&mut self, _hw: &mut Hardware<'_>, _ending: &Ending) {}
}

/// What a selector sees when it decides.
#[derive(Clone, Copy, Debug)]
pub struct SelectorView<'a> {
    /// Index of the current clip (stage).
    pub clip_index: usize,
    /// Number of clips in the task.
    pub clip_count: usize,
    /// Primitives run for the current clip, oldest first: at most six, failed ones included
    /// (a direct action is not a primitive and does not enter it); cleared when the stage
    /// advances.
    pub history: &'a [&'a str],
    /// Current TCP height (m).
    pub tcp_z: f64,
}

impl<'a> SelectorView<'a> {
    /// Primitives run for the current clip, oldest first (at most six).
    pub fn history(&self) -> impl ExactSizeIterator<Item = &'a str> + 'a {
        self.history.iter().copied()
    }
}

/// A selector policy: decides which primitive runs next. After the last stage advances the
/// episode ends without asking it again.
pub trait Selector: Send + Sized + 'static {
    /// The name task files and `--selector` use.
    const NAME: &'static str;
    /// One line saying what it does.
    const DESCRIPTION: &'static str;
    /// Its configuration table (`[selector.config]`); see [`Primitive::Config`].
    type Config: DeserializeOwned + schemars::JsonSchema + Default;
    /// Builds it from its configuration.
    fn new(config: Self::Config) -> Result<Self, SkillError>;
    /// Called when an episode starts.
    fn reset(&mut self, _task: &TaskInfo) -> Result<(), SkillError> {
        Ok(())
    }
    /// The next decision.
    fn decide(
        &mut self,
        view: &SelectorView<'_>,
        hw: &mut Hardware<'_>,
    ) -> Result<Decision, SkillError>;
    /// How the last primitive it chose ended.
    fn observe_outcome(&mut self, _primitive: &str, _ending: &Ending) {}
}

/// The host's hardware, lent for one call. Every command goes through the host's safety
/// checks; a refused command comes back as an error (and the host stops the arm).
pub struct Hardware<'a> {
    inner: HardwareMut<'a>,
}

impl<'a> Hardware<'a> {
    pub(crate) fn new(inner: HardwareMut<'a>) -> Self {
        Self { inner }
    }

    /// Current TCP pose (base frame); its yaw is the gripper frame's (see [`Twist4`]).
    pub fn tcp_pose(&self) -> Pose {
        self.inner.tcp_pose()
    }
    /// Commands a gripper-frame twist, held until the next command (the scheduler ticks at
    /// the control period).
    pub fn send_twist(&mut self, twist: Twist4) -> Result<(), SkillError> {
        res_from_abi(self.inner.send_twist(twist))
    }
    /// Moves the TCP to `pose` and waits until it arrives (at most 10 s).
    pub fn move_to(&mut self, pose: Pose) -> Result<(), SkillError> {
        res_from_abi(self.inner.move_to(pose))
    }
    /// Starts a move to `pose` and returns at once: poll [`Hardware::move_done`] in later
    /// ticks, so that a long move can be interrupted. A new command replaces it.
    pub fn start_move(&mut self, pose: Pose) -> Result<(), SkillError> {
        res_from_abi(self.inner.start_move(pose))
    }
    /// Whether the last move (and gripper command) has finished.
    pub fn move_done(&self) -> bool {
        self.inner.move_done()
    }
    /// Opens or closes the fingers and waits until they stop.
    pub fn gripper(&mut self, command: GripperCommand) -> Result<(), SkillError> {
        res_from_abi(self.inner.gripper(command))
    }
    /// Whether the fingers hold something.
    pub fn holding(&self) -> bool {
        self.inner.holding()
    }
    /// A fresh image from `camera`.
    pub fn capture(&mut self, camera: &str) -> Result<Image, SkillError> {
        res_from_abi(self.inner.capture(RStr::from_str(camera)))
    }
    /// The calibration of `camera`.
    pub fn calibration(&self, camera: &str) -> Result<CameraCalibration, SkillError> {
        res_from_abi(self.inner.calibration(RStr::from_str(camera)))
    }
    /// Index of the clip (stage) being worked on.
    pub fn current_clip(&self) -> usize {
        self.inner.current_clip() as usize
    }
    /// Estimated pose of clip `index` (from the task file, with estimation error).
    pub fn clip(&self, index: usize) -> Option<ClipEstimate> {
        self.inner.clip(index as u32).into_option()
    }
    /// Number of clips.
    pub fn clip_count(&self) -> usize {
        self.inner.clip_count() as usize
    }
    /// The exact clip pose: a privileged capability only the simulator grants.
    pub fn privileged_clip_pose(&self, index: usize) -> Result<ClipEstimate, SkillError> {
        res_from_abi(self.inner.privileged_clip_pose(index as u32))
    }
    /// A uniform random number in [0, 1) from the host's seeded generator (so that episodes
    /// replay exactly).
    pub fn random_unit(&mut self) -> f64 {
        self.inner.random_unit()
    }
    /// A standard normal sample from the host's seeded generator.
    pub fn random_normal(&mut self) -> f64 {
        self.inner.random_normal()
    }
    /// The latest encoder features of `camera` on the host's blackboard, if any.
    pub fn features(&self, camera: &str) -> Option<Features> {
        self.inner
            .features(RStr::from_str(camera), ROption::RNone)
            .into_option()
            .map(Features::from)
    }
    /// The encoder features of frame `frame_id` of `camera`, if still on the blackboard.
    pub fn features_at(&self, camera: &str, frame_id: u64) -> Option<Features> {
        self.inner
            .features(RStr::from_str(camera), ROption::RSome(frame_id))
            .into_option()
            .map(Features::from)
    }
    /// Runs the host's model `model` (a manifest name) on `inputs` and returns its outputs.
    /// Models run in the host, so plugins need no ONNX Runtime of their own.
    pub fn infer(&mut self, model: &str, inputs: Vec<Tensor>) -> Result<Vec<Tensor>, SkillError> {
        let r = self
            .inner
            .infer(RStr::from_str(model), tensors_to_abi(inputs));
        res_from_abi::<_, _>(r.map(tensors_from_abi))
    }
    /// Runs the head `model`, whose manifest names the cameras it reads: the host binds the
    /// latest features of each (`features_CAMERA`) from its blackboard, so they never cross
    /// the boundary; `inputs` are the others (e.g. `z`).
    pub fn infer_head(
        &mut self,
        model: &str,
        inputs: Vec<Tensor>,
    ) -> Result<Vec<Tensor>, SkillError> {
        let r = self
            .inner
            .infer_head(RStr::from_str(model), tensors_to_abi(inputs));
        res_from_abi::<_, _>(r.map(tensors_from_abi))
    }
    /// The manifest (TOML text) of the host's model `model`: its inputs, cameras, action scale.
    pub fn model_manifest(&self, model: &str) -> Result<String, SkillError> {
        res_from_abi::<RString, RString>(self.inner.model_manifest(RStr::from_str(model)))
            .map(RString::into_string)
    }
    /// The host's clock (s): simulated time in the simulator, wall time on a robot.
    pub fn now(&self) -> f64 {
        self.inner.now()
    }
    /// The scheduler's control period (s): one tick lasts at least this long.
    pub fn control_period(&self) -> f64 {
        self.inner.control_period()
    }
    /// Whether the host wants the call to end (operator stop, watchdog): return soon.
    pub fn cancelled(&self) -> bool {
        self.inner.cancelled()
    }
    /// Writes a message to the host's log at `level`, attributed to the running plugin.
    pub fn log(&self, level: Level, message: &str) {
        self.inner.log(level as u8, RStr::from_str(message));
    }
    /// Writes a warning to the host's log (shown by default).
    pub fn warn(&self, message: &str) {
        self.log(Level::Warn, message);
    }
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "non-string panic payload".to_string())
}

/// The environment variable that makes a panic inside a plugin call print the default report
/// (with a backtrace when `RUST_BACKTRACE` is set) on stderr as well.
pub const PLUGIN_BACKTRACE_ENV: &str = "TETHER_PLUGIN_BACKTRACE";

thread_local! {
    /// Set while this thread runs a guarded plugin call.
    static IN_GUARD: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
    /// Where the last guarded panic on this thread happened (`file:line:column`).
    static PANIC_AT: std::cell::RefCell<Option<String>> = const { std::cell::RefCell::new(None) };
}

/// Installs, once per copy of `std` (each plugin library links its own), a panic hook that is
/// quiet inside guarded calls and the previous hook everywhere else.
///
/// Why: the default hook prints the report, and under `RUST_BACKTRACE` resolves a backtrace,
/// inside the plugin call, so the time counts against the host's watchdog deadline: a panic
/// in a loaded machine was judged a timeout and its message lost (session 27). The panic's
/// location goes into the error instead; `TETHER_PLUGIN_BACKTRACE=1` restores the report.
fn install_quiet_hook() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let previous = std::panic::take_hook();
        let verbose =
            std::env::var_os(PLUGIN_BACKTRACE_ENV).is_some_and(|v| !v.is_empty() && v != "0");
        std::panic::set_hook(Box::new(move |info| {
            if IN_GUARD.with(|g| g.get()) {
                let at = info.location().map(|l| l.to_string());
                PANIC_AT.with(|p| *p.borrow_mut() = at);
                if !verbose {
                    return;
                }
            }
            previous(info);
        }));
    });
}

/// Runs `f`, turning a panic into a `SkillError` that says where it happened (abi_stable
/// aborts on a panic that crosses the boundary; we never let one reach it).
pub(crate) fn guard<T>(
    what: &str,
    f: impl FnOnce() -> Result<T, SkillError>,
) -> Result<T, SkillError> {
    install_quiet_hook();
    let outer = IN_GUARD.with(|g| g.replace(true));
    let result = catch_unwind(AssertUnwindSafe(f));
    IN_GUARD.with(|g| g.set(outer));
    match result {
        Ok(r) => r,
        Err(payload) => {
            let at = PANIC_AT
                .with(|p| p.borrow_mut().take())
                .map(|l| format!(" at {l}"))
                .unwrap_or_default();
            Err(SkillError::new(
                ErrorKind::Panic,
                format!(
                    "panicked in {what}{at}: {} (set {PLUGIN_BACKTRACE_ENV}=1 for a backtrace)",
                    panic_message(&*payload)
                ),
            ))
        }
    }
}

/// Parses a skill's TOML table into its typed configuration: an error names the skill, says
/// what is wrong and carries the dotted key it is about.
pub fn parse_config<C: DeserializeOwned + Default>(
    skill: &str,
    toml_text: &str,
) -> Result<C, SkillError> {
    if toml_text.trim().is_empty() {
        return Ok(C::default());
    }
    let de = toml::Deserializer::new(toml_text);
    serde_path_to_error::deserialize::<_, C>(de).map_err(|e| {
        let key = e.path().to_string();
        let inner = e.into_inner();
        let msg = inner.message().trim().to_string();
        let err = SkillError::config(if key == "." || key.is_empty() {
            format!("{skill}: {msg}")
        } else {
            format!("{skill}: {key}: {msg}")
        });
        if key == "." || key.is_empty() {
            err
        } else {
            err.at_key(key)
        }
    })
}

/// The JSON schema of a configuration type.
pub fn config_schema<C: schemars::JsonSchema>() -> String {
    serde_json::to_string(&schemars::schema_for!(C)).unwrap_or_else(|_| "{}".into())
}

/// Wraps a plugin's primitive for the ABI, catching panics.
#[doc(hidden)]
pub struct GuardedPrimitive<P>(pub P);

impl<P: Primitive> PrimitiveAbi for GuardedPrimitive<P> {
    fn start(&mut self, hw: HardwareMut<'_>) -> RResult<(), SkillErrorAbi> {
        res_to_abi(guard("start", || self.0.start(&mut Hardware::new(hw))))
    }
    fn tick(&mut self, hw: HardwareMut<'_>) -> RResult<TickStatusAbi_NE, SkillErrorAbi> {
        res_to_abi(guard("tick", || {
            Ok(TickStatusAbi_NE::new(
                match self.0.tick(&mut Hardware::new(hw))? {
                    Status::Running => TickStatusAbi::Running,
                    Status::Succeeded => TickStatusAbi::Succeeded,
                    Status::Failed(why) => TickStatusAbi::Failed(why.into()),
                },
            ))
        }))
    }
    fn stop(&mut self, hw: HardwareMut<'_>, ending: &EndingAbi) {
        let ending = Ending::from_abi(ending);
        let _ = guard("stop", || {
            self.0.stop(&mut Hardware::new(hw), &ending);
            Ok(())
        });
    }
}

/// Wraps a plugin's selector for the ABI, catching panics.
#[doc(hidden)]
pub struct GuardedSelector<S>(pub S);

impl<S: Selector> SelectorAbi for GuardedSelector<S> {
    fn reset(&mut self, task: &TaskInfoAbi) -> RResult<(), SkillErrorAbi> {
        let task = TaskInfo::from(task);
        res_to_abi(guard("reset", || self.0.reset(&task)))
    }
    fn decide(
        &mut self,
        view: SelectorViewAbi<'_>,
        hw: HardwareMut<'_>,
    ) -> RResult<DecisionAbi_NE, SkillErrorAbi> {
        res_to_abi(guard("decide", || {
            let history: Vec<&str> = view.history.iter().map(|s| s.as_str()).collect();
            let v = SelectorView {
                clip_index: view.clip_index as usize,
                clip_count: view.clip_count as usize,
                history: &history,
                tcp_z: view.tcp_z,
            };
            Ok(DecisionAbi_NE::new(
                match self.0.decide(&v, &mut Hardware::new(hw))? {
                    Decision::Run(name) => DecisionAbi::Run(name.into()),
                    Decision::Act(t, g) => DecisionAbi::Act(t, g),
                    Decision::Finish => DecisionAbi::Finish,
                },
            ))
        }))
    }
    fn observe_outcome(&mut self, primitive: RStr<'_>, ending: &EndingAbi) {
        let ending = Ending::from_abi(ending);
        let _ = guard("observe_outcome", || {
            self.0.observe_outcome(primitive.as_str(), &ending);
            Ok(())
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outcome_tokens_are_right_aligned_and_keep_the_last_ones() {
        let f = || Ending::Failed("not in".into());
        assert_eq!(outcome_tokens(&[], 6), [0.0; 6]);
        assert_eq!(
            outcome_tokens(&[Ending::Succeeded, f()], 6),
            [0.0, 0.0, 0.0, 0.0, 1.0, 2.0]
        );
        let long = [
            f(),
            Ending::Succeeded,
            Ending::TickBudget,
            f(),
            f(),
            f(),
            f(),
        ];
        assert_eq!(outcome_tokens(&long, 6), [1.0, 2.0, 2.0, 2.0, 2.0, 2.0]);
    }

    #[test]
    fn a_guarded_panic_says_where_and_what_and_the_thread_goes_on() {
        let e = guard("tick", || -> Result<(), SkillError> {
            panic!("boom {}", 7)
        })
        .expect_err("a panic is an error");
        assert_eq!(e.kind, ErrorKind::Panic);
        let at = format!("panicked in tick at {}:", file!());
        let rest = e
            .message
            .split_once(&at)
            .unwrap_or_else(|| panic!("names {at}: {}", e.message))
            .1;
        let line: usize = rest
            .split(':')
            .next()
            .and_then(|l| l.parse().ok())
            .expect("a line");
        assert!(
            include_str!("plugin.rs")
                .lines()
                .nth(line - 1)
                .is_some_and(|l| l.contains("panic!(\"boom")),
            "line {line} is the panic: {}",
            e.message
        );
        assert!(e.message.contains("boom 7"), "{}", e.message);
        assert!(
            !IN_GUARD.with(|g| g.get()),
            "the flag is cleared after the call"
        );
        assert_eq!(guard("tick", || Ok(3)).expect("a call that returns"), 3);
    }

    #[test]
    fn a_guarded_error_passes_through_unchanged() {
        let e = guard("start", || -> Result<(), SkillError> {
            Err(SkillError::config("bad key"))
        })
        .expect_err("an error");
        assert_eq!(e.message, "bad key");
    }
}
