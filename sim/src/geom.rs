//! Small geometry kit: 4-DoF poses, upright oriented boxes and closest-point queries.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// A point or vector in metres, table frame unless said otherwise.
pub type Vec3 = Vector3<f64>;

/// A 4-DoF pose: position (m) and yaw (rad) about the table's +z axis.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose4 {
    /// Position in metres.
    pub position: Vec3,
    /// Rotation about +z in radians.
    pub yaw: f64,
}

impl Pose4 {
    /// A pose from coordinates.
    pub fn new(x: f64, y: f64, z: f64, yaw: f64) -> Self {
        Self {
            position: Vec3::new(x, y, z),
            yaw,
        }
    }

    /// The pose as a rigid transform (frame -> table).
    pub fn isometry(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(self.position),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.yaw),
        )
    }

    /// Maps a point from this frame to the table frame.
    pub fn to_world(&self, local: &Vec3) -> Vec3 {
        self.position + rotate_z(local, self.yaw)
    }

    /// Maps a point from the table frame into this frame.
    pub fn to_local(&self, world: &Vec3) -> Vec3 {
        rotate_z(&(world - self.position), -self.yaw)
    }
}

/// Rotates `v` by `yaw` about +z.
#[inline]
pub fn rotate_z(v: &Vec3, yaw: f64) -> Vec3 {
    let (s, c) = yaw.sin_cos();
    Vec3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z)
}

/// Wraps an angle to (-pi, pi].
pub fn wrap_angle(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a <= -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}

/// An upright box (rotated about z only), the shape of every rigid body in the work cell.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Obb {
    /// Centre in the table frame.
    pub centre: Vec3,
    /// Half extents along the box's own axes.
    pub half: Vec3,
    cos: f64,
    sin: f64,
    /// Yaw of the box axes.
    pub yaw: f64,
}

/// Where a capsule touches a box, if it does.
#[derive(Clone, Copy, Debug)]
pub struct CapsuleHit {
    /// Parameter of the contact point along the capsule axis, 0 at `a`, 1 at `b`.
    pub t: f64,
    /// Unit normal pointing from the box towards the capsule.
    pub normal: Vec3,
    /// Penetration depth (m), positive when overlapping.
    pub depth: f64,
}

impl Obb {
    /// A box from its centre, half extents and yaw.
    pub fn new(centre: Vec3, half: Vec3, yaw: f64) -> Self {
        let (sin, cos) = yaw.sin_cos();
        Self {
            centre,
            half,
            cos,
            sin,
            yaw,
        }
    }

    /// A point of the table frame in box coordinates.
    #[inline]
    pub fn to_local(&self, p: &Vec3) -> Vec3 {
        let d = p - self.centre;
        Vec3::new(
            self.cos * d.x + self.sin * d.y,
            -self.sin * d.x + self.cos * d.y,
            d.z,
        )
    }

    /// A vector in box coordinates mapped to the table frame.
    #[inline]
    pub fn dir_to_world(&self, v: &Vec3) -> Vec3 {
        Vec3::new(
            self.cos * v.x - self.sin * v.y,
            self.sin * v.x + self.cos * v.y,
            v.z,
        )
    }

    /// The closest point of the box to `p`, in box coordinates (p itself when inside).
    #[inline]
    fn clamp_local(&self, l: &Vec3) -> Vec3 {
        Vec3::new(
            l.x.clamp(-self.half.x, self.half.x),
            l.y.clamp(-self.half.y, self.half.y),
            l.z.clamp(-self.half.z, self.half.z),
        )
    }

    /// Distance from `p` to the box (0 inside).
    pub fn distance(&self, p: &Vec3) -> f64 {
        let l = self.to_local(p);
        (l - self.clamp_local(&l)).norm()
    }

    /// Axis-aligned bounds of the box in the table frame.
    pub fn aabb(&self) -> (Vec3, Vec3) {
        let ex = self.cos.abs() * self.half.x + self.sin.abs() * self.half.y;
        let ey = self.sin.abs() * self.half.x + self.cos.abs() * self.half.y;
        let e = Vec3::new(ex, ey, self.half.z);
        (self.centre - e, self.centre + e)
    }

    /// The eight corners in the table frame.
    pub fn corners(&self) -> [Vec3; 8] {
        let mut out = [Vec3::zeros(); 8];
        for (i, c) in out.iter_mut().enumerate() {
            let l = Vec3::new(
                if i & 1 == 0 {
                    -self.half.x
                } else {
                    self.half.x
                },
                if i & 2 == 0 {
                    -self.half.y
                } else {
                    self.half.y
                },
                if i & 4 == 0 {
                    -self.half.z
                } else {
                    self.half.z
                },
            );
            *c = self.centre + self.dir_to_world(&l);
        }
        out
    }

    /// Contact between the capsule `a`-`b` of radius `r` and the box, if closer than `r`.
    ///
    /// Closest points by alternating projection (converges for convex pairs; three rounds are
    /// plenty because a substep moves the cord a tiny fraction of its radius).
    #[inline]
    pub fn capsule_contact(&self, a: &Vec3, b: &Vec3, r: f64) -> Option<CapsuleHit> {
        let la = self.to_local(a);
        let lb = self.to_local(b);
        let ab = lb - la;
        let len2 = ab.norm_squared();
        let mut t = 0.5;
        let mut q = self.clamp_local(&(la + ab * t));
        for _ in 0..3 {
            t = if len2 > 1e-18 {
                ((q - la).dot(&ab) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            q = self.clamp_local(&(la + ab * t));
        }
        let c = la + ab * t;
        let d = c - q;
        let dist2 = d.norm_squared();
        if dist2 >= r * r {
            return None;
        }
        if dist2 > 1e-18 {
            let dist = dist2.sqrt();
            return Some(CapsuleHit {
                t,
                normal: self.dir_to_world(&(d / dist)),
                depth: r - dist,
            });
        }
        // The axis is inside the box: leave through the nearest face.
        let gaps = [
            self.half.x - c.x.abs(),
            self.half.y - c.y.abs(),
            self.half.z - c.z.abs(),
        ];
        let (axis, gap) =
            gaps.iter()
                .copied()
                .enumerate()
                .fold(
                    (0, f64::INFINITY),
                    |best, (i, g)| if g < best.1 { (i, g) } else { best },
                );
        let mut n = Vec3::zeros();
        n[axis] = if c[axis] >= 0.0 { 1.0 } else { -1.0 };
        Some(CapsuleHit {
            t,
            normal: self.dir_to_world(&n),
            depth: r + gap,
        })
    }
}

/// Whether two closed intervals overlap.
#[inline]
pub fn aabb_overlap(a: &(Vec3, Vec3), b: &(Vec3, Vec3)) -> bool {
    a.0.x <= b.1.x
        && b.0.x <= a.1.x
        && a.0.y <= b.1.y
        && b.0.y <= a.1.y
        && a.0.z <= b.1.z
        && b.0.z <= a.1.z
}

/// Whether the footprints (xy projections) of two upright boxes overlap (separating axes).
pub fn footprints_overlap(a: &Obb, b: &Obb) -> bool {
    let axes = [
        (a.cos, a.sin),
        (-a.sin, a.cos),
        (b.cos, b.sin),
        (-b.sin, b.cos),
    ];
    let project = |o: &Obb, ax: (f64, f64)| {
        let c = o.centre.x * ax.0 + o.centre.y * ax.1;
        let ux = (o.cos * ax.0 + o.sin * ax.1).abs() * o.half.x;
        let uy = (-o.sin * ax.0 + o.cos * ax.1).abs() * o.half.y;
        (c - ux - uy, c + ux + uy)
    };
    axes.iter().all(|&ax| {
        let (a0, a1) = project(a, ax);
        let (b0, b1) = project(b, ax);
        a0 <= b1 && b0 <= a1
    })
}

/// Closest parameter on segment `a`-`b` to point `p`, in [0, 1].
#[inline]
pub fn closest_param(a: &Vec3, b: &Vec3, p: &Vec3) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    if len2 < 1e-18 {
        0.0
    } else {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_round_trip() {
        let p = Pose4::new(0.1, -0.2, 0.3, 0.7);
        let w = Vec3::new(0.4, 0.5, 0.6);
        assert!((p.to_world(&p.to_local(&w)) - w).norm() < 1e-12);
        let iso = p.isometry();
        assert!((iso.transform_point(&w.into()).coords - p.to_world(&w)).norm() < 1e-12);
    }

    #[test]
    fn capsule_above_box_touches_top_face() {
        let b = Obb::new(Vec3::zeros(), Vec3::new(0.01, 0.01, 0.01), 0.3);
        let hit = b
            .capsule_contact(
                &Vec3::new(-0.05, 0.0, 0.012),
                &Vec3::new(0.05, 0.0, 0.012),
                0.003,
            )
            .expect("touching");
        assert!((hit.depth - 0.001).abs() < 1e-9, "{hit:?}");
        assert!((hit.normal - Vec3::z()).norm() < 1e-9);
        assert!((hit.t - 0.5).abs() < 0.11);
        assert!(b
            .capsule_contact(
                &Vec3::new(-0.05, 0.0, 0.02),
                &Vec3::new(0.05, 0.0, 0.02),
                0.003
            )
            .is_none());
    }

    #[test]
    fn capsule_crossing_box_corner_finds_the_corner() {
        let b = Obb::new(Vec3::zeros(), Vec3::new(0.01, 0.01, 0.01), 0.0);
        // A diagonal segment passing 2 mm outside the (+x,+y) vertical edge.
        let off = 0.01 + 0.002 / 2f64.sqrt();
        let hit = b
            .capsule_contact(
                &Vec3::new(off + 0.05, off - 0.05, 0.0),
                &Vec3::new(off - 0.05, off + 0.05, 0.0),
                0.003,
            )
            .expect("touching");
        assert!((hit.depth - 0.001).abs() < 1e-6, "{hit:?}");
        assert!((hit.normal - Vec3::new(1.0, 1.0, 0.0).normalize()).norm() < 1e-6);
    }

    #[test]
    fn buried_axis_leaves_through_nearest_face() {
        let b = Obb::new(Vec3::zeros(), Vec3::new(0.01, 0.002, 0.01), 0.0);
        let hit = b
            .capsule_contact(
                &Vec3::new(-0.05, 0.001, 0.0),
                &Vec3::new(0.05, 0.001, 0.0),
                0.003,
            )
            .expect("buried");
        assert!((hit.normal - Vec3::y()).norm() < 1e-12);
        assert!((hit.depth - 0.004).abs() < 1e-12);
    }

    #[test]
    fn footprint_overlap_respects_rotation() {
        let a = Obb::new(Vec3::zeros(), Vec3::new(0.05, 0.005, 0.01), 0.0);
        let b = Obb::new(Vec3::new(0.0, 0.03, 0.0), Vec3::new(0.05, 0.005, 0.01), 0.0);
        assert!(!footprints_overlap(&a, &b));
        let c = Obb::new(
            Vec3::new(0.0, 0.03, 0.0),
            Vec3::new(0.05, 0.005, 0.01),
            std::f64::consts::FRAC_PI_2,
        );
        assert!(footprints_overlap(&a, &c));
    }
}
