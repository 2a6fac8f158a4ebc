//! A clip of a multi-clip layout as the route primitive meets it in an episode: the clips
//! before it routed, the cord grasped at the clip's marker by `pickup` and carried to the
//! route start. The paper recorded its route demonstrations this way, on each of its three
//! clips; `tether collect route` works its layouts through here.

use rand::Rng;
use tether_runtime::context::HostContext;
use tether_runtime::outcome::Outcome;
use tether_runtime::registry::Registry;
use tether_runtime::scheduler::{
    create_primitive, deadline_of, run_primitive, run_primitive_until, Calls, RunError,
};
use tether_runtime::task::Task;
use tether_runtime::watchdog::Shared;
use tether_sim::Scene;
use tether_skill_api::host::PrimitiveHandle;

use crate::demonstrator;
use crate::expert::Roles;
use crate::sim_backend::SimHardware;

/// Why a clip could not be staged.
#[derive(Debug, thiserror::Error)]
pub enum StageError {
    /// A pickup, an insertion or a go_next on the way did not do its job: this scene is
    /// dropped, another one drawn.
    #[error("clip {clip}: {what}")]
    Missed {
        /// The clip it happened at.
        clip: usize,
        /// What did not work.
        what: String,
    },
    /// The primitives could not be set up (a plugin missing, a table refused).
    #[error(transparent)]
    Run(#[from] RunError),
    /// The simulator refused the scene.
    #[error(transparent)]
    Sim(#[from] tether_sim::SimError),
}

/// A layout being worked clip after clip with the task's `pickup` and `go_next`, run as an
/// episode runs them; the insertions are the caller's.
pub struct Stager {
    /// The host context over the layout's simulation.
    pub ctx: HostContext,
    calls: Calls,
    pickup: (String, Shared<PrimitiveHandle>),
    go_next: (String, Shared<PrimitiveHandle>),
    ticks: u32,
}

impl Stager {
    /// A simulation of `scene` (the scene of `task`) from `seed`, at clip 0, nothing in hand,
    /// with `roles`' pickup and go_next built from `task`'s tables.
    pub fn new(
        registry: &Registry,
        task: &Task,
        scene: Scene,
        seed: u64,
        roles: &Roles,
    ) -> Result<Self, StageError> {
        let sim = tether_sim::Sim::new(scene, seed)?;
        let mut ctx = HostContext::new(
            Box::new(SimHardware::new(sim, task.marker_colours())),
            task,
            seed,
        );
        let mut calls = Calls::start(deadline_of(task)).map_err(|e| RunError::Plugin {
            name: roles.pickup.clone(),
            reason: format!("cannot start the plugin thread: {e}"),
        })?;
        let pickup = create_primitive(registry, task, &roles.pickup, &mut calls, &mut ctx)?;
        let go_next = create_primitive(registry, task, &roles.go_next, &mut calls, &mut ctx)?;
        ctx.set_current_clip(0);
        Ok(Self {
            ctx,
            calls,
            pickup: (roles.pickup.clone(), pickup),
            go_next: (roles.go_next.clone(), go_next),
            ticks: task.file.budgets.ticks_per_primitive,
        })
    }

    /// Grasps the cord at clip `clip`'s marker (and carries it where the task's pickup table
    /// says); missed unless it succeeds with the cord in hand.
    pub fn pickup(&mut self, clip: usize) -> Result<(), StageError> {
        self.ctx.set_current_clip(clip);
        let (name, p) = &self.pickup;
        let (_, outcome) = run_primitive(p, name, self.ticks, &mut self.ctx, &mut self.calls, None);
        if outcome.succeeded() && self.ctx.backend().holding() {
            Ok(())
        } else {
            Err(StageError::Missed {
                clip,
                what: format!("{name}: {outcome}"),
            })
        }
    }

    /// Brings this context to clip `clip` as [`stage`] does, with `insert` (which says whether
    /// it routed the cord) in place of the demonstrator; `what` says why a clip was missed.
    pub fn stage_with(
        mut self,
        clip: usize,
        mut insert: impl FnMut(&mut HostContext, usize) -> bool,
        what: &str,
    ) -> Result<HostContext, StageError> {
        for i in 0..clip {
            self.pickup(i)?;
            if !insert(&mut self.ctx, i) {
                return Err(StageError::Missed {
                    clip: i,
                    what: what.into(),
                });
            }
            self.go_next(i)?;
        }
        self.pickup(clip)?;
        Ok(self.ctx)
    }

    /// Runs `task`'s primitive `name` from here for at most `ticks` ticks, as an episode runs
    /// it (a fresh instance each call), ended early after the first tick at which `until`
    /// holds; the ticks it ran and how it ended.
    pub fn run_until(
        &mut self,
        registry: &Registry,
        task: &Task,
        name: &str,
        ticks: u32,
        until: &mut dyn FnMut(&HostContext) -> bool,
    ) -> Result<(u32, Outcome), StageError> {
        let p = create_primitive(registry, task, name, &mut self.calls, &mut self.ctx)?;
        Ok(run_primitive_until(
            &p,
            name,
            ticks,
            &mut self.ctx,
            &mut self.calls,
            None,
            until,
        ))
    }

    /// Releases the cord and moves on from clip `clip`; missed unless it succeeds with every
    /// clip up to `clip` still routed.
    pub fn go_next(&mut self, clip: usize) -> Result<(), StageError> {
        self.ctx.set_current_clip(clip);
        let (name, p) = &self.go_next;
        let (_, outcome) = run_primitive(p, name, self.ticks, &mut self.ctx, &mut self.calls, None);
        let missed = |what: String| StageError::Missed { clip, what };
        if !outcome.succeeded() {
            return Err(missed(format!("{name}: {outcome}")));
        }
        let routed = self.ctx.judge().unwrap_or_default();
        if let Some(lost) = (0..=clip).find(|&j| !routed.get(j).copied().unwrap_or(false)) {
            return Err(missed(format!("clip {lost} came out")));
        }
        self.ctx.set_current_clip(clip + 1);
        Ok(())
    }
}

/// Brings a host context over `scene` (the scene of `task`) to clip `clip`: for every clip
/// before it, `pickup`, an insertion by the demonstrator and `go_next`, each of which must do
/// its job and leave every clip so far routed; then `pickup` at clip `clip`, the cord in
/// hand.
pub fn stage(
    registry: &Registry,
    task: &Task,
    scene: Scene,
    seed: u64,
    clip: usize,
    roles: &Roles,
    rng: &mut impl Rng,
) -> Result<HostContext, StageError> {
    let s = Stager::new(registry, task, scene, seed, roles)?;
    s.stage_with(
        clip,
        |ctx, i| demonstrator::insert(ctx, i, rng),
        "the demonstrator's insertion left the cord out",
    )
}
