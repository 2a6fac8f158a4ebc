//! An episode replayed from its seed with a 5 Hz [`Tap`] around the simulator: the same
//! episode `tether run` runs (the tap changes nothing of it), with every camera's frame every
//! 0.2 s, for `tether render --at`.

use tether_runtime::context::HostContext;
use tether_runtime::outcome::EpisodeResult;
use tether_runtime::perception::Perception;
use tether_runtime::record::{Proposal, Verdict};
use tether_runtime::registry::Registry;
use tether_runtime::scheduler::{run_episode, Hooks, Oracle};
use tether_runtime::tap::{Tap, TapFrame};
use tether_runtime::task::Task;

/// The frame rate of a replay (Hz).
pub const FPS: f64 = 5.0;

/// A decision of the replayed episode.
pub struct Decided {
    /// The cameras at the moment it was taken.
    pub frame: TapFrame,
    /// The clip.
    pub clip: usize,
    /// The primitive the selector chose.
    pub primitive: String,
}

/// Accepts every decision (the episode is the selector's own) and keeps its moment.
#[derive(Default)]
struct Watch {
    decisions: Vec<Decided>,
    error: Option<String>,
}

impl Oracle for Watch {
    fn decide(&mut self, ctx: &mut HostContext, p: &Proposal) -> Verdict {
        match ctx.backend_as_mut::<Tap>().map(Tap::snapshot) {
            Some(Ok(frame)) => self.decisions.push(Decided {
                frame,
                clip: p.clip,
                primitive: p.proposed.clone(),
            }),
            Some(Err(e)) => {
                self.error.get_or_insert(e.to_string());
            }
            None => {
                self.error.get_or_insert("the backend is not tapped".into());
            }
        }
        Verdict::Accept
    }
}

/// An episode and what its cameras saw.
pub struct Replay {
    /// The episode record (equal to `tether run`'s for the same task, selector and seed).
    pub result: EpisodeResult,
    /// The camera names, in the order of each frame's images.
    pub cameras: Vec<String>,
    /// Every 0.2 s of the episode, oldest first.
    pub frames: Vec<TapFrame>,
    /// Every decision, in order (the i-th ran as the record's i-th primitive).
    pub decisions: Vec<Decided>,
}

impl Replay {
    /// The picture of the episode (`strip.rs`): the side and top cameras at every decision.
    pub fn strip(&self, per_row: usize) -> tether_sim::Image {
        let show: Vec<usize> = ["side", "top"]
            .iter()
            .filter_map(|c| self.cameras.iter().position(|n| n == c))
            .collect();
        let moments: Vec<crate::strip::Moment> = self
            .decisions
            .iter()
            .enumerate()
            .map(|(i, d)| crate::strip::Moment {
                frame: d.frame.clone(),
                clip: d.clip,
                primitive: d.primitive.clone(),
                outcome: self.result.primitives.get(i).map(|r| r.outcome.to_string()),
            })
            .collect();
        crate::strip::strip(&moments, &show, per_row)
    }

    /// The frame nearest to `time` (s on the episode's clock), if the episode lasted that long
    /// (within half a period).
    pub fn at(&self, time: f64) -> Option<&TapFrame> {
        let nearest = self
            .frames
            .iter()
            .min_by(|a, b| (a.time - time).abs().total_cmp(&(b.time - time).abs()))?;
        ((nearest.time - time).abs() <= 0.5 / FPS + 1e-9).then_some(nearest)
    }
}

/// Runs the episode of `task` from `seed` with `selector` (its table from the task when it is
/// the task's own) on the simulator, recording every camera.
pub fn replay(
    registry: &Registry,
    task: &Task,
    selector: &str,
    seed: u64,
    perception: Option<&Perception>,
) -> Result<Replay, String> {
    let sim = crate::cell::sim_hardware(task, seed)?;
    let cameras: Vec<String> = tether_sim::CameraId::ALL
        .iter()
        .map(|c| c.name().to_string())
        .collect();
    let (tap, log) = Tap::new(Box::new(sim), 1.0 / FPS, cameras.clone());
    let mut ctx = HostContext::new(Box::new(tap), task, seed);
    ctx = ctx.with_perception(perception);
    let config = task.selector_config(selector);
    let mut watch = Watch::default();
    let result = run_episode(
        registry,
        task,
        selector,
        &config,
        seed,
        &mut ctx,
        &mut Hooks {
            oracle: Some(&mut watch),
            classify: Some(crate::verdict::classify),
            ..Default::default()
        },
    )
    .map_err(|e| e.to_string())?;
    if let Some(e) = log.error().or(watch.error) {
        return Err(e);
    }
    Ok(Replay {
        result,
        cameras,
        frames: log.drain(),
        decisions: watch.decisions,
    })
}
