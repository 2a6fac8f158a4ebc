//! What episodes and primitives end with: typed outcomes and failure classes (serde
//! snake_case), shared by the scheduler, the recorder and the evaluation tables.

use serde::{Deserialize, Serialize};

/// How one primitive ended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum Outcome {
    /// Done, by the primitive's own judgement.
    Succeeded,
    /// The primitive gave up.
    Failed {
        /// Its reason.
        reason: String,
    },
    /// It used every tick of its budget and was stopped.
    TickBudget,
    /// The safety layer refused one of its commands (the arm was stopped); it cannot have
    /// succeeded, whatever it said.
    Refused {
        /// What was refused.
        reason: String,
    },
    /// It returned an error or panicked; the episode ends.
    Error {
        /// The error.
        message: String,
    },
    /// A call into it ran past the watchdog's deadline; the arm was stopped, the episode ends.
    Timeout {
        /// What the watchdog saw.
        message: String,
    },
}

impl Outcome {
    /// Whether the primitive succeeded.
    pub fn succeeded(&self) -> bool {
        matches!(self, Outcome::Succeeded)
    }

    /// Whether the outcome ends the episode (an error or a timeout).
    pub fn ends_episode(&self) -> bool {
        matches!(self, Outcome::Error { .. } | Outcome::Timeout { .. })
    }
}

impl std::fmt::Display for Outcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Outcome::Succeeded => write!(f, "succeeded"),
            Outcome::Failed { reason } => write!(f, "failed: {reason}"),
            Outcome::TickBudget => write!(f, "tick_budget"),
            Outcome::Refused { reason } => write!(f, "refused: {reason}"),
            Outcome::Error { message } => write!(f, "error: {message}"),
            Outcome::Timeout { message } => write!(f, "timeout: {message}"),
        }
    }
}

/// Why an episode failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailureClass {
    /// A primitive, episode or per-clip budget ran out.
    Budget,
    /// A plugin returned an error or panicked.
    PluginError,
    /// A plugin call ran past the watchdog's deadline.
    PluginTimeout,
    /// The encoder could not produce features.
    Perception,
    /// The operator stopped the episode.
    OperatorStop,
    /// The selector asked for a primitive no plugin provides.
    UnknownPrimitive,
    /// No pickup succeeded on the first unrouted clip.
    PickupMissed,
    /// The stage was advanced while the clip was not routed (the paper's main failure).
    GoNextUnrouted,
    /// The clip was routed when the stage advanced, and lost later.
    ClipLost,
    /// Some clip is not routed at the end, for no other reason found.
    NotRouted,
    /// The backend cannot judge (no simulator, no operator verdict).
    Unjudged,
    /// The hardware stopped the arm and will not move it again this episode (a robot
    /// server's error or timeout, a camera that stopped).
    HardwareFault,
}

impl FailureClass {
    /// The snake_case name, as in the records.
    pub fn as_str(self) -> &'static str {
        match self {
            FailureClass::Budget => "budget",
            FailureClass::PluginError => "plugin_error",
            FailureClass::PluginTimeout => "plugin_timeout",
            FailureClass::Perception => "perception",
            FailureClass::OperatorStop => "operator_stop",
            FailureClass::UnknownPrimitive => "unknown_primitive",
            FailureClass::PickupMissed => "pickup_missed",
            FailureClass::GoNextUnrouted => "go_next_unrouted",
            FailureClass::ClipLost => "clip_lost",
            FailureClass::NotRouted => "not_routed",
            FailureClass::Unjudged => "unjudged",
            FailureClass::HardwareFault => "hardware_fault",
        }
    }
}

impl std::fmt::Display for FailureClass {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// How one primitive run ended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PrimitiveRun {
    /// Its name (`act` for a selector's direct action).
    pub name: String,
    /// Clip it worked on.
    pub clip: usize,
    /// Ticks it took.
    pub ticks: u32,
    /// How it ended.
    pub outcome: Outcome,
    /// Whether its clip's stage was achieved when it ended, as the backend judges (none
    /// without a judge).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub achieved: Option<bool>,
}

/// The record of one episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeResult {
    /// Task name.
    pub task: String,
    /// Selector name.
    pub selector: String,
    /// Backend name.
    pub backend: String,
    /// Seed.
    pub seed: u64,
    /// Routed through every clip, as judged by the backend or the operator.
    pub success: bool,
    /// What went wrong, when it did.
    pub failure_class: Option<FailureClass>,
    /// Details of the failure.
    pub failure_detail: Option<String>,
    /// The clip at which the episode failed: the first one not routed at the end, or the one
    /// being worked on when it stopped.
    pub failed_clip: Option<usize>,
    /// The plugin a `plugin_error` or `plugin_timeout` names.
    pub failed_plugin: Option<String>,
    /// Per clip, routed at the end (empty when nobody judged).
    pub routed: Vec<bool>,
    /// Who judged `routed`: `backend` (a simulator's truth) or `operator` (a person, on a real
    /// arm); `None` when nobody did.
    #[serde(default)]
    pub judged_by: Option<String>,
    /// Every primitive run, in order.
    pub primitives: Vec<PrimitiveRun>,
    /// Seconds on the backend's clock from the start of the episode.
    pub duration: f64,
    /// TCP speed when the episode ended (m/s): zero after any stop.
    pub final_tcp_speed: f64,
    /// Commands the safety layer refused or changed.
    pub safety_events: Vec<String>,
    /// Fingerprint of the final backend state (bit-exact replays give the same).
    pub state_digest: Option<String>,
}
