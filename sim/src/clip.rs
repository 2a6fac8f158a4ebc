//! Clips: two rigid jaws with a slot between them and a compliant retaining lip on each jaw.

use crate::cable::Cable;
use crate::geom::{Obb, Pose4, Vec3};
use crate::params::ClipGeometry;

/// Which part of a clip a box is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ClipPart {
    /// A rigid jaw.
    Jaw,
    /// A compliant lip at the top of a jaw's inner face.
    Lip,
}

/// One clip placed on the table.
#[derive(Clone, Debug)]
pub struct Clip {
    /// Clip frame: origin on the table at the slot centre, x along the slot.
    pub pose: Pose4,
    /// Geometry in the clip frame.
    pub geometry: ClipGeometry,
    /// The boxes that make up the clip, with their part.
    pub boxes: Vec<(Obb, ClipPart)>,
    /// Axis-aligned bounds of each box, cached for the broad phase.
    pub bounds: Vec<(Vec3, Vec3)>,
    /// Bounds of the whole clip.
    pub aabb: (Vec3, Vec3),
    /// Index in `boxes` of the first lip (the broad phase's entry for the shoulder).
    pub first_lip: u8,
}

impl Clip {
    /// Builds the clip's boxes at `(x, y)` with yaw `yaw` (rad).
    pub fn new(x: f64, y: f64, yaw: f64, geometry: ClipGeometry) -> Self {
        let pose = Pose4::new(x, y, 0.0, yaw);
        let g = &geometry;
        let mut boxes = Vec::with_capacity(4);
        for side in [1.0, -1.0] {
            let jaw_c = Vec3::new(
                0.0,
                side * (0.5 * g.opening + 0.5 * g.jaw_thickness),
                0.5 * g.height,
            );
            let jaw_h = Vec3::new(0.5 * g.length, 0.5 * g.jaw_thickness, 0.5 * g.height);
            boxes.push((Obb::new(pose.to_world(&jaw_c), jaw_h, yaw), ClipPart::Jaw));
            let lip_w = 0.5 * (g.opening - g.lip_gap);
            let lip_c = Vec3::new(
                0.0,
                side * (0.5 * g.lip_gap + 0.5 * lip_w),
                g.lip_bottom + 0.5 * g.lip_height,
            );
            let lip_h = Vec3::new(0.5 * g.length, 0.5 * lip_w, 0.5 * g.lip_height);
            boxes.push((Obb::new(pose.to_world(&lip_c), lip_h, yaw), ClipPart::Lip));
        }
        let bounds: Vec<_> = boxes.iter().map(|(b, _)| b.aabb()).collect();
        let first_lip = boxes
            .iter()
            .position(|(_, p)| *p == ClipPart::Lip)
            .unwrap_or(0) as u8;
        let aabb = bounds.iter().fold(
            (Vec3::repeat(f64::INFINITY), Vec3::repeat(f64::NEG_INFINITY)),
            |acc, b| (acc.0.inf(&b.0), acc.1.sup(&b.1)),
        );
        Self {
            pose,
            geometry,
            boxes,
            bounds,
            aabb,
            first_lip,
        }
    }

    /// Whether a section of the cord lies inside the slot below the lip: the cord crosses the
    /// slot's mid-plane between the jaws with its axis under the lip's lower face.
    pub fn routed(&self, cable: &Cable) -> bool {
        let lip = self.geometry.lip_bottom;
        cable.x.windows(2).any(|seg| {
            self.slot_crossing(&seg[0], &seg[1])
                .is_some_and(|z| z < lip)
        })
    }

    /// Height of the cord axis where segment `a`-`b` crosses the slot's mid-plane between the
    /// jaws, if it does.
    pub fn slot_crossing(&self, a: &Vec3, b: &Vec3) -> Option<f64> {
        let a = self.pose.to_local(a);
        let b = self.pose.to_local(b);
        if (a.x > 0.0) == (b.x > 0.0) {
            return None;
        }
        let t = a.x / (a.x - b.x);
        let p = a + (b - a) * t;
        (p.y.abs() < 0.5 * self.geometry.opening).then_some(p.z)
    }

    /// The square shoulder under the lips against a clipped cord: the parameter along segment
    /// `a`-`b` of its highest point within the slot and how far (m) the cord's top there rises
    /// above the lips' lower face, when it does.
    pub fn shoulder_contact(&self, a: &Vec3, b: &Vec3, radius: f64) -> Option<(f64, f64)> {
        let g = &self.geometry;
        let (la, lb) = (self.pose.to_local(a), self.pose.to_local(b));
        let half = 0.5 * g.length;
        // The part of the segment between the slot's two ends.
        let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
        let dx = lb.x - la.x;
        if dx.abs() < 1e-12 {
            if la.x.abs() > half {
                return None;
            }
        } else {
            let (ta, tb) = ((-half - la.x) / dx, (half - la.x) / dx);
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
            if t0 > t1 {
                return None;
            }
        }
        let t = if la.z + (lb.z - la.z) * t1 > la.z + (lb.z - la.z) * t0 {
            t1
        } else {
            t0
        };
        let p = la + (lb - la) * t;
        let depth = p.z + radius - g.lip_bottom;
        // Only where a lip overhangs the cord is there a shoulder above it.
        let under_lip = p.y.abs() + radius > 0.5 * g.lip_gap;
        (p.y.abs() < 0.5 * g.opening && under_lip && depth > 0.0).then_some((t, depth))
    }

    /// Whether any part of the cord touches the clip (within 1 mm of contact).
    pub fn touched(&self, cable: &Cable) -> bool {
        let reach = cable.radius + 1e-3;
        let (lo, hi) = (
            self.aabb.0 - Vec3::repeat(reach),
            self.aabb.1 + Vec3::repeat(reach),
        );
        cable.x.windows(2).any(|seg| {
            let (a, b) = (seg[0], seg[1]);
            let near = a.inf(&b) <= hi && a.sup(&b) >= lo;
            near && self
                .boxes
                .iter()
                .any(|(obb, _)| obb.capsule_contact(&a, &b, reach).is_some())
        })
    }

    /// Deepest overlap (m) of the cord's capsules with a rigid jaw (0 when none): above the
    /// cord radius the cord's axis would be inside the jaw, i.e. tunnelling.
    pub fn max_jaw_penetration(&self, cable: &Cable) -> f64 {
        let mut worst: f64 = 0.0;
        for seg in cable.x.windows(2) {
            for (obb, part) in &self.boxes {
                if *part == ClipPart::Jaw {
                    if let Some(hit) = obb.capsule_contact(&seg[0], &seg[1], cable.radius) {
                        worst = worst.max(hit.depth);
                    }
                }
            }
        }
        worst
    }

    /// The paper's main failure: the cord touches the clip but is not in the slot.
    pub fn behind(&self, cable: &Cable) -> bool {
        !self.routed(cable) && self.touched(cable)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cord_through(points: &[Vec3]) -> Cable {
        Cable::new(points.to_vec(), 0.0125, 0.003175, 0.0005)
    }

    #[test]
    fn predicates_tell_slot_from_top_and_back() {
        let clip = Clip::new(0.1, 0.2, 0.5, ClipGeometry::default());
        let along = |z: f64, y: f64| {
            let pts: Vec<_> = (-4..=4)
                .map(|i| clip.pose.to_world(&Vec3::new(i as f64 * 0.0125, y, z)))
                .collect();
            cord_through(&pts)
        };
        let in_slot = along(0.0035, 0.0);
        assert!(clip.routed(&in_slot) && !clip.behind(&in_slot));
        let on_top = along(0.016 + 0.0032, 0.009);
        assert!(!clip.routed(&on_top) && clip.behind(&on_top));
        let beside = along(0.0032, 0.013 + 0.0035);
        assert!(!clip.routed(&beside) && clip.behind(&beside));
        let far = along(0.0032, 0.05);
        assert!(!clip.routed(&far) && !clip.behind(&far));
    }
}
