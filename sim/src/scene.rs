//! Scenes: what is on the table, and samplers for the paper's randomisation.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::appearance::Appearance;
use crate::camera::{CameraSpec, Mount};
use crate::error::SimError;
use crate::geom::{rotate_z, Pose4, Vec3};
use crate::params::{ArmLimits, ClipGeometry, CordParams, GripperParams, SolverParams};

/// Default marker colours, one per clip in routing order.
pub const MARKER_COLOURS: [[u8; 3]; 4] =
    [[220, 40, 40], [40, 180, 60], [40, 80, 220], [230, 200, 30]];

/// Half-size of each clip's sampling region (m): 12.5 cm along x by 15 cm along y.
pub const REGION_HALF: [f64; 2] = [0.0625, 0.075];
/// Centre-to-centre distance of neighbouring regions (m): 7.5 cm gaps between 12.5 cm regions.
pub const REGION_PITCH: f64 = 0.20;

/// A clip on the table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClipSpec {
    /// Slot centre x (m).
    pub x: f64,
    /// Slot centre y (m).
    pub y: f64,
    /// Yaw of the slot axis (rad); 0 means the slot runs along +x.
    pub yaw: f64,
}

/// A coloured section of the cord.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Marker {
    /// Arc length of the section's centre from the fixed end (m).
    pub s: f64,
    /// Colour (RGB).
    pub colour: [u8; 3],
}

/// The cord and its initial shape.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CordSpec {
    /// Physical parameters.
    pub params: CordParams,
    /// Initial centre line, starting at the fixed end (m). Resampled to the segment length;
    /// extended straight if shorter than the cord.
    pub shape: Vec<[f64; 3]>,
    /// Coloured markers.
    pub markers: Vec<Marker>,
}

/// The four cameras.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct CameraRig {
    /// Wrist camera at 45 degrees.
    pub wrist45: CameraSpec,
    /// Wrist camera at 225 degrees.
    pub wrist225: CameraSpec,
    /// Top camera (calibrated).
    pub top: CameraSpec,
    /// Side camera.
    pub side: CameraSpec,
}

impl CameraRig {
    /// The default rig with `width` x `height` pixel wrist and side cameras.
    /// The top camera gets twice the resolution: at 128 pixels a 6 mm cord 1 m away is under
    /// one pixel wide, too thin for the pickup detector.
    pub fn default_with_resolution(width: usize, height: usize) -> Self {
        let wrist = |deg: f64| {
            let eye = rotate_z(&Vec3::new(0.10, 0.0, 0.09), deg.to_radians());
            CameraSpec {
                mount: Mount::Gripper,
                eye: [eye.x, eye.y, eye.z],
                target: [0.0, 0.0, -0.02],
                fov_deg: 70.0,
                width,
                height,
                supersample: 2,
            }
        };
        Self {
            wrist45: wrist(45.0),
            wrist225: wrist(225.0),
            top: CameraSpec {
                mount: Mount::World,
                eye: [0.0, -0.08, 1.0],
                target: [0.0, -0.08, 0.0],
                fov_deg: 55.0,
                width: 2 * width,
                height: 2 * height,
                supersample: 2,
            },
            side: CameraSpec {
                mount: Mount::World,
                eye: [0.0, -0.75, 0.32],
                target: [0.0, 0.0, 0.0],
                fov_deg: 60.0,
                width,
                height,
                supersample: 2,
            },
        }
    }

    /// Every camera jittered as [`CameraSpec::jittered`] by the visual randomisation's
    /// ranges: the rig put up again for an episode.
    pub fn jittered(&self, rng: &mut impl Rng) -> Self {
        use crate::appearance::ranges::{CAMERA_SHIFT, CAMERA_TURN_DEG};
        let mut j = |c: &CameraSpec| c.jittered(CAMERA_SHIFT, CAMERA_TURN_DEG, rng);
        Self {
            wrist45: j(&self.wrist45),
            wrist225: j(&self.wrist225),
            top: j(&self.top),
            side: j(&self.side),
        }
    }

    /// The spec of one camera.
    pub fn get(&self, id: crate::CameraId) -> &CameraSpec {
        match id {
            crate::CameraId::Wrist45 => &self.wrist45,
            crate::CameraId::Wrist225 => &self.wrist225,
            crate::CameraId::Top => &self.top,
            crate::CameraId::Side => &self.side,
        }
    }
}

impl Default for CameraRig {
    fn default() -> Self {
        Self::default_with_resolution(128, 128)
    }
}

/// Everything the simulator needs to build an episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Clips in routing order.
    pub clips: Vec<ClipSpec>,
    /// Clip geometry (shared by all clips).
    pub clip_geometry: ClipGeometry,
    /// The cord.
    pub cord: CordSpec,
    /// Cameras.
    pub cameras: CameraRig,
    /// Arm limits.
    pub arm: ArmLimits,
    /// Gripper.
    pub gripper: GripperParams,
    /// Solver settings.
    pub solver: SolverParams,
    /// Initial TCP pose.
    pub tcp_start: Pose4,
    /// If set, the episode starts with the cord grasped at this arc length (m), the TCP placed
    /// on it with the fingers along the cord.
    pub grasp_at: Option<f64>,
    /// Half-size of the table top (m), centred on the origin.
    pub table_half: [f64; 2],
    /// Light, colours and sensor noise (rendering only).
    #[serde(default)]
    pub appearance: Appearance,
}

/// The paper's two cord shapes for single-clip trials.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CordShape {
    /// Near the grasp the cord runs toward the clip opening.
    Easy,
    /// Near the grasp the cord makes a tight turn of about 90 degrees away from the opening.
    Hard,
}

/// How the cord near the grasp lies in one single-clip trial, relative to its nominal shape:
/// shifted, turned about the grasp point, and each control point moved a little (clip frame).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CordLay {
    /// Shift of the section near the grasp (m).
    pub shift: [f64; 2],
    /// Turn of that section about the grasp point (rad).
    pub turn: f64,
    /// Offset of each control point (m), in order; missing entries are zero.
    pub wobble: Vec<[f64; 2]>,
}

impl CordLay {
    /// Largest shift between trials (m): a cord put down by hand lands within about a
    /// centimetre of where it was meant to.
    pub const SHIFT: f64 = 0.006;
    /// Largest turn (rad).
    pub const TURN: f64 = 0.08;
    /// Largest offset of one control point (m).
    pub const WOBBLE: f64 = 0.002;

    /// A lay drawn uniformly within the bounds above.
    pub fn sample(rng: &mut impl Rng) -> Self {
        let mut u = |a: f64| rng.gen_range(-a..a);
        let shift = [u(Self::SHIFT), u(Self::SHIFT)];
        let turn = u(Self::TURN);
        let wobble = (0..12)
            .map(|_| [u(Self::WOBBLE), u(Self::WOBBLE)])
            .collect();
        Self {
            shift,
            turn,
            wobble,
        }
    }

    /// The control points `near` (clip frame), laid this way about the grasp point `g`.
    fn apply(&self, near: &[[f64; 2]], g: [f64; 2]) -> Vec<[f64; 2]> {
        let (s, c) = self.turn.sin_cos();
        near.iter()
            .enumerate()
            .map(|(i, p)| {
                let (dx, dy) = (p[0] - g[0], p[1] - g[1]);
                let w = self.wobble.get(i).copied().unwrap_or([0.0, 0.0]);
                [
                    g[0] + c * dx - s * dy + self.shift[0] + w[0],
                    g[1] + s * dx + c * dy + self.shift[1] + w[1],
                ]
            })
            .collect()
    }
}

/// Where the TCP is parked out of the top camera's view.
pub const PARK_POSE: Pose4 = Pose4 {
    position: nalgebra::Vector3::new(0.0, -0.45, 0.35),
    yaw: 0.0,
};

impl Scene {
    /// A scene with the given clips, a cord along `shape` and default everything else.
    pub fn new(clips: Vec<ClipSpec>, shape: Vec<[f64; 3]>) -> Self {
        let params = CordParams::default();
        let markers = Vec::new();
        Self {
            clips,
            clip_geometry: ClipGeometry::default(),
            cord: CordSpec {
                params,
                shape,
                markers,
            },
            cameras: CameraRig::default(),
            arm: ArmLimits::default(),
            gripper: GripperParams::default(),
            solver: SolverParams::default(),
            tcp_start: PARK_POSE,
            grasp_at: None,
            table_half: [0.6, 0.4],
            appearance: Appearance::default(),
        }
    }

    /// Replaces the look with one drawn from `seed`, the visual randomisation of an episode:
    /// light, colours and sensor noise ([`Appearance::randomised`]) and the camera rig mounted
    /// again a few millimetres and degrees off ([`CameraRig::jittered`]). Physics unchanged.
    pub fn randomise_look(&mut self, seed: u64) {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        self.appearance = Appearance::randomised(&mut rng);
        self.cameras = self.cameras.jittered(&mut rng);
    }

    /// The light, colours and sensor noise of `randomise_look(seed)`, with every camera left
    /// where the rig mounts it.
    pub fn randomise_appearance(&mut self, seed: u64) {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        self.appearance = Appearance::randomised(&mut rng);
    }

    /// Checks that the scene is one the simulator can represent.
    pub fn validate(&self) -> Result<(), SimError> {
        let p = &self.cord.params;
        let seg = p.segment_length();
        if !(0.0065 - 1e-9..=0.012 + 1e-9).contains(&seg) {
            return Err(SimError::InvalidScene(format!(
                "segment length {:.2} mm (length {} m / {} segments) is outside 6.5-12 mm: shorter segments \
                 are unstable, longer ones cannot resolve the 1 cm slot",
                seg * 1e3,
                p.length,
                p.segments
            )));
        }
        if self.cord.shape.is_empty() {
            return Err(SimError::InvalidScene(
                "the cord shape needs at least its fixed end".into(),
            ));
        }
        if !(self.solver.substep > 0.0 && self.solver.substep <= 0.002) {
            return Err(SimError::InvalidScene(format!(
                "substep {} s must be in (0, 2 ms]",
                self.solver.substep
            )));
        }
        let all_finite = self.cord.shape.iter().flatten().all(|v| v.is_finite())
            && self
                .clips
                .iter()
                .all(|c| c.x.is_finite() && c.y.is_finite() && c.yaw.is_finite());
        if !all_finite {
            return Err(SimError::InvalidScene(
                "non-finite coordinate in the cord shape or a clip".into(),
            ));
        }
        for id in crate::CameraId::ALL {
            let c = self.cameras.get(id);
            if !(1..=4).contains(&c.supersample) {
                return Err(SimError::InvalidScene(format!(
                    "camera {}: supersample {} must be 1-4",
                    id.name(),
                    c.supersample
                )));
            }
        }
        let g = &self.clip_geometry;
        if !(g.pull_out_force >= 0.0 && g.pull_out_force.is_finite() && g.shoulder_stiffness > 0.0)
        {
            return Err(SimError::InvalidScene(format!(
                "clip pull_out_force {} N must be finite and >= 0, shoulder_stiffness {} N/m > 0",
                g.pull_out_force, g.shoulder_stiffness
            )));
        }
        if let Some(s) = self.grasp_at {
            if !(0.02..=p.length - 0.02).contains(&s) {
                return Err(SimError::InvalidScene(format!(
                    "grasp_at {s} m is not on the cord (0.02..{} m)",
                    p.length - 0.02
                )));
            }
        }
        Ok(())
    }

    /// The paper's layout distribution: clip i uniform in its 12.5 x 15 cm region (regions in a
    /// row, 7.5 cm apart), yaw uniform in 0-45 degrees, the cord lying flat in front of the
    /// clips in a random smooth shape, one marker per clip.
    pub fn sample_layout(n_clips: usize, rng: &mut impl Rng) -> Self {
        let first = -0.5 * REGION_PITCH * (n_clips.max(1) - 1) as f64;
        let clips: Vec<ClipSpec> = (0..n_clips)
            .map(|i| ClipSpec {
                x: first + REGION_PITCH * i as f64 + rng.gen_range(-REGION_HALF[0]..REGION_HALF[0]),
                y: rng.gen_range(-REGION_HALF[1]..REGION_HALF[1]),
                yaw: rng.gen_range(0.0..45f64.to_radians()),
            })
            .collect();
        let mut scene = Scene::new(clips, Vec::new());
        let anchor = scene.default_anchor();
        // In-distribution layouts always leave room in front of the clips.
        if scene.lay_cord_flat(anchor, rng).is_err() {
            scene.cord.shape = vec![[anchor[0], anchor[1], CordParams::default().radius()]];
        }
        scene
    }

    /// Where the cord's fixed end goes by default: 22 cm left of the first clip, near the row.
    pub fn default_anchor(&self) -> [f64; 2] {
        let first = self.clips.iter().map(|c| c.x).fold(f64::INFINITY, f64::min);
        let first = if first.is_finite() { first } else { 0.0 };
        [first - 0.22, -0.02]
    }

    /// Lays the cord flat in front of the clips in a random smooth shape from `anchor`, as
    /// the paper does before every trial, and puts one marker per clip on it. Fails if no
    /// shape clear of the clips is found in 1000 tries (clips too far forward).
    pub fn lay_cord_flat(&mut self, anchor: [f64; 2], rng: &mut impl Rng) -> Result<(), SimError> {
        for _ in 0..1000 {
            let shape = random_flat_shape(anchor, rng);
            if self.shape_is_clear(&shape) {
                self.cord.shape = shape;
                self.cord.markers = self.default_markers();
                return Ok(());
            }
        }
        Err(SimError::InvalidScene(format!(
            "no flat cord shape from ({:.2}, {:.2}) stays 4 cm clear of the clips; move the clips or the anchor",
            anchor[0], anchor[1]
        )))
    }

    /// One clip from the training distribution (the middle region), the cord grasped about
    /// 5 cm beyond the clip along its slot axis, shaped easy or hard near the grasp.
    pub fn sample_single_clip(shape: CordShape, rng: &mut impl Rng) -> Self {
        Self::single_clip(Self::sample_single_clip_pose(rng), shape)
    }

    /// A clip pose from the single-clip training distribution: the middle region, yaw 0-45
    /// degrees.
    pub fn sample_single_clip_pose(rng: &mut impl Rng) -> ClipSpec {
        ClipSpec {
            x: rng.gen_range(-REGION_HALF[0]..REGION_HALF[0]),
            y: rng.gen_range(-REGION_HALF[1]..REGION_HALF[1]),
            yaw: rng.gen_range(0.0..45f64.to_radians()),
        }
    }

    /// One clip at `clip`, the cord grasped about 5 cm beyond it along its slot axis, shaped
    /// easy or hard near the grasp, laid exactly as the nominal shape.
    pub fn single_clip(clip: ClipSpec, shape: CordShape) -> Self {
        Self::single_clip_laid(clip, shape, &CordLay::default())
    }

    /// The same with the cord laid as `lay` says, differing from the nominal shape as it does
    /// between two trials in which a person put the cord down by hand.
    pub fn single_clip_laid(clip: ClipSpec, shape: CordShape, lay: &CordLay) -> Self {
        let frame = Pose4::new(clip.x, clip.y, 0.0, clip.yaw);
        let r = CordParams::default().radius();
        // The fixed end lies to the left in the table frame, as the previous clip would be, so
        // the taut cord meets the slot at the clip's yaw (0-45 degrees), not along it. Near
        // the grasp the shape is set in the clip frame (x along the slot).
        let anchor = Vec3::new(clip.x - 0.40, clip.y - 0.03, r);
        let g = [0.06, -0.03];
        let near: Vec<[f64; 2]> = match shape {
            CordShape::Easy => vec![
                [-0.1, -0.03],
                [0.0, -0.03],
                g,
                [0.14, -0.03],
                [0.24, -0.05],
                [0.32, -0.10],
                [0.36, -0.18],
            ],
            CordShape::Hard => vec![
                [-0.1, -0.065],
                [0.0, -0.065],
                [0.035, -0.062],
                [0.055, -0.05],
                g,
                [0.062, 0.0],
                [0.07, 0.06],
                [0.10, 0.12],
                [0.18, 0.16],
                [0.30, 0.17],
            ],
        };
        let gi = near.iter().position(|p| *p == g).unwrap_or(0);
        let near = lay.apply(&near, g);
        let g = near[gi];
        let mut pts = vec![anchor, anchor + Vec3::new(0.12, 0.0, 0.0)];
        pts.extend(
            near.iter()
                .map(|p| frame.to_world(&Vec3::new(p[0], p[1], r))),
        );
        let shape_pts = catmull_rom(&pts, 0.004);
        let mut scene = Scene::new(
            vec![clip.clone()],
            shape_pts.iter().map(|p| [p.x, p.y, p.z]).collect(),
        );
        let s = arc_length_to(&shape_pts, &frame.to_world(&Vec3::new(g[0], g[1], r)));
        let tangent_yaw = lay.turn
            + match shape {
                CordShape::Easy => clip.yaw,
                CordShape::Hard => clip.yaw + std::f64::consts::FRAC_PI_2,
            };
        let gw = frame.to_world(&Vec3::new(g[0], g[1], 0.0));
        scene.tcp_start = Pose4::new(gw.x, gw.y, 0.0015, tangent_yaw);
        scene.grasp_at = Some(s);
        scene.cord.markers = scene.default_markers();
        scene
    }
    /// The same scene starting with the cord grasped at arc length `s` (m): the TCP sits on the
    /// cord's initial centre line there, fingers along the cord.
    pub fn with_grasp_at(mut self, s: f64) -> Self {
        let p = &self.cord.params;
        let poly: Vec<Vec3> = self.cord.shape.iter().map(|q| Vec3::from(*q)).collect();
        if poly.is_empty() {
            return self;
        }
        let pts = resample(&poly, p.segment_length(), p.segments);
        let f = (s / p.segment_length()).clamp(0.0, (pts.len() - 2) as f64);
        let k = f.floor() as usize;
        let q = pts[k] + (pts[k + 1] - pts[k]) * (f - k as f64);
        let t = pts[k + 1] - pts[k];
        self.tcp_start = Pose4::new(q.x, q.y, (q.z - p.radius()).max(0.0015), t.y.atan2(t.x));
        self.grasp_at = Some(s);
        self
    }

    /// One marker per clip, each just beyond where the routed cord would leave that clip.
    pub fn default_markers(&self) -> Vec<Marker> {
        let anchor = self
            .cord
            .shape
            .first()
            .map(|p| Vec3::from(*p))
            .unwrap_or_default();
        let mut s = 0.0;
        let mut prev = anchor;
        self.clips
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let here = Vec3::new(c.x, c.y, anchor.z);
                s += (here - prev).norm();
                prev = here;
                Marker {
                    s: s + 0.07,
                    colour: MARKER_COLOURS[i % MARKER_COLOURS.len()],
                }
            })
            .collect()
    }

    fn shape_is_clear(&self, shape: &[[f64; 3]]) -> bool {
        let [hx, hy] = self.table_half;
        shape.iter().all(|p| {
            p[0].abs() < hx - 0.03
                && p[1].abs() < hy - 0.03
                && self
                    .clips
                    .iter()
                    .all(|c| ((p[0] - c.x).powi(2) + (p[1] - c.y).powi(2)).sqrt() > 0.04)
        })
    }
}

/// A random smooth curve of about 1.1 m from `anchor`, lying flat in front of the clip row.
fn random_flat_shape(anchor: [f64; 2], rng: &mut impl Rng) -> Vec<[f64; 3]> {
    let r = CordParams::default().radius();
    let mut pts = vec![Vec3::new(anchor[0], anchor[1], r)];
    let mut p = Vec3::new(
        anchor[0] + rng.gen_range(0.0..0.06),
        rng.gen_range(-0.16..-0.10),
        r,
    );
    pts.push(p);
    let mut len = (pts[1] - pts[0]).norm();
    while len < 1.15 {
        let step = Vec3::new(rng.gen_range(0.08..0.16), rng.gen_range(-0.07..0.07), 0.0);
        let mut q = p + step;
        q.y = q.y.clamp(-0.33, -0.10);
        if q.x > 0.5 {
            // Out of room on the right: fold back further in front.
            q = Vec3::new(p.x - rng.gen_range(0.05..0.1), (p.y - 0.08).max(-0.34), r);
        }
        len += (q - p).norm();
        pts.push(q);
        p = q;
    }
    catmull_rom(&pts, 0.004)
        .iter()
        .map(|p| [p.x, p.y, p.z])
        .collect()
}

/// A Catmull-Rom spline through `pts`, sampled every `ds` metres or closer.
pub fn catmull_rom(pts: &[Vec3], ds: f64) -> Vec<Vec3> {
    if pts.len() < 2 {
        return pts.to_vec();
    }
    let mut out = vec![pts[0]];
    for i in 0..pts.len() - 1 {
        let p0 = if i == 0 {
            pts[0] * 2.0 - pts[1]
        } else {
            pts[i - 1]
        };
        let (p1, p2) = (pts[i], pts[i + 1]);
        let p3 = if i + 2 < pts.len() {
            pts[i + 2]
        } else {
            pts[i + 1] * 2.0 - pts[i]
        };
        let n = (((p2 - p1).norm() / ds).ceil() as usize).max(1);
        for k in 1..=n {
            let t = k as f64 / n as f64;
            let (t2, t3) = (t * t, t * t * t);
            let p = (p1 * 2.0
                + (p2 - p0) * t
                + (p0 * 2.0 - p1 * 5.0 + p2 * 4.0 - p3) * t2
                + (p1 * 3.0 - p0 - p2 * 3.0 + p3) * t3)
                * 0.5;
            out.push(p);
        }
    }
    out
}

/// Resamples a polyline into `n + 1` points `step` apart along its arc length, extending it
/// straight past its end if it is too short.
pub fn resample(poly: &[Vec3], step: f64, n: usize) -> Vec<Vec3> {
    let mut out = Vec::with_capacity(n + 1);
    out.push(poly[0]);
    let mut seg = 0;
    let mut along = 0.0; // distance already used on segment `seg`
    for _ in 0..n {
        let mut need = step;
        loop {
            if seg + 1 >= poly.len() {
                let last = *out.last().unwrap_or(&poly[0]);
                let dir = if poly.len() >= 2 {
                    (poly[poly.len() - 1] - poly[poly.len() - 2])
                        .try_normalize(1e-12)
                        .unwrap_or_else(Vec3::x)
                } else {
                    Vec3::x()
                };
                out.push(last + dir * need);
                break;
            }
            let d = poly[seg + 1] - poly[seg];
            let len = d.norm();
            if len - along >= need {
                along += need;
                out.push(poly[seg] + d * (along / len));
                break;
            }
            need -= len - along;
            seg += 1;
            along = 0.0;
        }
    }
    // Arc-length resampling of a curved polyline shortens chords slightly: rescale each chord.
    for i in 1..out.len() {
        let d = out[i] - out[i - 1];
        let fixed = out[i - 1] + d * (step / d.norm().max(1e-12));
        let shift = fixed - out[i];
        for p in out[i..].iter_mut() {
            *p += shift;
        }
    }
    out
}

fn arc_length_to(poly: &[Vec3], target: &Vec3) -> f64 {
    let mut s = 0.0;
    let mut best = (f64::INFINITY, 0.0);
    for w in poly.windows(2) {
        let t = crate::geom::closest_param(&w[0], &w[1], target);
        let q = w[0] + (w[1] - w[0]) * t;
        let d = (q - target).norm();
        let len = (w[1] - w[0]).norm();
        if d < best.0 {
            best = (d, s + t * len);
        }
        s += len;
    }
    best.1
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn laid_cords_vary_but_stay_clear_of_the_jaws() {
        let clip = ClipSpec {
            x: 0.02,
            y: -0.01,
            yaw: 0.4,
        };
        for shape in [CordShape::Easy, CordShape::Hard] {
            let nominal = Scene::single_clip(clip.clone(), shape);
            assert_eq!(
                nominal,
                Scene::single_clip_laid(clip.clone(), shape, &CordLay::default())
            );
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
            let frame = Pose4::new(clip.x, clip.y, 0.0, clip.yaw);
            let g = ClipGeometry::default();
            let mut moved = 0.0f64;
            for _ in 0..40 {
                let laid = Scene::single_clip_laid(clip.clone(), shape, &CordLay::sample(&mut rng));
                laid.validate().expect("valid");
                moved = moved.max((laid.tcp_start.position - nominal.tcp_start.position).norm());
                for p in &laid.cord.shape {
                    let q = frame.to_local(&Vec3::from(*p));
                    let beside_jaw = q.y.abs() > 0.5 * g.opening + g.jaw_thickness + 0.0032;
                    assert!(
                        q.x.abs() > 0.5 * g.length + 0.0032 || beside_jaw,
                        "{shape:?}: cord in a jaw at {q:?}"
                    );
                }
            }
            assert!(moved > 0.004, "{shape:?}: the grasp moved only {moved} m");
        }
    }

    #[test]
    fn layouts_follow_the_paper_regions() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for _ in 0..50 {
            let s = Scene::sample_layout(3, &mut rng);
            s.validate().expect("valid");
            for (i, c) in s.clips.iter().enumerate() {
                let cx = -REGION_PITCH + REGION_PITCH * i as f64;
                assert!((c.x - cx).abs() <= REGION_HALF[0] && c.y.abs() <= REGION_HALF[1]);
                assert!((0.0..=45f64.to_radians()).contains(&c.yaw));
            }
            assert_eq!(s.cord.markers.len(), 3);
        }
    }

    #[test]
    fn resample_keeps_exact_spacing() {
        let pts = catmull_rom(
            &[
                Vec3::zeros(),
                Vec3::new(0.1, 0.05, 0.0),
                Vec3::new(0.2, -0.05, 0.0),
            ],
            0.004,
        );
        let out = resample(&pts, 0.0125, 30);
        assert_eq!(out.len(), 31);
        for w in out.windows(2) {
            assert!(((w[1] - w[0]).norm() - 0.0125).abs() < 1e-9);
        }
    }

    #[test]
    fn bad_segment_length_is_refused_with_the_reason() {
        let mut s = Scene::new(vec![], vec![[0.0, 0.0, 0.003]]);
        s.cord.params.segments = 160;
        let e = s.validate().expect_err("6.25 mm segments");
        assert!(e.to_string().contains("6.25 mm"), "{e}");
    }
}
