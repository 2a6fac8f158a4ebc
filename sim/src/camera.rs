//! Pinhole cameras with calibration (intrinsics and extrinsics) in OpenCV's convention:
//! camera x right, y down, z along the optical axis.

use nalgebra::{Matrix3, Rotation3};
use serde::{Deserialize, Serialize};

use crate::geom::{Pose4, Vec3};

/// The four cameras of the work cell.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CameraId {
    /// Wrist camera mounted at 45 degrees about the gripper axis.
    Wrist45,
    /// Wrist camera mounted at 225 degrees about the gripper axis.
    Wrist225,
    /// Calibrated top-down camera.
    Top,
    /// Front-facing side camera.
    Side,
}

impl CameraId {
    /// All cameras, in the dataset's order.
    pub const ALL: [CameraId; 4] = [
        CameraId::Wrist45,
        CameraId::Wrist225,
        CameraId::Top,
        CameraId::Side,
    ];

    /// The camera's name as the paper's dataset spells it.
    pub fn name(self) -> &'static str {
        match self {
            CameraId::Wrist45 => "wrist45",
            CameraId::Wrist225 => "wrist225",
            CameraId::Top => "top",
            CameraId::Side => "side",
        }
    }

    /// The camera with this name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.name() == name)
    }
}

/// Where a camera is fixed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum Mount {
    /// Fixed in the work cell; `eye` and `target` are table coordinates.
    World,
    /// Fixed to the gripper; `eye` and `target` are in the TCP frame.
    Gripper,
}

/// How a camera is placed and what it sees.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// What the camera is fixed to.
    pub mount: Mount,
    /// Optical centre (m) in the mount's frame.
    pub eye: [f64; 3],
    /// A point on the optical axis (m) in the mount's frame.
    pub target: [f64; 3],
    /// Horizontal field of view (degrees).
    pub fov_deg: f64,
    /// Image width (pixels).
    pub width: usize,
    /// Image height (pixels).
    pub height: usize,
    /// Anti-aliasing: samples per pixel along each axis, 1-4 (2: four samples averaged).
    #[serde(default = "default_supersample")]
    pub supersample: usize,
}

fn default_supersample() -> usize {
    2
}

impl CameraSpec {
    /// The same camera moved by up to `shift` metres along each axis and turned by up to
    /// `turn_deg` degrees of pan and tilt about its optical centre: mounted again, slightly
    /// differently.
    pub fn jittered(&self, shift: f64, turn_deg: f64, rng: &mut impl rand::Rng) -> Self {
        let mut u = |a: f64| if a > 0.0 { rng.gen_range(-a..a) } else { 0.0 };
        let eye = Vec3::from(self.eye) + Vec3::new(u(shift), u(shift), u(shift));
        let look = Vec3::from(self.target) - Vec3::from(self.eye);
        let (pan, tilt) = (u(turn_deg).to_radians(), u(turn_deg).to_radians());
        let side = look
            .cross(&Vec3::z())
            .try_normalize(1e-9)
            .unwrap_or_else(Vec3::x);
        let turned = Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(side), tilt)
            * Rotation3::from_axis_angle(&Vec3::z_axis(), pan)
            * look;
        let target = eye + turned;
        Self {
            eye: [eye.x, eye.y, eye.z],
            target: [target.x, target.y, target.z],
            ..self.clone()
        }
    }
}

/// Intrinsic parameters of a pinhole camera (pixels).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length along x (pixels).
    pub fx: f64,
    /// Focal length along y (pixels).
    pub fy: f64,
    /// Principal point x (pixels).
    pub cx: f64,
    /// Principal point y (pixels).
    pub cy: f64,
    /// Image width (pixels).
    pub width: usize,
    /// Image height (pixels).
    pub height: usize,
}

impl Intrinsics {
    /// The 3x3 camera matrix K.
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }
}

/// A calibrated camera at one instant: intrinsics and the camera-to-table transform.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraModel {
    /// Intrinsics.
    pub intrinsics: Intrinsics,
    /// Rotation from camera axes to table axes (columns: camera x, y, z in the table frame).
    pub rotation: Rotation3<f64>,
    /// Optical centre in the table frame (m).
    pub position: Vec3,
}

impl CameraModel {
    /// The camera described by `spec`, with the gripper at `tcp`.
    pub fn from_spec(spec: &CameraSpec, tcp: &Pose4) -> Self {
        let (eye, target) = match spec.mount {
            Mount::World => (Vec3::from(spec.eye), Vec3::from(spec.target)),
            Mount::Gripper => (
                tcp.to_world(&Vec3::from(spec.eye)),
                tcp.to_world(&Vec3::from(spec.target)),
            ),
        };
        let fx = 0.5 * spec.width as f64 / (0.5 * spec.fov_deg.to_radians()).tan();
        let intrinsics = Intrinsics {
            fx,
            fy: fx,
            cx: 0.5 * spec.width as f64,
            cy: 0.5 * spec.height as f64,
            width: spec.width,
            height: spec.height,
        };
        Self::look_at(intrinsics, eye, target)
    }

    /// A camera at `eye` looking at `target`, image "up" as close to table +z (or +y when
    /// looking within 25 degrees of straight down or up) as possible. The margin keeps a camera
    /// that looks nearly straight down, such as a jittered top camera, from turning its image
    /// with the direction of its tilt.
    pub fn look_at(intrinsics: Intrinsics, eye: Vec3, target: Vec3) -> Self {
        let z = (target - eye).try_normalize(1e-12).unwrap_or(-Vec3::z());
        let up = if z.z.abs() > 0.9 {
            Vec3::y()
        } else {
            Vec3::z()
        };
        let x = z.cross(&up).normalize();
        let y = z.cross(&x);
        let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
        Self {
            intrinsics,
            rotation,
            position: eye,
        }
    }

    /// A table point in camera coordinates.
    #[inline]
    pub fn to_camera(&self, p: &Vec3) -> Vec3 {
        self.rotation.inverse_transform_vector(&(p - self.position))
    }

    /// Pixel coordinates and depth of a table point, if it is in front of the camera.
    pub fn project(&self, p: &Vec3) -> Option<(f64, f64, f64)> {
        let c = self.to_camera(p);
        if c.z <= 1e-9 {
            return None;
        }
        let k = &self.intrinsics;
        Some((k.fx * c.x / c.z + k.cx, k.fy * c.y / c.z + k.cy, c.z))
    }

    /// The ray through pixel `(u, v)`: origin and unit direction in the table frame.
    pub fn pixel_ray(&self, u: f64, v: f64) -> (Vec3, Vec3) {
        let k = &self.intrinsics;
        let d = Vec3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0);
        (self.position, (self.rotation * d).normalize())
    }

    /// Where the ray through pixel `(u, v)` meets the horizontal plane at height `z`.
    pub fn pixel_to_plane(&self, u: f64, v: f64, z: f64) -> Option<Vec3> {
        let (o, d) = self.pixel_ray(u, v);
        if d.z.abs() < 1e-12 {
            return None;
        }
        let t = (z - o.z) / d.z;
        (t > 0.0).then(|| o + d * t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn project_and_ray_cast_invert_each_other() {
        let spec = CameraSpec {
            mount: Mount::World,
            eye: [0.05, -0.1, 0.9],
            target: [0.0, 0.0, 0.0],
            fov_deg: 60.0,
            width: 128,
            height: 128,
            supersample: 1,
        };
        let cam = CameraModel::from_spec(&spec, &Pose4::new(0.0, 0.0, 0.0, 0.0));
        let p = Vec3::new(0.12, -0.07, 0.003);
        let (u, v, _) = cam.project(&p).expect("visible");
        let q = cam.pixel_to_plane(u, v, 0.003).expect("hits the table");
        assert!((p - q).norm() < 1e-9, "{p} vs {q}");
    }

    /// A 128 x 128 camera with a 100 px focal length.
    fn intrinsics_128() -> Intrinsics {
        Intrinsics {
            fx: 100.0,
            fy: 100.0,
            cx: 64.0,
            cy: 64.0,
            width: 128,
            height: 128,
        }
    }

    #[test]
    fn a_slightly_tilted_top_camera_keeps_its_image_orientation() {
        let k = intrinsics_128();
        let eye = Vec3::new(0.0, 0.0, 1.0);
        let image_x = |target: Vec3| {
            let cam = CameraModel::look_at(k, eye, target);
            let (u0, v0, _) = cam.project(&Vec3::zeros()).expect("visible");
            let (u1, v1, _) = cam.project(&Vec3::new(0.1, 0.0, 0.0)).expect("visible");
            (v1 - v0).atan2(u1 - u0)
        };
        let straight = image_x(Vec3::zeros());
        for i in 0..8 {
            // Tilted by 2 degrees towards eight directions.
            let a = i as f64 * std::f64::consts::FRAC_PI_4;
            let off = 2f64.to_radians().tan();
            let turn = image_x(Vec3::new(off * a.cos(), off * a.sin(), 0.0)) - straight;
            assert!(
                turn.abs() < 0.05,
                "tilt towards {a:.2} rad turned the image by {turn:.2} rad"
            );
        }
    }

    #[test]
    fn image_axes_follow_opencv() {
        let k = intrinsics_128();
        // Looking along +y from the front, table +z must appear up (smaller v), +x right.
        let cam = CameraModel::look_at(k, Vec3::new(0.0, -1.0, 0.0), Vec3::zeros());
        let (u_right, _, _) = cam.project(&Vec3::new(0.1, 0.0, 0.0)).expect("visible");
        let (_, v_up, _) = cam.project(&Vec3::new(0.0, 0.0, 0.1)).expect("visible");
        assert!(u_right > 64.0 && v_up < 64.0);
    }
}
