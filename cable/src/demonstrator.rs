//! The simulated teleoperator: it sees the truth (clip pose, cord) and commands 4-D twists in
//! the gripper frame at 5 Hz through the host's safety layer, as the paper's human did.

use rand::Rng;
use rand_distr::{Distribution, Normal, StandardNormal};
use tether_sim::Vec3;
use tether_skill_api::host::HostHardware;
use tether_skill_api::{Image, Twist4};

use crate::sim_backend::SimHardware;
use tether_runtime::context::HostContext;

/// The simulation behind `ctx`: the demonstrator sees the truth, as the paper's operator sees
/// the scene.
fn sim(ctx: &HostContext) -> &tether_sim::Sim {
    ctx.backend_as::<SimHardware>()
        .expect("demonstrations run on the simulator backend")
        .sim()
}

/// Cameras recorded with every step: both wrist cameras (the policy's) and the side camera
/// (the ablation's).
pub const CAMERAS: [&str; 3] = ["wrist45", "wrist225", "side"];

/// Physical size of one normalised action unit (m/s, m/s, m/s, rad/s), recorded in the
/// dataset and carried into the model's manifest.
pub const ACTION_SCALE: [f64; 4] = [0.08, 0.08, 0.08, 0.5];

/// Fastest the demonstrator moves (m/s) and turns (rad/s).
const V_MAX: f64 = 0.06;
const W_MAX: f64 = 0.4;
/// Most control steps in one demonstration.
const MAX_STEPS: usize = 100;
/// Distance at which a waypoint counts as reached (m). The press too by default, so its draw
/// begins anywhere 3-8 mm over the table (median 4.4 mm in `data/route_pose`), and a learned
/// route that begins it at the top of that band drags the cord over the jaws
/// (docs/experiments.md, session 39): [`Knobs::press_within`] tightens it.
pub const ARRIVED: f64 = 0.005;

/// The two kinds of demonstration of the paper.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DemoKind {
    /// Straight to a successful insertion.
    Insertion,
    /// First into a failure state (the cord beside the clip, or a partial insertion), then a
    /// recovery; only the recovery is for training.
    Recovery,
    /// The operator takes over from wherever a learned route left the arm (its ticks are not
    /// recorded): a lift clear of the clip (not for training: it only hands over), then a new
    /// aimed try as after a failed one. The learned route's own states, labelled by the
    /// teacher, as in DAgger.
    Takeover,
}

impl DemoKind {
    /// Its name in the dataset.
    pub fn name(self) -> &'static str {
        match self {
            DemoKind::Insertion => "insertion",
            DemoKind::Recovery => "recovery",
            DemoKind::Takeover => "takeover",
        }
    }
}

/// One recorded control step: what the cameras saw, where the TCP was, what was commanded.
#[derive(Clone, Debug)]
pub struct DemoStep {
    /// Frames of `CAMERAS`, in that order.
    pub images: Vec<Image>,
    /// TCP x, y, z, yaw (base frame).
    pub tcp: [f64; 4],
    /// The way the cord comes into the clip, in the gripper frame ([`tether_skill_api::cord_from`]).
    pub cord_from: [f64; 2],
    /// The TCP in the clip's estimated frame ([`tether_skill_api::tcp_in_clip`]).
    pub tcp_in_clip: [f64; 3],
    /// The twist commanded, in the gripper frame (m/s, rad/s).
    pub action: [f64; 4],
    /// Whether this step is demonstration to learn from (false while reaching a failure).
    pub train: bool,
}

/// A finished demonstration.
#[derive(Clone, Debug)]
pub struct Demo {
    /// Its kind.
    pub kind: DemoKind,
    /// Its steps.
    pub steps: Vec<DemoStep>,
    /// Whether the cord ended in the clip (the simulator's judgement).
    pub success: bool,
}

struct Waypoint {
    /// Target in the clip frame (m).
    at: Vec3,
    /// Whether steps toward it are for training.
    train: bool,
    /// Steps to hold still once there.
    hold: usize,
    /// Fastest approach (m/s).
    speed: f64,
    /// Distance at which it counts as reached (m).
    within: f64,
}

impl Waypoint {
    /// A waypoint approached at full speed.
    fn new(at: Vec3, train: bool, hold: usize) -> Self {
        Self {
            at,
            train,
            hold,
            speed: V_MAX,
            within: ARRIVED,
        }
    }

    /// The same, approached at `speed` at most.
    fn at_speed(self, speed: f64) -> Self {
        Self { speed, ..self }
    }

    /// The same, reached only within `within` (m).
    fn within(self, within: f64) -> Self {
        Self { within, ..self }
    }
}

/// Speed of the press from hover height to the table (m/s): slower than the transfer, as an
/// operator presses, and so that the descent through the clip's height is seen in several
/// frames rather than one.
const PRESS_SPEED: f64 = 0.03;

/// Insertion tries before the demonstrator gives up (a retry is a recovery it shows).
pub const TRIES: usize = 3;

/// Where the press lands along the slot, past the clip (m): close enough that the cord runs
/// steeply down into the slot, clear of the jaws' end (12 mm) with the fingers. Chosen with
/// `examples/demo_probe` (docs/experiments.md): closer got the cord in more often on the first
/// try, down to where the fingers meet the jaws.
pub const PRESS_X: f64 = 0.028;

/// How much closer each retry presses (m).
pub const RETRY_CLOSER: f64 = 0.003;

/// How far the draw pulls along the slot after the press (m).
const DRAW: f64 = 0.035;

/// Where the draw ends at the nearest (m past the clip): past the 5 cm where the `route`
/// primitive looks for a still head by more than the 5 mm within which a waypoint counts as
/// reached, whatever the jitter and the retries closer to the clip.
const DRAW_END_MIN: f64 = 0.058;

/// Steps the operator holds still once the cord is in.
const HOLD_IN: usize = 3;

/// Small moves about the end of a draw that left the cord out, before the lift and retry.
pub const WIGGLES: usize = 3;

/// How far the aim moves per metre of cord offset at the slot, and its largest offset (m).
const AIM_GAIN: f64 = 1.0;
const AIM_MAX: f64 = 0.03;

/// An aim this far off the slot axis (m) means the cord meets the slot steeply, pulled
/// across it from a clip to one side: the demonstrator then hooks it (see [`insertion_plan`]).
const HOOK_FROM: f64 = 0.005;

/// With [`Hook::Always`], how far off the slot axis every press lands at the least (m).
const HOOK_ALWAYS_AIM: f64 = 0.006;

/// When the demonstrator hooks the cord into the slot (see [`insertion_plan`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Hook {
    /// Only where the cord meets the slot steeply: the aim more than 5 mm off the axis.
    #[default]
    Steep,
    /// On every try: an aim nearer the axis than 6 mm is pushed out to 6 mm on the side away
    /// from where the cord crosses the slot line, so every press hooks. The teacher routes
    /// more often so (docs/experiments.md, session 30), and its demonstrations show one motion
    /// instead of two chosen by a few millimetres of the cord's crossing.
    Always,
}

impl Hook {
    /// The name `tether collect route --hook` takes.
    pub fn name(self) -> &'static str {
        match self {
            Hook::Steep => "steep",
            Hook::Always => "always",
        }
    }
}

/// The press's aim sideways of the slot axis (m, clip frame) from the previous aim and where
/// the cord crosses the slot line (`off`): shifted so that the cord crosses it, and with
/// [`Hook::Always`] kept at least 6 mm off the axis, on the side away from the cord.
fn aim_for(aim: f64, off: f64, hook: Hook) -> f64 {
    let aim = (aim - AIM_GAIN * off).clamp(-AIM_MAX, AIM_MAX);
    match hook {
        Hook::Always if aim.abs() < HOOK_ALWAYS_AIM => -HOOK_ALWAYS_AIM.copysign(off),
        _ => aim,
    }
}

/// Where the hook's sweep ends (m): this far past the slot axis, on the side the cord comes
/// from.
const HOOK_PAST: f64 = 0.003;

/// A demonstration whose cord went in this far short of its draw's end (m) draws on to it
/// before holding still; a wiggle about the draw's end stays within it.
const DRAWN_ON: f64 = 0.01;

/// What one demonstration works on and keeps.
#[derive(Clone, Copy, Debug)]
struct Session {
    /// The clip inserted into (index in the scene).
    clip: usize,
    /// Whether each step's camera frames are kept (not when the insertion only sets a scene up).
    images: bool,
    /// When it hooks.
    hook: Hook,
    /// Whether the first try presses from where the arm is, without a lift or a hover of its
    /// own: a takeover from a learned route stopped as it was about to press.
    from_here: bool,
    /// What it aims in, what it sees and how long it may take.
    knobs: Knobs,
}

/// How well the demonstrator sees where the cord crosses the slot line (its aim rule's input):
/// what a route must read from its images to do what the teacher does.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum CordSight {
    /// As it is (the teacher of the route data).
    #[default]
    Truth,
    /// With a Gaussian error of this standard deviation (m) at each look.
    Noisy(f64),
    /// Not at all: it presses at its own jittered aim, never hooks, never shifts.
    Blind,
    /// Not at all, but as if the cord always crossed this far (m) to the clip frame's +y: every
    /// try shifts the aim by the same amount to -y (and hooks once it is 5 mm off), whatever
    /// the cord does. A rule of what the learner sees (its pose in the clip frame) only.
    Fixed(f64),
    /// Not at all, but as if the cord crossed this far (m) to a side drawn at random at each
    /// look: every try hooks to a side that is a coin's, not the cord's.
    RandomSide(f64),
}

/// What a demonstration aims in, what it sees of the cord and how many steps it may take: the
/// teacher of the route data by default; the others measure what it relies on
/// (`examples/teacher_episodes`, `examples/entry_probe`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Knobs {
    /// Which pose of the clip it aims in.
    pub frame: ClipFrame,
    /// How well it sees where the cord crosses the slot line.
    pub sight: CordSight,
    /// Most 5 Hz steps (every try included) before it gives up.
    pub max_steps: usize,
    /// Small moves about the press point after a draw that left the cord out.
    pub wiggles: usize,
    /// Where the first try presses along the slot, past the clip (m), before its jitter.
    pub press_x: f64,
    /// How much closer to the clip each retry presses (m).
    pub retry_closer: f64,
    /// How close to its 3 mm depth the press comes before the draw begins (m).
    pub press_within: f64,
}

impl Default for Knobs {
    fn default() -> Self {
        Self {
            frame: ClipFrame::Truth,
            sight: CordSight::Truth,
            max_steps: MAX_STEPS,
            wiggles: WIGGLES,
            press_x: PRESS_X,
            retry_closer: RETRY_CLOSER,
            press_within: ARRIVED,
        }
    }
}

/// Which pose of the clip the demonstrator aims its waypoints in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ClipFrame {
    /// The simulator's true pose: the teacher of the route data.
    #[default]
    Truth,
    /// The estimate the host hands to primitives (a detector's error, the task's
    /// `[estimation]`): what a route without privileged pose knows of the clip before it
    /// looks. The cord and the verdict it still sees as they are.
    Estimate,
}

/// Clip `clip`'s pose as `frame` says.
fn clip_pose(backend: &HostContext, clip: usize, frame: ClipFrame) -> Option<tether_sim::Pose4> {
    match frame {
        ClipFrame::Truth => sim(backend).truth().clips.get(clip).copied(),
        ClipFrame::Estimate => backend
            .clip(clip)
            .map(|c| tether_sim::Pose4::new(c.position[0], c.position[1], 0.0, c.yaw)),
    }
}

/// Where the cord crosses clip `clip`'s slot line, sideways from the slot axis (m, clip
/// frame): what the operator sees when the cord misses.
fn cord_offset(backend: &HostContext, clip: usize) -> Option<f64> {
    cord_offset_in(backend, clip, ClipFrame::Truth)
}

/// Where the cord crosses the slot line as a session sees it (see [`CordSight`]).
fn seen_offset(backend: &HostContext, session: Session, rng: &mut impl Rng) -> Option<f64> {
    let off = cord_offset_in(backend, session.clip, session.knobs.frame);
    match session.knobs.sight {
        CordSight::Truth => off,
        CordSight::Noisy(sigma) => off.map(|o| o + sigma * rng.sample::<f64, _>(StandardNormal)),
        CordSight::Blind => None,
        CordSight::Fixed(c) => off.map(|_| c),
        CordSight::RandomSide(c) => off.map(|_| if rng.gen_bool(0.5) { c } else { -c }),
    }
}

/// [`cord_offset`] in the clip's pose as `frame` says.
fn cord_offset_in(backend: &HostContext, clip: usize, frame: ClipFrame) -> Option<f64> {
    let clip = clip_pose(backend, clip, frame)?;
    sim(backend)
        .truth()
        .cord
        .iter()
        .map(|p| clip.to_local(p))
        .filter(|q| q.x.abs() < 0.01)
        .min_by(|a, b| a.y.abs().total_cmp(&b.y.abs()))
        .map(|q| q.y)
}

/// Drives to each waypoint in turn with 5 Hz twists, recording every step. Returns false if
/// the step budget ran out or a command was refused.
fn follow(
    backend: &mut HostContext,
    session: Session,
    plan: &[Waypoint],
    steps: &mut Vec<DemoStep>,
    rng: &mut impl Rng,
) -> bool {
    let Some(clip) = clip_pose(backend, session.clip, session.knobs.frame) else {
        return false;
    };
    let noise = Normal::new(0.0, 0.006).expect("positive sigma");
    let mut held = 0;
    let mut k = 0;
    while k < plan.len() {
        if steps.len() >= session.knobs.max_steps {
            return false;
        }
        let wp = &plan[k];
        let tcp = sim(backend).tcp_pose();
        let target = clip.to_world(&wp.at);
        let e = target - tcp.position;
        let arrived = e.norm() < wp.within;
        if arrived && held >= wp.hold {
            k += 1;
            held = 0;
            continue;
        }
        // Full speed toward the waypoint until close, then proportional: a steady motion whose
        // direction and speed follow from where the arm is, so the policy can learn it.
        let v = if arrived {
            held += 1;
            Vec3::zeros()
        } else if e.norm() > 0.2 * wp.speed {
            e * (wp.speed / e.norm())
        } else {
            e / 0.2
        };
        let w = (wrap(clip.yaw - tcp.yaw) / 0.6).clamp(-W_MAX, W_MAX);
        // The gripper frame: base rotated by the TCP yaw (z stays up).
        let (s, c) = tcp.yaw.sin_cos();
        let action = [c * v.x + s * v.y, -s * v.x + c * v.y, v.z, w];
        // Hand tremor perturbs what is executed, not the label: the recorded action is the one
        // intended from the state the arm is actually in (noise injection as in DART).
        let executed = if arrived {
            action
        } else {
            [
                action[0] + noise.sample(rng),
                action[1] + noise.sample(rng),
                action[2] + noise.sample(rng),
                action[3],
            ]
        };
        let images = if session.images {
            CAMERAS
                .iter()
                .filter_map(|cam| backend.capture(cam).ok())
                .collect()
        } else {
            Vec::new()
        };
        let pose = [tcp.position.x, tcp.position.y, tcp.position.z, tcp.yaw];
        // From the clip estimates the learned route gets, not the truth.
        let cord_from =
            tether_skill_api::cord_from_clip(|k| backend.clip(k), session.clip, tcp.yaw)
                .unwrap_or([-1.0, 0.0]);
        // Also from the estimate: what the route plugin can compute where it runs.
        let tcp_in_clip = tether_skill_api::tcp_in_clip_of(
            |k| backend.clip(k),
            session.clip,
            (tcp.position.x, tcp.position.y, tcp.yaw),
        )
        .unwrap_or([0.0; 3]);
        let twist = Twist4 {
            vx: executed[0],
            vy: executed[1],
            vz: executed[2],
            wz: executed[3],
        };
        if backend.send_twist(twist).is_err() {
            return false;
        }
        backend.wait_period();
        steps.push(DemoStep {
            images,
            tcp: pose,
            cord_from,
            tcp_in_clip,
            action,
            train: wp.train,
        });
    }
    true
}

/// Where the TCP is in the true frame of clip `clip` (m).
fn tcp_in_clip(backend: &HostContext, clip: usize) -> Vec3 {
    tcp_in(backend, clip, ClipFrame::Truth)
}

/// [`tcp_in_clip`] in the clip's pose as `frame` says.
fn tcp_in(backend: &HostContext, clip: usize, frame: ClipFrame) -> Vec3 {
    let tcp = sim(backend).tcp_pose().position;
    clip_pose(backend, clip, frame).map_or(tcp, |c| c.to_local(&tcp))
}

fn routed(backend: &HostContext, clip: usize) -> bool {
    backend
        .judge()
        .is_some_and(|r| r.get(clip).copied().unwrap_or(false))
}

/// Runs one demonstration of `kind` on clip `clip` from the backend's current pose, the
/// cord in hand, recording every step with its camera frames. The demonstrator watches the
/// cord: after each press it looks whether the cord is in, and if not, lifts, shifts sideways
/// by where the cord crossed the slot, and tries again.
pub fn demonstrate(
    backend: &mut HostContext,
    clip: usize,
    kind: DemoKind,
    hook: Hook,
    rng: &mut impl Rng,
) -> Demo {
    demonstrate_in(backend, clip, kind, hook, Knobs::default(), rng)
}

/// [`demonstrate`] with other [`Knobs`] (for measuring what the teacher relies on).
pub fn demonstrate_in(
    backend: &mut HostContext,
    clip: usize,
    kind: DemoKind,
    hook: Hook,
    knobs: Knobs,
    rng: &mut impl Rng,
) -> Demo {
    let session = Session {
        clip,
        images: true,
        hook,
        from_here: false,
        knobs,
    };
    run(backend, session, kind, rng)
}

/// Height over the clip (m) below which a learned route counts as pressing: the handover
/// point of [`take_over_at_press`], where `scripts/probe_summary.py` puts a press's start.
pub const PRESS_FROM: f64 = 0.02;

/// Whether the TCP is lower than [`PRESS_FROM`] over clip `clip`'s true frame: a learned
/// route on its way down to press.
pub fn pressing(backend: &HostContext, clip: usize) -> bool {
    sim(backend).truth().clips.get(clip).is_some() && tcp_in_clip(backend, clip).z < PRESS_FROM
}

/// A takeover ([`DemoKind::Takeover`]) from a learned route stopped as it began to press
/// (see [`pressing`]): the teacher's first try applies its aim rule from the learner's own
/// position, where the cord crosses the slot line seen from there, and presses from there;
/// every step is for training. Later tries lift and hover as after any failed try.
pub fn take_over_at_press(
    backend: &mut HostContext,
    clip: usize,
    hook: Hook,
    knobs: Knobs,
    rng: &mut impl Rng,
) -> Demo {
    let session = Session {
        clip,
        images: true,
        hook,
        from_here: true,
        knobs,
    };
    run(backend, session, DemoKind::Takeover, rng)
}

/// An insertion into clip `clip` as [`demonstrate`] makes it, without camera frames: for
/// setting up a scene (the clips before the one demonstrated on). Whether the cord ended in.
pub fn insert(backend: &mut HostContext, clip: usize, rng: &mut impl Rng) -> bool {
    insert_in(backend, clip, Knobs::default(), rng)
}

/// [`insert`] with other [`Knobs`].
pub fn insert_in(backend: &mut HostContext, clip: usize, knobs: Knobs, rng: &mut impl Rng) -> bool {
    run(
        backend,
        Session {
            clip,
            images: false,
            hook: Hook::Steep,
            from_here: false,
            knobs,
        },
        DemoKind::Insertion,
        rng,
    )
    .success
}

fn run(backend: &mut HostContext, session: Session, kind: DemoKind, rng: &mut impl Rng) -> Demo {
    let clip = session.clip;
    let jitter = |rng: &mut dyn rand::RngCore, a: f64| rng.gen_range(-a..a);
    // A human does not hit the same point twice: per-demonstration offsets of a few mm.
    let (dx, mut aim, dx2) = (jitter(rng, 0.006), jitter(rng, 0.004), jitter(rng, 0.006));
    let mut steps = Vec::new();
    let mut ok = true;
    // A partial insertion is recovered by pressing on through the lips; a cord beside the
    // clip needs a lift and a new aim.
    let mut partial = false;
    if kind == DemoKind::Recovery {
        let failure = if rng.gen_bool(0.6) {
            // The cord beside the clip: pressed down 2-3 cm off the slot axis.
            let side = if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
            let off = side * rng.gen_range(0.02..0.03);
            vec![
                Waypoint::new(Vec3::new(0.045 + dx, off, 0.03), false, 0),
                Waypoint::new(Vec3::new(0.045 + dx, off, 0.003), false, 1),
            ]
        } else {
            // A partial insertion: the cord left resting on the jaws.
            partial = true;
            vec![
                Waypoint::new(Vec3::new(0.045 + dx, aim, 0.03), false, 0),
                Waypoint::new(Vec3::new(0.04 + dx, aim, 0.013), false, 1),
            ]
        };
        ok = follow(backend, session, &failure, &mut steps, rng);
    }
    let mut success = false;
    // Where the last insertion's draw ends: every demonstration that gets the cord in ends
    // there or beyond.
    let mut draw_end = None;
    for attempt in 0..TRIES {
        if !ok {
            break;
        }
        // Each retry presses a little closer to the clip.
        let px = session.knobs.press_x + dx - session.knobs.retry_closer * attempt as f64;
        let press_on = partial && attempt == 0;
        let from_here = session.from_here && attempt == 0;
        if from_here {
            // The learner's own state, labelled: the teacher's rule as if it had hovered here.
            aim = tcp_in(backend, clip, session.knobs.frame).y;
            if let Some(off) = seen_offset(backend, session, rng) {
                aim = aim_for(aim, off, session.hook);
            }
        } else if !press_on && (attempt > 0 || kind != DemoKind::Insertion) {
            // Lift clear of the clip, then aim so that the cord crosses the slot. A takeover's
            // first lift is not learned from: the learned route may have been anywhere in its
            // press or draw, where the teacher itself would not lift.
            let here = tcp_in(backend, clip, session.knobs.frame);
            let handover = kind == DemoKind::Takeover && attempt == 0;
            let lift = [Waypoint::new(Vec3::new(here.x, here.y, 0.04), !handover, 0)];
            ok = follow(backend, session, &lift, &mut steps, rng);
            if !ok {
                break;
            }
        }
        if !press_on && !from_here {
            // Hover over the slot, look where the cord crosses it, and aim to pull it across.
            let hover = [Waypoint::new(Vec3::new(px, aim, 0.03), true, 0)];
            ok = follow(backend, session, &hover, &mut steps, rng);
            if !ok {
                break;
            }
            if let Some(off) = seen_offset(backend, session, rng) {
                aim = aim_for(aim, off, session.hook);
            }
        }
        let insertion = insertion_plan(
            px,
            aim,
            (px + DRAW + dx2).max(DRAW_END_MIN),
            session.knobs.press_within,
        );
        draw_end = insertion.last().map(|w| w.at);
        ok = follow(backend, session, &insertion, &mut steps, rng);
        if ok && routed(backend, clip) {
            success = true;
            break;
        }
        if ok {
            // Not in yet: wiggle about the end of the draw (of the hook's sweep: nearer the
            // clip, where the hooked cord crosses into the slot), watching for the cord to
            // drop in.
            let end = insertion[1].at;
            for _ in 0..session.knobs.wiggles {
                let w = Vec3::new(
                    end.x + rng.gen_range(-0.006..0.006),
                    end.y + rng.gen_range(-0.006..0.006),
                    (end.z + rng.gen_range(-0.002..0.002)).max(0.001),
                );
                ok = follow(
                    backend,
                    session,
                    &[Waypoint::new(w, true, 0)],
                    &mut steps,
                    rng,
                );
                if !ok || routed(backend, clip) {
                    break;
                }
            }
            if ok && routed(backend, clip) {
                success = true;
                break;
            }
        }
    }
    if ok && success {
        // The operator lets go of the keys once the cord is in: holding still is the policy's
        // way of saying "done", and the only place the demonstrations hold still. A hooked
        // cord that dropped in while the gripper wiggled near the clip is drawn on first, so
        // that "done" is always drawn past the clip, where the route primitive's success check
        // looks (`success_past`, 5 cm): held still at the press point, a policy learns to stop
        // there (docs/experiments.md, "The layout route retrained on the hook's data").
        let here = tcp_in(backend, clip, session.knobs.frame);
        let end = match draw_end {
            Some(d) if here.x < d.x - DRAWN_ON => d,
            _ => here,
        };
        ok = follow(
            backend,
            session,
            &[Waypoint::new(end, true, HOLD_IN)],
            &mut steps,
            rng,
        );
    }
    backend.stop_arm();
    let settled = backend.now() + 0.5;
    backend.wait_until(settled);
    let success = ok && success && routed(backend, clip);
    Demo {
        kind,
        steps,
        success,
    }
}

/// The press at `px` past the clip, `aim` to the side of the slot axis (clip frame, m), and
/// the draw along the slot to `draw_to`; the second waypoint is where a failed insertion
/// wiggles.
///
/// A cord pulled taut from a clip well to one side crosses the slot at 30-45 degrees and
/// cannot drop into it: pressed and drawn where it crosses, it ends on the table beside the
/// slot, on the previous clip's side (docs/experiments.md, "The hook"). When the aim is that
/// far off, the press lands on the far side, where the cord lies down in the slot's mouth at
/// the entry, and the draw starts with a sweep at table height back past the axis toward the
/// cord's side: the near jaw's entry end catches the cord and it lies along the slot.
fn insertion_plan(px: f64, aim: f64, draw_to: f64, press_within: f64) -> Vec<Waypoint> {
    let press = Waypoint::new(Vec3::new(px, aim, 0.003), true, 0)
        .at_speed(PRESS_SPEED)
        .within(press_within);
    if aim.abs() <= HOOK_FROM {
        return vec![
            press,
            Waypoint::new(Vec3::new(draw_to, aim, 0.003), true, 0),
        ];
    }
    let y = -aim.signum() * HOOK_PAST;
    vec![
        press,
        Waypoint::new(Vec3::new(px, y, 0.003), true, 0).at_speed(PRESS_SPEED),
        Waypoint::new(Vec3::new(draw_to, y, 0.003), true, 0),
    ]
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// The cord's sideways offset where it crosses the clip's slot line (m, clip frame), for
/// diagnostics.
pub fn cord_offset_at_clip(backend: &HostContext) -> Option<f64> {
    cord_offset(backend, 0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::single_clip::{start_backend, task_for};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use tether_sim::{CordLay, CordShape, Scene};

    /// A single-clip scene from `seed` (easy cord for even seeds, hard for odd), laid anew,
    /// the arm at a start in the route box; and the generator the demonstration goes on with.
    fn demo_start(seed: u64) -> (HostContext, ChaCha8Rng) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let clip = Scene::sample_single_clip_pose(&mut rng);
        let shape = if seed & 1 == 0 {
            CordShape::Easy
        } else {
            CordShape::Hard
        };
        let scene = Scene::single_clip_laid(clip.clone(), shape, &CordLay::sample(&mut rng));
        let start = crate::single_clip::sample_route_start(&scene, 0, &mut rng);
        let task = task_for(&clip, toml::Table::new()).expect("task");
        let backend = start_backend(scene, &task, seed, start, None).expect("scene");
        (backend, rng)
    }

    #[test]
    fn always_hooking_presses_at_least_6_mm_off_the_axis_away_from_the_cord() {
        // A cord crossing 1 mm to the left: the steep rule presses 1 mm right, straight.
        assert!((aim_for(0.0, 0.001, Hook::Steep) + 0.001).abs() < 1e-12);
        assert!(insertion_plan(0.028, aim_for(0.0, 0.001, Hook::Steep), 0.06, ARRIVED).len() == 2);
        // Always: pushed out to 6 mm on the same side, and the plan sweeps back past the axis.
        for (off, side) in [(0.001, -1.0), (-0.002, 1.0), (0.0, -1.0)] {
            let aim = aim_for(0.0, off, Hook::Always);
            assert!((aim - side * 0.006).abs() < 1e-12, "off {off}: aim {aim}");
            let plan = insertion_plan(0.028, aim, 0.06, ARRIVED);
            assert_eq!(plan.len(), 3, "off {off}: a hook has a sweep");
            assert!(plan[1].at.y * aim < 0.0, "the sweep ends past the axis");
        }
        // An aim already further out is the steep rule's.
        assert_eq!(
            aim_for(0.0, 0.01, Hook::Always),
            aim_for(0.0, 0.01, Hook::Steep)
        );
    }

    /// The `route` plugin's success check relies on this: the demonstrations hold still only
    /// once the cord is in, for their last `HOLD_IN` steps.
    #[test]
    fn demonstrations_hold_still_only_once_the_cord_is_in() {
        let mut kept = 0;
        for (i, kind) in [
            DemoKind::Insertion,
            DemoKind::Recovery,
            DemoKind::Insertion,
            DemoKind::Recovery,
        ]
        .into_iter()
        .enumerate()
        {
            let (mut backend, mut rng) = demo_start(40 + i as u64);
            let demo = demonstrate(&mut backend, 0, kind, Hook::Steep, &mut rng);
            let still: Vec<bool> = demo
                .steps
                .iter()
                .map(|s| s.train && s.action[..3].iter().map(|v| v * v).sum::<f64>().sqrt() < 0.012)
                .collect();
            let n = still.len();
            if demo.success {
                kept += 1;
                assert!(
                    still[n - HOLD_IN..].iter().all(|s| *s),
                    "{kind:?} {i}: no hold at the end"
                );
                assert!(
                    !still[..n - HOLD_IN].iter().any(|s| *s),
                    "{kind:?} {i}: held still before the end"
                );
            } else {
                // A cord judged in that slipped out during the hold ends as a failure too.
                let before = n.saturating_sub(HOLD_IN);
                assert!(
                    !still[..before].iter().any(|s| *s),
                    "{kind:?} {i}: a failed demonstration held still"
                );
            }
        }
        assert!(kept >= 2, "only {kept} of 4 demonstrations succeeded");
    }

    /// A takeover starts wherever a learned route left the arm, here low over the slot after
    /// a draw that left the cord out: the lift that hands over is not for training, and
    /// everything after it, the teacher's new try, is.
    #[test]
    fn a_takeover_learns_only_from_the_teachers_new_try() {
        let mut kept = 0;
        for i in 0..4u64 {
            let (mut backend, mut rng) = demo_start(90 + i);
            let frame = sim(&backend).truth().clips[0];
            let low = frame.to_world(&Vec3::new(0.04, 0.004, 0.008));
            let pose = tether_skill_api::Pose::from_xyz_yaw(low.x, low.y, low.z, frame.yaw);
            backend.move_to(pose).expect("a pose inside the box");
            let demo = demonstrate(&mut backend, 0, DemoKind::Takeover, Hook::Steep, &mut rng);
            let first = demo
                .steps
                .iter()
                .position(|s| s.train)
                .expect("the teacher's try is recorded");
            assert!(first > 0, "takeover {i}: the handover lift was labelled");
            assert!(
                demo.steps[first..].iter().all(|s| s.train),
                "takeover {i}: a step of the teacher's try is not for training"
            );
            let at = frame.to_local(&Vec3::new(
                demo.steps[first].tcp[0],
                demo.steps[first].tcp[1],
                demo.steps[first].tcp[2],
            ));
            assert!(
                (at.z - 0.04).abs() < 0.006,
                "takeover {i}: the teacher's try starts {:.3} m high, not from the lift",
                at.z
            );
            kept += usize::from(demo.success);
        }
        assert!(kept >= 2, "only {kept} of 4 takeovers succeeded");
    }

    /// Where each draw of a demonstration begins: the TCP's height (m) at the first step of
    /// each try from which it moves more than 4 mm along the slot while below 1.5 cm.
    fn draw_heights(demo: &Demo, frame: &tether_sim::Pose4) -> Vec<f64> {
        let local: Vec<Vec3> = demo
            .steps
            .iter()
            .map(|s| frame.to_local(&Vec3::new(s.tcp[0], s.tcp[1], s.tcp[2])))
            .collect();
        let mut out = Vec::new();
        let mut armed = true;
        for w in local.windows(2) {
            if w[0].z > 0.02 {
                armed = true;
            } else if armed && w[0].z < 0.015 && w[1].x - w[0].x > 0.004 {
                out.push(w[0].z);
                armed = false;
            }
        }
        out
    }

    /// With `press_within` tight, every draw begins at the table; by default anywhere up to
    /// 8 mm over it (the band a learned route draws from the top of).
    #[test]
    fn a_tight_press_begins_every_draw_at_the_table() {
        let knobs = Knobs {
            press_within: 0.0015,
            ..Knobs::default()
        };
        let mut draws = 0;
        for i in 0..4u64 {
            let (mut backend, mut rng) = demo_start(60 + i);
            let frame = sim(&backend).truth().clips[0];
            let demo = demonstrate_in(
                &mut backend,
                0,
                DemoKind::Insertion,
                Hook::Steep,
                knobs,
                &mut rng,
            );
            for z in draw_heights(&demo, &frame) {
                assert!(z < 0.0046, "demo {i}: a draw began {:.1} mm up", z * 1e3);
                draws += 1;
            }
        }
        assert!(draws >= 4, "only {draws} draws seen");
    }

    /// A takeover at the press labels the learner's own state: no lift, the first step is for
    /// training, starts where the learner was and goes down, and the press lands on the side
    /// the teacher's rule gives from there.
    #[test]
    fn a_takeover_at_the_press_labels_the_learners_own_state() {
        let mut kept = 0;
        for i in 0..4u64 {
            let (mut backend, mut rng) = demo_start(110 + i);
            assert!(!pressing(&backend, 0), "a route start is not a press");
            let frame = sim(&backend).truth().clips[0];
            let side = if i % 2 == 0 { 0.005 } else { -0.005 };
            let low = frame.to_world(&Vec3::new(0.04, side, 0.018));
            let pose = tether_skill_api::Pose::from_xyz_yaw(low.x, low.y, low.z, frame.yaw);
            backend.move_to(pose).expect("a pose inside the box");
            assert!(pressing(&backend, 0), "18 mm over the clip is pressing");
            let off = cord_offset(&backend, 0).expect("the cord crosses the slot line");
            let aim = aim_for(tcp_in_clip(&backend, 0).y, off, Hook::Always);
            let demo =
                take_over_at_press(&mut backend, 0, Hook::Always, Knobs::default(), &mut rng);
            let first = &demo.steps[0];
            assert!(
                first.train,
                "takeover {i}: the learner's state is not labelled"
            );
            let at = frame.to_local(&Vec3::new(first.tcp[0], first.tcp[1], first.tcp[2]));
            assert!(
                (at.z - 0.018).abs() < 0.002 && (at.y - side).abs() < 0.002,
                "takeover {i}: the first step is at {at:?}, not where the learner stopped"
            );
            assert!(first.action[2] < 0.0, "takeover {i}: the first label lifts");
            let press = demo
                .steps
                .iter()
                .map(|s| frame.to_local(&Vec3::new(s.tcp[0], s.tcp[1], s.tcp[2])))
                .find(|q| q.z < 0.006)
                .expect("the takeover presses");
            assert!(
                press.y * aim > 0.0 && (press.y - aim).abs() < 0.004,
                "takeover {i}: pressed at {:.4}, the rule's aim is {aim:.4}",
                press.y
            );
            kept += usize::from(demo.success);
        }
        assert!(kept >= 1, "no takeover at the press succeeded");
    }

    /// A policy that imitates the demonstrations must end where the `route` plugin's own
    /// check looks for a still head (its defaults: more than 5 cm past the clip, within 2 cm of
    /// the slot axis, below 8 mm), and presses where the cord runs down into the slot.
    #[test]
    fn demonstrations_press_near_the_clip_and_end_where_route_looks() {
        let mut kept = 0;
        for i in 0..6u64 {
            let (mut backend, mut rng) = demo_start(70 + i);
            let frame = sim(&backend).truth().clips[0];
            let demo = demonstrate(&mut backend, 0, DemoKind::Insertion, Hook::Steep, &mut rng);
            if !demo.success {
                continue;
            }
            kept += 1;
            let local: Vec<Vec3> = demo
                .steps
                .iter()
                .map(|s| frame.to_local(&Vec3::new(s.tcp[0], s.tcp[1], s.tcp[2])))
                .collect();
            // The press ends within `ARRIVED` of its 3 mm target: the first time the TCP is
            // below 1 cm is where it landed.
            let press = local.iter().find(|q| q.z < 0.01).expect("a press");
            assert!(
                (0.018..0.036).contains(&press.x),
                "demo {i}: pressed {:.3} m past the clip",
                press.x
            );
            let end = sim(&backend).tcp_pose().position;
            let end = frame.to_local(&end);
            assert!(
                end.x > 0.05 && end.y.abs() < 0.02 && end.z < 0.008,
                "demo {i}: ended at ({:.3}, {:.3}, {:.3}) in the clip frame",
                end.x,
                end.y,
                end.z
            );
        }
        assert!(kept >= 4, "only {kept} of 6 insertions succeeded");
    }

    /// The estimate frame is the host's clip estimate, not the truth: a demonstrator aiming
    /// in it knows the clip as a route plugin does before it looks.
    #[test]
    fn the_estimate_frame_is_the_hosts_estimate() {
        let (backend, _) = demo_start(3);
        let truth = clip_pose(&backend, 0, ClipFrame::Truth).expect("a clip");
        let est = clip_pose(&backend, 0, ClipFrame::Estimate).expect("an estimate");
        let given = backend.clip(0).expect("the host's estimate");
        assert_eq!(
            [est.position.x, est.position.y, est.yaw],
            [given.position[0], given.position[1], given.yaw]
        );
        assert!(
            (est.position - truth.position).norm() > 1e-6 || (est.yaw - truth.yaw).abs() > 1e-6,
            "the estimate is the truth: the test does not tell the frames apart"
        );
        // Offsets in the two frames differ by where the frames differ.
        let tcp = tcp_in(&backend, 0, ClipFrame::Truth);
        let tcp_est = tcp_in(&backend, 0, ClipFrame::Estimate);
        assert!((tcp - tcp_est).norm() > 1e-6);
    }

    /// The step budget of [`Knobs`] bounds a demonstration, every try included: one that
    /// runs out of steps gives up.
    #[test]
    fn a_demonstration_stops_at_its_step_budget() {
        let (mut backend, mut rng) = demo_start(5);
        let knobs = Knobs {
            max_steps: 6,
            ..Knobs::default()
        };
        let demo = demonstrate_in(
            &mut backend,
            0,
            DemoKind::Insertion,
            Hook::Steep,
            knobs,
            &mut rng,
        );
        assert!(demo.steps.len() <= 6, "{} steps", demo.steps.len());
        assert!(!demo.success, "an insertion in 6 steps (1.2 s)");
    }
}
