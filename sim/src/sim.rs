//! The simulation: cord, clips, arm and gripper stepped together, and the camera views.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::arm::{Arm, Gripper, Twist4};
use crate::cable::Cable;
use crate::camera::{CameraId, CameraModel};
use crate::clip::{Clip, ClipPart};
use crate::error::SimError;
use crate::geom::{aabb_overlap, footprints_overlap, rotate_z, CapsuleHit, Obb, Pose4, Vec3};
use crate::render::{
    push_box, push_box_shadow, push_rod, push_rod_shadow, FrameStyle, Image, Light, Rasterizer, Tri,
};
use crate::scene::{resample, Scene};

/// Half the length of cord the finger pads hold (m): the grasp fixes the cord's direction
/// between the pads as well as its position.
const PAD_HALF: f64 = 0.006;

/// Lowest TCP height over the bare table (m): the fingertips stop just above it.
const TCP_FLOOR: f64 = 0.0005;

/// A grasp of the cord by the closed fingers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GraspState {
    /// Arc length (m) of the held point from the fixed end; changes when the cord slips.
    pub s: f64,
    /// Whether the cord slid through the fingers during the last substep.
    pub slipping: bool,
    /// Force the fingers exerted on the cord in the last substep (N).
    pub force: f64,
}

#[derive(Clone, Copy, Debug)]
struct Grasp {
    state: GraspState,
    /// Held point in the TCP frame.
    offset: Vec3,
    /// Direction of growing arc length between the pads, in the TCP frame (horizontal unit
    /// vector). Starts along the pads; turns when the cord's bending torque beats the pinch.
    axis: Vec3,
}

/// Ground truth of the simulation. Only evaluation and demonstrators may look at it: a real
/// robot has no such view.
#[derive(Clone, Debug)]
pub struct Truth<'a> {
    /// Simulated time (s).
    pub time: f64,
    /// Cord particle positions (m), from the fixed end.
    pub cord: &'a [Vec3],
    /// Cord particle velocities (m/s).
    pub cord_velocity: &'a [Vec3],
    /// The grasp, if the fingers hold the cord.
    pub grasp: Option<GraspState>,
    /// Per clip: the clip holds the cord, clipped in under its lips ([`Sim::latched`]). A cord
    /// wedged between the lips, its axis below their lower face but its top not past them, is
    /// not routed: opening the fingers loses it.
    pub routed: Vec<bool>,
    /// Per clip: the cord touches the clip but is not in the slot.
    pub behind: Vec<bool>,
    /// Exact clip poses.
    pub clips: Vec<Pose4>,
}

/// A deterministic cable-routing simulation.
#[derive(Clone, Debug)]
pub struct Sim {
    scene: Scene,
    cable: Cable,
    clips: Vec<Clip>,
    arm: Arm,
    gripper: Gripper,
    grasp: Option<Grasp>,
    time: f64,
    steps: u64,
    alpha_distance: f64,
    alpha_bending: f64,
    alpha_lip: f64,
    alpha_lip_retention: f64,
    alpha_shoulder: f64,
    alpha_grasp: f64,
    /// Per clip: the cord has passed under the lips and the shoulder holds it (until it is
    /// pulled back up past them).
    latched: Vec<bool>,
    /// Per clip: the shoulder's upward impulse still available this substep (N s^2: force x
    /// substep squared, the XPBD multiplier's unit).
    shoulder_budget: Vec<f64>,
    /// A force gauge on the cord: arc length (m) and force (N), held until changed.
    pull: Option<(f64, Vec3)>,
    segment_albedo: Vec<[f32; 3]>,
    static_tris: Vec<Tri>,
    dynamic_tris: Vec<Tri>,
    shadow_tris: Vec<Tri>,
    light: Light,
    raster: Rasterizer,
    segment_bounds: Vec<(Vec3, Vec3)>,
    candidates: Vec<(u32, Body)>,
    /// Substeps left before the broad phase must be refreshed.
    candidates_ttl: u32,
}

/// A rigid body the cord can touch, for the broad phase.
#[derive(Clone, Copy, Debug)]
enum Body {
    Clip { clip: u16, part: u8 },
    Finger(u8),
}

/// Margin (m) of the broad phase, and the most substeps its candidate pairs are kept. The
/// actual interval is what the fastest cord particle plus the arm's top speed can cover within
/// the margin (8 substeps at the defaults: 2 x 0.5 m/s x 0.5 ms x 8 = 4 mm < 5 mm).
const BROAD_MARGIN: f64 = 0.005;

/// Extra (lengths, contacts) rounds per substep while a clip or finger is touched.
const CONTACT_PASSES: usize = 2;

/// How much heavier touching particles count in the substep's last length solve.
const CONTACT_MASS_SCALE: f64 = 20.0;
const BROAD_MAX_AGE: u32 = 8;

impl Sim {
    /// Builds the scene. `seed` drives the only randomness inside the simulator (the 0.1 mm
    /// symmetry-breaking noise of the initial cord); everything after is deterministic.
    pub fn new(scene: Scene, seed: u64) -> Result<Self, SimError> {
        scene.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let p = &scene.cord.params;
        let rest = p.segment_length();
        let poly: Vec<Vec3> = scene.cord.shape.iter().map(|q| Vec3::from(*q)).collect();
        let mut points = resample(&poly, rest, p.segments);
        if scene.solver.initial_noise > 0.0 {
            let noise = Normal::new(0.0, scene.solver.initial_noise)
                .map_err(|e| SimError::InvalidScene(format!("initial_noise: {e}")))?;
            for q in points.iter_mut().skip(1) {
                *q += Vec3::new(
                    noise.sample(&mut rng),
                    noise.sample(&mut rng),
                    noise.sample(&mut rng),
                );
                q.z = q.z.max(p.radius());
            }
        }
        let cable = Cable::new(points, rest, p.radius(), p.linear_density * rest);
        let clips: Vec<Clip> = scene
            .clips
            .iter()
            .map(|c| Clip::new(c.x, c.y, c.yaw, scene.clip_geometry.clone()))
            .collect();
        let h2 = scene.solver.substep * scene.solver.substep;
        let segment_albedo = (0..p.segments)
            .map(|k| {
                let s = (k as f64 + 0.5) * rest;
                scene
                    .cord
                    .markers
                    .iter()
                    .find(|m| (s - m.s).abs() <= 0.5 * p.marker_length)
                    .map(|m| m.colour.map(|c| c as f32 / 255.0))
                    .unwrap_or(scene.appearance.cord)
            })
            .collect();
        let mut sim = Self {
            alpha_distance: scene.solver.distance_compliance / h2,
            alpha_bending: rest.powi(3) / p.bending_stiffness / h2,
            alpha_lip: 1.0 / scene.clip_geometry.lip_stiffness / h2,
            alpha_lip_retention: 1.0 / scene.clip_geometry.lip_retention_stiffness / h2,
            alpha_shoulder: 1.0 / scene.clip_geometry.shoulder_stiffness / h2,
            alpha_grasp: 1.0 / scene.gripper.grasp_stiffness / h2,
            latched: vec![false; clips.len()],
            shoulder_budget: vec![0.0; clips.len()],
            pull: None,
            arm: Arm::new(scene.tcp_start, scene.arm.clone()),
            gripper: Gripper::new(scene.gripper.clone()),
            cable,
            clips,
            grasp: None,
            time: 0.0,
            steps: 0,
            segment_albedo,
            static_tris: Vec::new(),
            dynamic_tris: Vec::new(),
            shadow_tris: Vec::new(),
            light: Light::of(&scene.appearance),
            raster: Rasterizer::default(),
            segment_bounds: Vec::new(),
            candidates: Vec::new(),
            candidates_ttl: 0,
            scene,
        };
        sim.build_static_mesh();
        if let Some(s) = sim.scene.grasp_at {
            sim.gripper.width = sim.scene.cord.params.diameter;
            sim.gripper.target_width = 0.0;
            let tcp = sim.arm.pose();
            let local = tcp.to_local(&sim.cable.point_at(s));
            let t = tcp.to_local(&(tcp.position + sim.cable.tangent_at(s)));
            sim.grasp = Some(Grasp {
                state: GraspState {
                    s,
                    slipping: false,
                    force: 0.0,
                },
                offset: Vec3::new(local.x, 0.0, local.z),
                axis: Vec3::new(if t.x >= 0.0 { 1.0 } else { -1.0 }, 0.0, 0.0),
            });
        }
        // A cord laid in a slot starts clipped in. The broad phase is put back as it was, so
        // the first substep is what it would have been.
        sim.refresh_candidates();
        sim.update_latches();
        sim.candidates.clear();
        sim.candidates_ttl = 0;
        Ok(sim)
    }

    /// The scene this simulation was built from.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Substeps taken so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Length of one substep (s).
    pub fn substep(&self) -> f64 {
        self.scene.solver.substep
    }

    /// Current TCP pose.
    pub fn tcp_pose(&self) -> Pose4 {
        self.arm.pose()
    }

    /// Current TCP velocity in the table frame.
    pub fn tcp_velocity(&self) -> Twist4 {
        self.arm.velocity()
    }

    /// Commands a twist in the table (base) frame; held until the next command or the twist
    /// timeout. Speed and acceleration limits apply; a non-finite twist stops the arm.
    pub fn command_twist(&mut self, twist: Twist4) {
        self.arm.command_twist(twist);
    }

    /// Starts a straight-line move of the TCP to `pose`.
    pub fn move_to(&mut self, pose: Pose4) {
        self.arm.move_to(pose);
    }

    /// Whether the arm has finished its motion and rests.
    pub fn arm_idle(&self) -> bool {
        self.arm.is_idle()
    }

    /// Brakes the arm to a stop.
    pub fn stop(&mut self) {
        self.arm.stop();
    }

    /// Closes the fingers; they grasp the cord if it lies between them.
    pub fn close_gripper(&mut self) {
        self.gripper.target_width = 0.0;
    }

    /// Opens the fingers, releasing the cord.
    pub fn open_gripper(&mut self) {
        self.gripper.target_width = self.gripper.params.open_width;
        self.grasp = None;
    }

    /// Current finger gap (m).
    pub fn gripper_width(&self) -> f64 {
        self.gripper.width
    }

    /// Whether the fingers have reached their target gap (or stopped on the cord).
    pub fn gripper_idle(&self) -> bool {
        let stop = if self.grasp.is_some() {
            self.scene.cord.params.diameter
        } else {
            0.0
        };
        (self.gripper.width - self.gripper.target_width.max(stop)).abs() < 1e-9
    }

    /// Whether the fingers hold the cord (what a real gripper reports from its finger width).
    pub fn holding(&self) -> bool {
        self.grasp.is_some()
    }

    /// Fixes cord particle `i` where it is (laboratory set-ups such as a cord hung between two
    /// points; a real work cell has no such call).
    pub fn fix_particle(&mut self, i: usize) {
        if let Some(w) = self.cable.w.get_mut(i) {
            *w = 0.0;
            self.cable.v[i] = Vec3::zeros();
        }
    }

    /// Pulls the material point at arc length `s` (m) with `force` (N) from now on, `None` to
    /// stop: a force gauge for laboratory tests such as a clip's pull-out force.
    pub fn set_pull(&mut self, pull: Option<(f64, Vec3)>) {
        self.pull = pull;
    }

    /// Per clip: whether the cord is clipped in under the lips, held by the shoulder.
    pub fn latched(&self) -> &[bool] {
        &self.latched
    }

    /// The cord's solver state (positions, velocities, rest length): truth, like `truth()`.
    pub fn cable(&self) -> &Cable {
        &self.cable
    }

    /// The clips as simulated: truth, like `truth()`.
    pub fn clips(&self) -> &[Clip] {
        &self.clips
    }

    /// Ground truth for evaluation and demonstrators.
    pub fn truth(&self) -> Truth<'_> {
        Truth {
            time: self.time,
            cord: &self.cable.x,
            cord_velocity: &self.cable.v,
            grasp: self.grasp.map(|g| g.state),
            routed: self.latched.clone(),
            behind: self.clips.iter().map(|c| c.behind(&self.cable)).collect(),
            clips: self.clips.iter().map(|c| c.pose).collect(),
        }
    }

    /// Advances by `seconds`, rounded to whole substeps.
    pub fn step_for(&mut self, seconds: f64) {
        let n = (seconds / self.scene.solver.substep).round() as u64;
        for _ in 0..n {
            self.step();
        }
    }

    /// Steps until the arm and fingers are idle or `timeout` seconds pass; returns whether
    /// they became idle.
    pub fn settle_motion(&mut self, timeout: f64) -> bool {
        let end = self.time + timeout;
        while self.time < end {
            if self.arm.is_idle() && self.gripper_idle() {
                return true;
            }
            self.step();
        }
        false
    }

    /// One substep of arm, fingers and cord.
    pub fn step(&mut self) {
        let h = self.scene.solver.substep;
        let floor = self.tcp_floor();
        self.arm.step(h, floor);
        let diameter = self.scene.cord.params.diameter;
        let stop_at = if self.grasp.is_some() { diameter } else { 0.0 };
        self.gripper.step(h, stop_at);
        if self.grasp.is_none()
            && self.gripper.target_width < diameter
            && self.gripper.width <= 1.05 * diameter
        {
            self.try_grasp();
        }

        let p = &self.scene.cord.params;
        let (mu_s, mu_k, damping) = (p.friction_static, p.friction_kinetic, p.damping);
        self.cable.predict(h, self.scene.solver.gravity, damping);
        if let Some((s, force)) = self.pull {
            // An applied force moves the point by F w h^2 on top of its free flight.
            self.cable.apply_point_correction(s, &(force * (h * h)));
        }
        let budget = self.scene.clip_geometry.pull_out_force * h * h;
        self.shoulder_budget.iter_mut().for_each(|b| *b = budget);
        if self.candidates_ttl == 0 {
            self.refresh_candidates();
        }
        self.candidates_ttl -= 1;
        self.cable.solve_bending(self.alpha_bending);
        self.apply_grasp(h);
        self.cable.solve_distances(self.alpha_distance);
        let touching = self.contacts();
        if touching {
            // Contact pushes re-stretch the cord by about speed x substep, and a taut cord's
            // length solve drags it back into what it touches: alternate twice more, ending on
            // contacts, because a stretched cord is recoverable and a tunnelled one is not.
            for _ in 0..CONTACT_PASSES {
                self.cable.resolve_distances();
                self.contacts();
            }
            self.cable
                .solve_distances_contacts_heavy(self.alpha_distance, CONTACT_MASS_SCALE);
        } else if self.grasp.is_some() {
            // Only the table is touched, which a length solve cannot tunnel through: end on
            // lengths.
            self.cable.resolve_distances();
        }
        // Friction last, on positions: what sticks does not creep (at velocity level a laid
        // cord crept 20-30 mm in a minute with zero reported velocity). Applied before the
        // last length solve instead, the solve broke the sticking by an amount that depends on
        // the substep (the hard insertion went 14, 25, 37 % at 0.5, 0.25, 0.125 ms); the price
        // of last is a cord stretched by up to 0.6 % while dragged at top speed.
        self.cable.apply_friction(mu_s, mu_k);
        self.cable.update_velocities(h);
        self.update_latches();
        self.time += h;
        self.steps += 1;
    }

    /// Lowest TCP height: the table, or the top of a clip jaw under a finger.
    fn tcp_floor(&self) -> f64 {
        let tcp = self.arm.pose();
        let fingers = self.gripper.fingers(&tcp);
        let mut floor = TCP_FLOOR;
        for clip in &self.clips {
            let d = clip.pose.position - tcp.position;
            if d.x * d.x + d.y * d.y > 0.1 * 0.1 {
                continue; // fingers and clips are both far smaller than 5 cm across
            }
            for (b, part) in &clip.boxes {
                if *part == ClipPart::Jaw && fingers.iter().any(|f| footprints_overlap(f, b)) {
                    floor = floor.max(clip.geometry.height);
                }
            }
        }
        floor
    }

    fn try_grasp(&mut self) {
        let tcp = self.arm.pose();
        let gp = &self.gripper.params;
        let r = self.cable.radius;
        let mut best: Option<(f64, f64, Vec3)> = None; // (score, s, local)
        for k in 0..self.cable.len() - 1 {
            for sub in 0..4 {
                let t = sub as f64 / 4.0;
                let q = self.cable.x[k] * (1.0 - t) + self.cable.x[k + 1] * t;
                let l = tcp.to_local(&q);
                let inside = l.x.abs() <= 0.5 * gp.finger_width
                    && l.y.abs() <= 0.5 * self.gripper.width + r
                    && l.z >= -r
                    && l.z <= gp.finger_length - r;
                let score = l.x * l.x + l.y * l.y;
                if inside && best.is_none_or(|b| score < b.0) {
                    best = Some((score, (k as f64 + t) * self.cable.rest, l));
                }
            }
        }
        if let Some((_, s, l)) = best {
            let s = s.clamp(PAD_HALF + 1e-3, self.cable.arc_length() - PAD_HALF - 1e-3);
            let t = tcp.to_local(&(tcp.position + self.cable.tangent_at(s)));
            self.grasp = Some(Grasp {
                state: GraspState {
                    s,
                    slipping: false,
                    force: 0.0,
                },
                offset: Vec3::new(l.x, 0.0, l.z.max(0.0)),
                axis: Vec3::new(if t.x >= 0.0 { 1.0 } else { -1.0 }, 0.0, 0.0),
            });
        }
    }

    /// Pulls the held section towards the pads: compliant, slipping along the cord above the
    /// slip force, pivoting between the pads above the pinch torque, torn out above the
    /// release force.
    fn apply_grasp(&mut self, h: f64) {
        let Some(mut g) = self.grasp else { return };
        let tcp = self.arm.pose();
        let params = &self.gripper.params;
        let h2 = h * h;
        let mut dls = [Vec3::zeros(); 2];
        let mut tangents = [Vec3::zeros(); 2];
        let mut err_t = 0.0;
        let mut dl_t = 0.0;
        for (j, side) in [-1.0, 1.0].into_iter().enumerate() {
            let s = g.state.s + side * PAD_HALF;
            let target = tcp.to_world(&(g.offset + g.axis * (side * PAD_HALF)));
            let c = self.cable.point_at(s) - target;
            let w = self.cable.point_inv_mass(s);
            dls[j] = c * (-1.0 / (w + self.alpha_grasp));
            tangents[j] = self.cable.tangent_at(s);
            err_t += 0.5 * c.dot(&tangents[j]);
            dl_t += dls[j].dot(&tangents[j]);
        }
        g.state.force = (dls[0] + dls[1]).norm() / h2;
        if g.state.force > params.release_force {
            self.grasp = None;
            return;
        }
        // Along the cord: friction-limited, the cord slides through the pads.
        let force_t = dl_t.abs() / h2;
        g.state.slipping = force_t > params.slip_force;
        if g.state.slipping {
            let keep = params.slip_force / force_t;
            for j in 0..2 {
                let along = dls[j].dot(&tangents[j]);
                dls[j] -= tangents[j] * (along * (1.0 - keep));
            }
            g.state.s -= err_t * (1.0 - keep);
            let lo = PAD_HALF + 1e-3;
            let hi = self.cable.arc_length() - PAD_HALF - 1e-3;
            if g.state.s < lo || g.state.s > hi {
                self.grasp = None;
                return;
            }
        }
        // Opposite pulls on the two pad points form a torque; above the pinch's torque the
        // cord turns between the pads and the pads hold it in its new direction.
        let common = (dls[0] + dls[1]) * 0.5;
        let diff = dls[1] - common;
        let torque = 2.0 * diff.norm() / h2 * PAD_HALF;
        if torque > params.pinch_torque {
            let keep = params.pinch_torque / torque;
            dls[0] = common - diff * keep;
            dls[1] = common + diff * keep;
            let d = self.cable.point_at(g.state.s + PAD_HALF)
                - self.cable.point_at(g.state.s - PAD_HALF);
            let local = rotate_z(&d, -tcp.yaw);
            if let Some(a) = Vec3::new(local.x, local.y, 0.0).try_normalize(1e-9) {
                g.axis = a;
            }
        }
        for (j, side) in [-1.0, 1.0].into_iter().enumerate() {
            self.cable
                .apply_point_correction(g.state.s + side * PAD_HALF, &dls[j]);
        }
        self.grasp = Some(g);
    }

    /// Table, clip and finger contacts. Returns whether the cord touches a clip or a finger.
    fn contacts(&mut self) -> bool {
        self.cable.project_table();
        let fingers = self.gripper.fingers(&self.arm.pose());
        let skip = self.grasp.map_or((0, 0), |g| {
            let reach = PAD_HALF + self.gripper.params.finger_width;
            let a = ((g.state.s - reach) / self.cable.rest).floor().max(0.0) as usize;
            let b = ((g.state.s + reach) / self.cable.rest).ceil() as usize + 1;
            (a, b)
        });
        let mut any = false;
        for &(k, body) in &self.candidates {
            let k = k as usize;
            any |= match body {
                Body::Clip { clip, part } => {
                    let ci = clip as usize;
                    let c = &self.clips[ci];
                    if self.latched[ci] && part == c.first_lip {
                        let (a, b) = (self.cable.x[k], self.cable.x[k + 1]);
                        if let Some((t, depth)) = c.shoulder_contact(&a, &b, self.cable.radius) {
                            let hit = CapsuleHit {
                                t,
                                normal: -Vec3::z(),
                                depth,
                            };
                            let budget = &mut self.shoulder_budget[ci];
                            *budget -= self.cable.push_segment_capped(
                                k,
                                &hit,
                                self.alpha_shoulder,
                                *budget,
                            );
                            any = true;
                        }
                    }
                    let (b, kind) = &c.boxes[part as usize];
                    match kind {
                        // Under a latched clip's lips the shoulder holds the cord.
                        ClipPart::Lip => self.cable.collide_segment_sided(
                            k,
                            b,
                            self.alpha_lip,
                            (!self.latched[ci]).then_some(self.alpha_lip_retention),
                        ),
                        ClipPart::Jaw => self.cable.collide_segment(k, b, 0.0),
                    }
                }
                Body::Finger(f) => {
                    !(k + 1 >= skip.0 && k < skip.1)
                        && self.cable.collide_segment(k, &fingers[f as usize], 0.0)
                }
            };
        }
        any
    }

    /// A clip latches once the cord's top is below its lips where it crosses the slot (the
    /// lips have snapped back over it) and lets go once the cord's axis is back above their
    /// lower face (pulled out).
    fn update_latches(&mut self) {
        // The lowest crossing of each clip's slot, in one pass over the broad phase's pairs.
        let mut lowest = vec![f64::INFINITY; self.clips.len()];
        for &(k, body) in &self.candidates {
            if let Body::Clip { clip: ci, part } = body {
                let (ci, k) = (ci as usize, k as usize);
                let clip = &self.clips[ci];
                if part == clip.first_lip {
                    if let Some(z) = clip.slot_crossing(&self.cable.x[k], &self.cable.x[k + 1]) {
                        lowest[ci] = lowest[ci].min(z);
                    }
                }
            }
        }
        let r = self.cable.radius;
        for ((latched, clip), z) in self.latched.iter_mut().zip(&self.clips).zip(lowest) {
            let lip = clip.geometry.lip_bottom;
            *latched = z < if *latched { lip } else { lip - r };
        }
    }

    /// Broad phase: the (segment, body) pairs whose bounds, grown by a margin, overlap. Kept
    /// for several substeps: the margin exceeds how far cord and fingers can move meanwhile.
    fn refresh_candidates(&mut self) {
        self.cable.segment_bounds(&mut self.segment_bounds);
        let grow = Vec3::repeat(BROAD_MARGIN);
        let cord = self.segment_bounds.iter().fold(
            (Vec3::repeat(f64::INFINITY), Vec3::repeat(f64::NEG_INFINITY)),
            |acc, b| (acc.0.inf(&b.0), acc.1.sup(&b.1)),
        );
        let cord = (cord.0 - grow, cord.1 + grow);
        self.candidates.clear();
        let fastest = self.cable.v.iter().map(|v| v.norm()).fold(0.0, f64::max);
        let closing = (fastest + self.arm.limits().max_speed + self.gripper.params.finger_speed)
            * self.scene.solver.substep;
        self.candidates_ttl = (BROAD_MARGIN / closing.max(1e-12))
            .floor()
            .clamp(1.0, BROAD_MAX_AGE as f64) as u32;
        let near = |a: &(Vec3, Vec3), b: &(Vec3, Vec3)| aabb_overlap(&(a.0 - grow, a.1 + grow), b);
        for (ci, clip) in self.clips.iter().enumerate() {
            if !aabb_overlap(&clip.aabb, &cord) {
                continue;
            }
            for (k, sb) in self.segment_bounds.iter().enumerate() {
                if !near(&clip.aabb, sb) {
                    continue;
                }
                for (pi, bounds) in clip.bounds.iter().enumerate() {
                    if near(bounds, sb) {
                        self.candidates.push((
                            k as u32,
                            Body::Clip {
                                clip: ci as u16,
                                part: pi as u8,
                            },
                        ));
                    }
                }
            }
        }
        for (fi, f) in self.gripper.fingers(&self.arm.pose()).iter().enumerate() {
            let bounds = f.aabb();
            if !aabb_overlap(&bounds, &cord) {
                continue;
            }
            for (k, sb) in self.segment_bounds.iter().enumerate() {
                if near(&bounds, sb) {
                    self.candidates.push((k as u32, Body::Finger(fi as u8)));
                }
            }
        }
    }

    /// The calibration of `camera` now (wrist cameras move with the TCP).
    pub fn camera_model(&self, camera: CameraId) -> CameraModel {
        CameraModel::from_spec(self.scene.cameras.get(camera), &self.arm.pose())
    }

    /// Renders `camera`'s view.
    pub fn render(&mut self, camera: CameraId) -> Image {
        let spec = self.scene.cameras.get(camera);
        let mut img = Image::new(spec.width, spec.height);
        self.render_into(camera, &mut img);
        img
    }

    /// Renders `camera`'s view into `img`, reusing its buffer.
    pub fn render_into(&mut self, camera: CameraId, img: &mut Image) {
        self.build_dynamic_mesh();
        self.draw(camera, img);
    }

    /// Renders all four cameras, in `CameraId::ALL` order.
    pub fn render_all(&mut self) -> [Image; 4] {
        self.build_dynamic_mesh();
        CameraId::ALL.map(|id| {
            let spec = self.scene.cameras.get(id);
            let mut img = Image::new(spec.width, spec.height);
            self.draw(id, &mut img);
            img
        })
    }

    /// Draws the current meshes as `camera` sees them. A frame's noise depends on the
    /// appearance's seed, the camera and the substep count only: rendering twice gives the
    /// same image, and rendering more or fewer frames changes no other frame.
    fn draw(&mut self, camera: CameraId, img: &mut Image) {
        let cam = self.camera_model(camera);
        let a = &self.scene.appearance;
        let style = FrameStyle {
            background: a.background,
            supersample: self.scene.cameras.get(camera).supersample,
            shadow_keep: self.light.shadow_keep(),
            noise: a.noise,
            noise_key: a.noise_seed
                ^ (camera as u64 + 1).wrapping_mul(0xD1B5_4A32_D192_ED03)
                ^ self.steps.wrapping_mul(0x8CB9_2BA7_2F3D_8DD7),
        };
        self.raster.draw(
            &cam,
            &[&self.static_tris, &self.dynamic_tris],
            &self.shadow_tris,
            &style,
            img,
        );
    }

    fn build_static_mesh(&mut self) {
        let light = self.light;
        let look = &self.scene.appearance;
        let tris = &mut self.static_tris;
        tris.clear();
        let [hx, hy] = self.scene.table_half;
        let tile = 0.1;
        let (nx, ny) = (
            (2.0 * hx / tile).ceil() as i32,
            (2.0 * hy / tile).ceil() as i32,
        );
        for i in 0..nx {
            for j in 0..ny {
                let (x0, y0) = (-hx + i as f64 * tile, -hy + j as f64 * tile);
                let (x1, y1) = ((x0 + tile).min(hx), (y0 + tile).min(hy));
                let albedo = look.table[((i + j) % 2) as usize];
                let rgb = light.shade(albedo, &Vec3::z());
                let v = [
                    Vec3::new(x0, y0, 0.0),
                    Vec3::new(x1, y0, 0.0),
                    Vec3::new(x1, y1, 0.0),
                    Vec3::new(x0, y1, 0.0),
                ];
                tris.push(Tri::flat([v[0], v[1], v[2]], rgb));
                tris.push(Tri::flat([v[0], v[2], v[3]], rgb));
            }
        }
        for clip in &self.clips {
            for (b, part) in &clip.boxes {
                let albedo = match part {
                    ClipPart::Jaw => look.jaw,
                    ClipPart::Lip => look.lip,
                };
                push_box(tris, b, albedo, &light);
            }
        }
        let a = self.cable.x[0];
        push_box(
            tris,
            &Obb::new(
                Vec3::new(a.x, a.y, 0.008),
                Vec3::new(0.015, 0.015, 0.008),
                0.0,
            ),
            [0.35, 0.22, 0.15],
            &light,
        );
    }

    fn build_dynamic_mesh(&mut self) {
        let light = self.light;
        let shadows = self.scene.appearance.shadows;
        let (tris, shadow) = (&mut self.dynamic_tris, &mut self.shadow_tris);
        tris.clear();
        shadow.clear();
        let r = self.cable.radius;
        for k in 0..self.cable.len() - 1 {
            let (a, b) = (&self.cable.x[k], &self.cable.x[k + 1]);
            push_rod(tris, a, b, r, self.segment_albedo[k], &light);
            if shadows {
                push_rod_shadow(shadow, a, b, r, &light);
            }
        }
        let tcp = self.arm.pose();
        let fl = self.gripper.params.finger_length;
        let hand = Obb::new(
            tcp.to_world(&Vec3::new(0.0, 0.0, fl + 0.025)),
            Vec3::new(0.02, 0.045, 0.025),
            tcp.yaw,
        );
        let link = Obb::new(
            tcp.to_world(&Vec3::new(0.0, 0.0, fl + 0.05 + 0.25)),
            Vec3::new(0.045, 0.045, 0.25),
            tcp.yaw,
        );
        let fingers = self.gripper.fingers(&tcp);
        let parts = fingers
            .iter()
            .map(|f| (f, [0.30, 0.30, 0.32]))
            .chain([(&hand, [0.85, 0.85, 0.87]), (&link, [0.90, 0.90, 0.92])]);
        for (b, albedo) in parts {
            push_box(tris, b, albedo, &light);
            if shadows {
                push_box_shadow(shadow, b, &light);
            }
        }
    }
}
