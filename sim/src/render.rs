//! A small z-buffer rasteriser: flat-shaded triangles, Lambert lighting, RGB8 images.

use std::io::Write;
use std::path::Path;

use crate::camera::CameraModel;
use crate::error::SimError;
use crate::geom::{Obb, Vec3};

/// An RGB8 image, rows top to bottom.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Image {
    /// Width (pixels).
    pub width: usize,
    /// Height (pixels).
    pub height: usize,
    /// Row-major RGB bytes, `3 * width * height` of them.
    pub data: Vec<u8>,
}

impl Image {
    /// A black image.
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            data: vec![0; 3 * width * height],
        }
    }

    /// The colour at pixel `(x, y)`.
    pub fn pixel(&self, x: usize, y: usize) -> [u8; 3] {
        let i = 3 * (y * self.width + x);
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }

    /// The image as PNG bytes.
    pub fn encode_png(&self) -> Result<Vec<u8>, SimError> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width as u32, self.height as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc
                .write_header()
                .map_err(|e| SimError::Png(e.to_string()))?;
            w.write_image_data(&self.data)
                .map_err(|e| SimError::Png(e.to_string()))?;
        }
        Ok(out)
    }

    /// Writes the image as a PNG file (via a temporary file, so a crash never leaves half a file).
    pub fn save_png(&self, path: &Path) -> Result<(), SimError> {
        let bytes = self.encode_png()?;
        let tmp = path.with_extension("png.tmp");
        let io = |e: std::io::Error| SimError::Io {
            path: path.to_path_buf(),
            source: e,
        };
        let mut f = std::fs::File::create(&tmp).map_err(io)?;
        f.write_all(&bytes).map_err(io)?;
        drop(f);
        std::fs::rename(&tmp, path).map_err(io)
    }
}

/// A triangle with its final (already lit) colour.
#[derive(Clone, Copy, Debug)]
pub struct Tri {
    /// Vertices in the table frame.
    pub v: [Vec3; 3],
    /// Lit colour, 0..1 per channel.
    pub rgb: [f32; 3],
}

const LIGHT: [f64; 3] = [0.30, -0.45, 0.84];
const AMBIENT: f32 = 0.38;

/// Lambert shading of a face with unit normal `n` (two-sided: we look at both sides of faces).
pub fn shade(albedo: [f32; 3], n: &Vec3) -> [f32; 3] {
    let l = Vec3::from(LIGHT).normalize();
    let k = AMBIENT + (1.0 - AMBIENT) * n.dot(&l).abs() as f32;
    [albedo[0] * k, albedo[1] * k, albedo[2] * k]
}

/// Appends the twelve triangles of a box.
pub fn push_box(out: &mut Vec<Tri>, b: &Obb, albedo: [f32; 3]) {
    let c = b.corners();
    // Faces by corner index bits (x = 1, y = 2, z = 4).
    const FACES: [[usize; 4]; 6] = [
        [0, 2, 6, 4],
        [1, 3, 7, 5],
        [0, 1, 5, 4],
        [2, 3, 7, 6],
        [0, 1, 3, 2],
        [4, 5, 7, 6],
    ];
    for f in FACES {
        let n = (c[f[1]] - c[f[0]]).cross(&(c[f[3]] - c[f[0]])).normalize();
        let rgb = shade(albedo, &n);
        out.push(Tri {
            v: [c[f[0]], c[f[1]], c[f[2]]],
            rgb,
        });
        out.push(Tri {
            v: [c[f[0]], c[f[2]], c[f[3]]],
            rgb,
        });
    }
}

/// Appends a hexagonal prism of radius `r` around the segment `a`-`b`, lengthened by `r / 2`
/// at both ends so that neighbouring segments overlap at the joints.
pub fn push_rod(out: &mut Vec<Tri>, a: &Vec3, b: &Vec3, r: f64, albedo: [f32; 3]) {
    let Some(axis) = (b - a).try_normalize(1e-12) else {
        return;
    };
    let helper = if axis.z.abs() < 0.9 {
        Vec3::z()
    } else {
        Vec3::x()
    };
    let u = axis.cross(&helper).normalize();
    let w = axis.cross(&u);
    let (a, b) = (a - axis * (0.5 * r), b + axis * (0.5 * r));
    let ring = |k: usize| {
        let ang = k as f64 * std::f64::consts::FRAC_PI_3;
        u * ang.cos() + w * ang.sin()
    };
    for k in 0..6 {
        let (d0, d1) = (ring(k), ring(k + 1));
        let n = (d0 + d1).normalize();
        let rgb = shade(albedo, &n);
        let (p0, p1, q0, q1) = (a + d0 * r, a + d1 * r, b + d0 * r, b + d1 * r);
        out.push(Tri {
            v: [p0, p1, q1],
            rgb,
        });
        out.push(Tri {
            v: [p0, q1, q0],
            rgb,
        });
    }
}

/// Draws triangles into an image with a z-buffer; reuses its buffers between frames.
#[derive(Clone, Debug, Default)]
pub struct Rasterizer {
    inv_depth: Vec<f32>,
}

const NEAR: f64 = 0.005;

impl Rasterizer {
    /// Clears `img` to `background` and draws every triangle of `layers` seen by `cam`.
    pub fn draw(
        &mut self,
        cam: &CameraModel,
        layers: &[&[Tri]],
        background: [u8; 3],
        img: &mut Image,
    ) {
        let (w, h) = (cam.intrinsics.width, cam.intrinsics.height);
        if img.width != w || img.height != h {
            *img = Image::new(w, h);
        }
        for px in img.data.chunks_exact_mut(3) {
            px.copy_from_slice(&background);
        }
        self.inv_depth.clear();
        self.inv_depth.resize(w * h, 0.0);
        let k = cam.intrinsics;
        let rt = cam.rotation.inverse();
        let m = rt.matrix();
        let to_cam = |p: &Vec3| m * (p - cam.position);
        for tri in layers.iter().flat_map(|l| l.iter()) {
            let c = [to_cam(&tri.v[0]), to_cam(&tri.v[1]), to_cam(&tri.v[2])];
            let rgb = [
                (tri.rgb[0].clamp(0.0, 1.0) * 255.0) as u8,
                (tri.rgb[1].clamp(0.0, 1.0) * 255.0) as u8,
                (tri.rgb[2].clamp(0.0, 1.0) * 255.0) as u8,
            ];
            let inside = c.iter().filter(|p| p.z >= NEAR).count();
            match inside {
                0 => continue,
                3 => self.fill(&k, &c, rgb, img),
                _ => {
                    // Clip against the near plane (Sutherland-Hodgman), then fan.
                    let mut poly: [Vec3; 4] = [Vec3::zeros(); 4];
                    let mut n = 0;
                    for i in 0..3 {
                        let (p, q) = (c[i], c[(i + 1) % 3]);
                        if p.z >= NEAR {
                            poly[n] = p;
                            n += 1;
                        }
                        if (p.z >= NEAR) != (q.z >= NEAR) {
                            let t = (NEAR - p.z) / (q.z - p.z);
                            poly[n] = p + (q - p) * t;
                            n += 1;
                        }
                    }
                    for i in 1..n - 1 {
                        self.fill(&k, &[poly[0], poly[i], poly[i + 1]], rgb, img);
                    }
                }
            }
        }
    }

    fn fill(
        &mut self,
        k: &crate::camera::Intrinsics,
        c: &[Vec3; 3],
        rgb: [u8; 3],
        img: &mut Image,
    ) {
        let (w, h) = (k.width as f64, k.height as f64);
        let mut sx = [0.0f64; 3];
        let mut sy = [0.0f64; 3];
        let mut iz = [0.0f64; 3];
        for i in 0..3 {
            iz[i] = 1.0 / c[i].z;
            sx[i] = k.fx * c[i].x * iz[i] + k.cx;
            sy[i] = k.fy * c[i].y * iz[i] + k.cy;
        }
        let area = (sx[1] - sx[0]) * (sy[2] - sy[0]) - (sx[2] - sx[0]) * (sy[1] - sy[0]);
        if area.abs() < 1e-12 {
            return;
        }
        let x0 = sx
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min)
            .floor()
            .max(0.0);
        let x1 = sx
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max)
            .ceil()
            .min(w);
        let y0 = sy
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min)
            .floor()
            .max(0.0);
        let y1 = sy
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max)
            .ceil()
            .min(h);
        if x0 >= x1 || y0 >= y1 {
            return;
        }
        let inv_area = 1.0 / area;
        // Edge function of edge (i -> j) evaluated at (px, py), as a + b px + c py.
        let edge = |i: usize, j: usize| {
            let a = sx[i] * sy[j] - sx[j] * sy[i];
            let b = sy[i] - sy[j];
            let cc = sx[j] - sx[i];
            (a * inv_area, b * inv_area, cc * inv_area)
        };
        // Barycentric weight of vertex 0 is the edge (1 -> 2), and so on.
        let e0 = edge(1, 2);
        let e1 = edge(2, 0);
        let e2 = edge(0, 1);
        let width = k.width;
        for py in y0 as usize..y1 as usize {
            let fy = py as f64 + 0.5;
            let row = py * width;
            for px in x0 as usize..x1 as usize {
                let fx = px as f64 + 0.5;
                let b0 = e0.0 + e0.1 * fx + e0.2 * fy;
                let b1 = e1.0 + e1.1 * fx + e1.2 * fy;
                let b2 = e2.0 + e2.1 * fx + e2.2 * fy;
                if b0 < 0.0 || b1 < 0.0 || b2 < 0.0 {
                    continue;
                }
                let z = (b0 * iz[0] + b1 * iz[1] + b2 * iz[2]) as f32;
                let idx = row + px;
                if z > self.inv_depth[idx] {
                    self.inv_depth[idx] = z;
                    img.data[3 * idx..3 * idx + 3].copy_from_slice(&rgb);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;

    #[test]
    fn nearer_box_occludes_farther_box() {
        let k = Intrinsics {
            fx: 64.0,
            fy: 64.0,
            cx: 32.0,
            cy: 32.0,
            width: 64,
            height: 64,
        };
        let cam = CameraModel::look_at(k, Vec3::new(0.0, 0.0, 1.0), Vec3::zeros());
        let mut tris = Vec::new();
        push_box(
            &mut tris,
            &Obb::new(Vec3::new(0.0, 0.0, 0.5), Vec3::repeat(0.05), 0.0),
            [1.0, 0.0, 0.0],
        );
        let mut far = Vec::new();
        push_box(
            &mut far,
            &Obb::new(Vec3::zeros(), Vec3::repeat(0.2), 0.0),
            [0.0, 0.0, 1.0],
        );
        let mut img = Image::new(64, 64);
        // Draw the far box last: the z-buffer, not the order, must decide.
        Rasterizer::default().draw(&cam, &[&tris, &far], [0, 0, 0], &mut img);
        let centre = img.pixel(32, 32);
        assert!(centre[0] > 0 && centre[2] == 0, "{centre:?}");
        let edge = img.pixel(20, 32);
        assert!(edge[2] > 0 && edge[0] == 0, "{edge:?}");
        assert_eq!(img.pixel(0, 0), [0, 0, 0]);
    }

    #[test]
    fn triangle_crossing_near_plane_is_clipped_not_dropped() {
        let k = Intrinsics {
            fx: 32.0,
            fy: 32.0,
            cx: 32.0,
            cy: 32.0,
            width: 64,
            height: 64,
        };
        let cam = CameraModel::look_at(k, Vec3::new(0.0, -0.5, 0.05), Vec3::new(0.0, 1.0, 0.05));
        // A floor quad that starts behind the camera.
        let mut tris = Vec::new();
        let v = [
            Vec3::new(-1.0, -1.0, 0.0),
            Vec3::new(1.0, -1.0, 0.0),
            Vec3::new(1.0, 2.0, 0.0),
            Vec3::new(-1.0, 2.0, 0.0),
        ];
        tris.push(Tri {
            v: [v[0], v[1], v[2]],
            rgb: [0.0, 1.0, 0.0],
        });
        tris.push(Tri {
            v: [v[0], v[2], v[3]],
            rgb: [0.0, 1.0, 0.0],
        });
        let mut img = Image::new(64, 64);
        Rasterizer::default().draw(&cam, &[&tris], [0, 0, 0], &mut img);
        assert_eq!(
            img.pixel(32, 63)[1],
            255,
            "floor under the camera must be drawn"
        );
        assert_eq!(img.pixel(32, 0), [0, 0, 0], "sky above the horizon");
    }
}
