//! A small z-buffer rasteriser: Gouraud-shaded triangles, Lambert lighting, planar shadows on
//! the table, supersampling and sensor noise, RGB8 images.

use std::io::Write;
use std::path::Path;

use crate::appearance::Appearance;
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

/// A triangle with its final (already lit) colour at each vertex.
#[derive(Clone, Copy, Debug)]
pub struct Tri {
    /// Vertices in the table frame.
    pub v: [Vec3; 3],
    /// Lit colour at each vertex, 0..1 per channel (interpolated across the face).
    pub rgb: [[f32; 3]; 3],
}

impl Tri {
    /// A triangle of one colour.
    pub fn flat(v: [Vec3; 3], rgb: [f32; 3]) -> Self {
        Self { v, rgb: [rgb; 3] }
    }
}

/// A distant light and the ambient light around it.
#[derive(Clone, Copy, Debug)]
pub struct Light {
    /// Unit direction towards the light.
    pub dir: Vec3,
    /// Diffuse strength per channel.
    pub diffuse: [f32; 3],
    /// Ambient strength per channel.
    pub ambient: [f32; 3],
}

impl Light {
    /// The light of `appearance`.
    pub fn of(appearance: &Appearance) -> Self {
        let dir = Vec3::from(appearance.light_dir)
            .try_normalize(1e-9)
            .unwrap_or_else(Vec3::z);
        Self {
            dir,
            diffuse: appearance.light,
            ambient: appearance.ambient,
        }
    }

    /// Lambert shading of a surface with unit normal `n` (two-sided: we look at both sides of
    /// faces).
    pub fn shade(&self, albedo: [f32; 3], n: &Vec3) -> [f32; 3] {
        let cos = n.dot(&self.dir).abs() as f32;
        std::array::from_fn(|c| albedo[c] * (self.ambient[c] + self.diffuse[c] * cos))
    }

    /// The fraction of the table's light that remains in a shadow on it (ambient only).
    pub fn shadow_keep(&self) -> [f32; 3] {
        let cos = self.dir.z.abs() as f32;
        std::array::from_fn(|c| {
            let lit = self.ambient[c] + self.diffuse[c] * cos;
            if lit > 0.0 {
                self.ambient[c] / lit
            } else {
                1.0
            }
        })
    }

    /// Where `p` casts its shadow on the plane `z = height`.
    pub fn project(&self, p: &Vec3, height: f64) -> Vec3 {
        let dz = (p.z - height).max(0.0);
        let t = dz / self.dir.z.max(0.05);
        Vec3::new(p.x - self.dir.x * t, p.y - self.dir.y * t, height)
    }
}

/// Height (m) at which shadows are drawn: above the table, so that the table is what they
/// darken, and below the top of a cord lying on it, which hides them.
pub const SHADOW_HEIGHT: f64 = 0.0005;

/// Appends the twelve triangles of a box.
pub fn push_box(out: &mut Vec<Tri>, b: &Obb, albedo: [f32; 3], light: &Light) {
    let c = b.corners();
    for f in BOX_FACES {
        let n = (c[f[1]] - c[f[0]]).cross(&(c[f[3]] - c[f[0]])).normalize();
        let rgb = light.shade(albedo, &n);
        out.push(Tri::flat([c[f[0]], c[f[1]], c[f[2]]], rgb));
        out.push(Tri::flat([c[f[0]], c[f[2]], c[f[3]]], rgb));
    }
}

/// Faces of a box by corner index bits (x = 1, y = 2, z = 4).
const BOX_FACES: [[usize; 4]; 6] = [
    [0, 2, 6, 4],
    [1, 3, 7, 5],
    [0, 1, 5, 4],
    [2, 3, 7, 6],
    [0, 1, 3, 2],
    [4, 5, 7, 6],
];

/// Appends the shadow a box casts on the table: the convex hull of its corners flattened
/// along the light, so that every shadowed sample is covered once.
pub fn push_box_shadow(out: &mut Vec<Tri>, b: &Obb, light: &Light) {
    let c = b.corners().map(|p| light.project(&p, SHADOW_HEIGHT));
    let hull = convex_hull(&c);
    for i in 1..hull.len().saturating_sub(1) {
        out.push(Tri::flat([hull[0], hull[i], hull[i + 1]], [0.0; 3]));
    }
}

/// The convex hull (x, y) of points on one horizontal plane, counter-clockwise (monotone chain).
fn convex_hull(points: &[Vec3; 8]) -> Vec<Vec3> {
    let mut p = points.to_vec();
    p.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    let cross =
        |o: &Vec3, a: &Vec3, b: &Vec3| (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x);
    let mut hull: Vec<Vec3> = Vec::with_capacity(16);
    for pass in 0..2 {
        let start = hull.len();
        for q in p.iter() {
            while hull.len() >= start + 2
                && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], q) <= 0.0
            {
                hull.pop();
            }
            hull.push(*q);
        }
        hull.pop();
        if pass == 0 {
            p.reverse();
        }
    }
    hull
}

/// Sides of the polygonal cross-section of a rod.
const ROD_SIDES: usize = 8;

/// Appends an octagonal prism of radius `r` around the segment `a`-`b`, lengthened by `r / 2`
/// at both ends so that neighbouring segments overlap at the joints, shaded with the normals
/// of a round cylinder (so that it looks round, not faceted).
pub fn push_rod(out: &mut Vec<Tri>, a: &Vec3, b: &Vec3, r: f64, albedo: [f32; 3], light: &Light) {
    let Some(axis) = (b - a).try_normalize(1e-12) else {
        return;
    };
    let (u, w) = rod_frame(&axis);
    let (a, b) = (a - axis * (0.5 * r), b + axis * (0.5 * r));
    let step = std::f64::consts::TAU / ROD_SIDES as f64;
    let ring = |k: usize| {
        let ang = k as f64 * step;
        u * ang.cos() + w * ang.sin()
    };
    for k in 0..ROD_SIDES {
        let (d0, d1) = (ring(k), ring(k + 1));
        let (c0, c1) = (light.shade(albedo, &d0), light.shade(albedo, &d1));
        let (p0, p1, q0, q1) = (a + d0 * r, a + d1 * r, b + d0 * r, b + d1 * r);
        out.push(Tri {
            v: [p0, p1, q1],
            rgb: [c0, c1, c1],
        });
        out.push(Tri {
            v: [p0, q1, q0],
            rgb: [c0, c1, c0],
        });
    }
}

/// Appends the shadow of a rod of radius `r` around `a`-`b` on the table: the band the light
/// sees it as, flattened along the light.
pub fn push_rod_shadow(out: &mut Vec<Tri>, a: &Vec3, b: &Vec3, r: f64, light: &Light) {
    let Some(axis) = (b - a).try_normalize(1e-12) else {
        return;
    };
    // Across the rod as the light sees it.
    let across = axis
        .cross(&light.dir)
        .try_normalize(1e-9)
        .unwrap_or_else(|| rod_frame(&axis).0);
    let (a, b) = (a - axis * (0.5 * r), b + axis * (0.5 * r));
    let q = [
        a + across * r,
        a - across * r,
        b - across * r,
        b + across * r,
    ]
    .map(|p| light.project(&p, SHADOW_HEIGHT));
    out.push(Tri::flat([q[0], q[1], q[2]], [0.0; 3]));
    out.push(Tri::flat([q[0], q[2], q[3]], [0.0; 3]));
}

/// Two unit vectors perpendicular to `axis` and to each other.
fn rod_frame(axis: &Vec3) -> (Vec3, Vec3) {
    let helper = if axis.z.abs() < 0.9 {
        Vec3::z()
    } else {
        Vec3::x()
    };
    let u = axis.cross(&helper).normalize();
    (u, axis.cross(&u))
}

/// How a frame is finished: background, anti-aliasing, shadows and sensor noise.
#[derive(Clone, Copy, Debug)]
pub struct FrameStyle {
    /// Colour where nothing is seen.
    pub background: [u8; 3],
    /// Samples per pixel along each axis (1: none; 2: four samples per pixel, averaged).
    pub supersample: usize,
    /// Fraction of the light kept in a shadow, per channel.
    pub shadow_keep: [f32; 3],
    /// Standard deviation of the sensor noise (8-bit levels).
    pub noise: f32,
    /// Seed of this frame's noise.
    pub noise_key: u64,
}

impl Default for FrameStyle {
    fn default() -> Self {
        Self {
            background: [0, 0, 0],
            supersample: 1,
            shadow_keep: [1.0; 3],
            noise: 0.0,
            noise_key: 0,
        }
    }
}

/// Draws triangles into an image with a z-buffer, supersampled; reuses its buffers between
/// frames.
#[derive(Clone, Debug, Default)]
pub struct Rasterizer {
    inv_depth: Vec<f32>,
    colour: Vec<[f32; 3]>,
    shadowed: Vec<bool>,
}

const NEAR: f64 = 0.005;

/// The sample grid one frame is drawn on.
#[derive(Clone, Copy)]
struct Grid {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    width: usize,
    height: usize,
}

/// What a triangle does to the samples it covers.
#[derive(Clone, Copy, PartialEq)]
enum Pass {
    /// Writes colour and depth where nearer.
    Surface,
    /// Marks as shadowed where nearer than the surface drawn there, writes nothing else.
    Shadow,
}

impl Rasterizer {
    /// Clears the frame to the style's background, draws every triangle of `layers` seen by
    /// `cam`, darkens what `shadows` cover, and averages the samples into `img` with noise.
    pub fn draw(
        &mut self,
        cam: &CameraModel,
        layers: &[&[Tri]],
        shadows: &[Tri],
        style: &FrameStyle,
        img: &mut Image,
    ) {
        let k = cam.intrinsics;
        let (w, h) = (k.width, k.height);
        if img.width != w || img.height != h {
            *img = Image::new(w, h);
        }
        let ss = style.supersample.clamp(1, 4);
        let s = ss as f64;
        let grid = Grid {
            fx: k.fx * s,
            fy: k.fy * s,
            cx: k.cx * s,
            cy: k.cy * s,
            width: w * ss,
            height: h * ss,
        };
        let n = grid.width * grid.height;
        let bg = style.background.map(|c| c as f32 / 255.0);
        self.inv_depth.clear();
        self.inv_depth.resize(n, 0.0);
        self.colour.clear();
        self.colour.resize(n, bg);
        let m = cam.rotation.inverse().matrix().to_owned();
        let to_cam = |p: &Vec3| m * (p - cam.position);
        for tri in layers.iter().flat_map(|l| l.iter()) {
            self.draw_tri(&grid, tri, &to_cam, Pass::Surface);
        }
        let shadowed = !shadows.is_empty();
        if shadowed {
            self.shadowed.clear();
            self.shadowed.resize(n, false);
            for tri in shadows {
                self.draw_tri(&grid, tri, &to_cam, Pass::Shadow);
            }
        }
        self.resolve(&grid, ss, style, shadowed, img);
    }

    /// Averages each pixel's samples (darkened where `shadowed` marked them), adds the sensor
    /// noise and writes 8-bit RGB.
    fn resolve(&self, grid: &Grid, ss: usize, style: &FrameStyle, shadowed: bool, img: &mut Image) {
        let scale = 255.0 / (ss * ss) as f32;
        // A sum of two uniform bytes is triangular with standard deviation 255 / sqrt(6).
        let noise_scale = style.noise * 6f32.sqrt() / 255.0;
        let keep = style.shadow_keep;
        for py in 0..img.height {
            for px in 0..img.width {
                let mut sum = [0.0f32; 3];
                for sy in 0..ss {
                    let row = (py * ss + sy) * grid.width + px * ss;
                    let samples = &self.colour[row..row + ss];
                    let mut add = |c: [f32; 3]| (0..3).for_each(|k| sum[k] += c[k]);
                    // The shadow test stays out of the unshadowed frame's sample loop.
                    if shadowed {
                        for (c, &dark) in samples.iter().zip(&self.shadowed[row..row + ss]) {
                            add(if dark {
                                std::array::from_fn(|i| c[i] * keep[i])
                            } else {
                                *c
                            });
                        }
                    } else {
                        samples.iter().for_each(|c| add(*c));
                    }
                }
                let i = py * img.width + px;
                let noise = if style.noise > 0.0 {
                    let bits = splitmix64(style.noise_key ^ (i as u64).wrapping_mul(0x9E37_79B9));
                    let byte = |k: u32| ((bits >> (8 * k)) & 0xff) as f32;
                    [0, 2, 4].map(|k| (byte(k) + byte(k + 1) - 255.0) * noise_scale)
                } else {
                    [0.0; 3]
                };
                for c in 0..3 {
                    let v = sum[c] * scale + noise[c];
                    img.data[3 * i + c] = (v + 0.5).clamp(0.0, 255.0) as u8;
                }
            }
        }
    }

    fn draw_tri(&mut self, grid: &Grid, tri: &Tri, to_cam: &impl Fn(&Vec3) -> Vec3, pass: Pass) {
        let c = [to_cam(&tri.v[0]), to_cam(&tri.v[1]), to_cam(&tri.v[2])];
        let inside = c.iter().filter(|p| p.z >= NEAR).count();
        match inside {
            0 => {}
            3 => self.fill(grid, &c, &tri.rgb, pass),
            _ => {
                // Clip against the near plane (Sutherland-Hodgman), then fan.
                let mut poly = [Vec3::zeros(); 4];
                let mut col = [[0.0f32; 3]; 4];
                let mut n = 0;
                for i in 0..3 {
                    let j = (i + 1) % 3;
                    let (p, q) = (c[i], c[j]);
                    if p.z >= NEAR {
                        poly[n] = p;
                        col[n] = tri.rgb[i];
                        n += 1;
                    }
                    if (p.z >= NEAR) != (q.z >= NEAR) {
                        let t = (NEAR - p.z) / (q.z - p.z);
                        poly[n] = p + (q - p) * t;
                        let t = t as f32;
                        col[n] =
                            std::array::from_fn(|k| tri.rgb[i][k] * (1.0 - t) + tri.rgb[j][k] * t);
                        n += 1;
                    }
                }
                for i in 1..n - 1 {
                    self.fill(
                        grid,
                        &[poly[0], poly[i], poly[i + 1]],
                        &[col[0], col[i], col[i + 1]],
                        pass,
                    );
                }
            }
        }
    }

    fn fill(&mut self, g: &Grid, c: &[Vec3; 3], rgb: &[[f32; 3]; 3], pass: Pass) {
        let (w, h) = (g.width as f64, g.height as f64);
        let mut sx = [0.0f64; 3];
        let mut sy = [0.0f64; 3];
        let mut iz = [0.0f64; 3];
        for i in 0..3 {
            iz[i] = 1.0 / c[i].z;
            sx[i] = g.fx * c[i].x * iz[i] + g.cx;
            sy[i] = g.fy * c[i].y * iz[i] + g.cy;
        }
        let area = (sx[1] - sx[0]) * (sy[2] - sy[0]) - (sx[2] - sx[0]) * (sy[1] - sy[0]);
        if area.abs() < 1e-12 {
            return;
        }
        let lo = |v: &[f64; 3]| v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = |v: &[f64; 3]| v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let (x0, x1) = (lo(&sx).floor().max(0.0), hi(&sx).ceil().min(w));
        let (y0, y1) = (lo(&sy).floor().max(0.0), hi(&sy).ceil().min(h));
        if x0 >= x1 || y0 >= y1 {
            return;
        }
        let inv_area = 1.0 / area;
        // Edge function of edge (i -> j) evaluated at (px, py), as a + b px + c py.
        let edge = |i: usize, j: usize| {
            let a = sx[i] * sy[j] - sx[j] * sy[i];
            let b = sy[i] - sy[j];
            let cc = sx[j] - sx[i];
            [a * inv_area, b * inv_area, cc * inv_area]
        };
        // Barycentric weight of vertex 0 is the edge (1 -> 2), and so on.
        let e = [edge(1, 2), edge(2, 0), edge(0, 1)];
        let flat = rgb[0] == rgb[1] && rgb[1] == rgb[2];
        let width = g.width;
        for py in y0 as usize..y1 as usize {
            let fy = py as f64 + 0.5;
            // The span of this row where all three weights are >= 0, found per edge.
            let (mut xa, mut xb) = (x0 + 0.5, x1 - 0.5);
            for ei in &e {
                let base = ei[0] + ei[2] * fy;
                if ei[1].abs() < 1e-15 {
                    if base < 0.0 {
                        xb = xa - 1.0;
                    }
                } else {
                    let x = -base / ei[1];
                    if ei[1] > 0.0 {
                        xa = xa.max(x);
                    } else {
                        xb = xb.min(x);
                    }
                }
            }
            if xa > xb {
                continue;
            }
            let (pa, pb) = (
                (xa - 0.5).ceil() as usize,
                ((xb - 0.5).floor() as usize).min(width - 1),
            );
            if pa > pb {
                continue;
            }
            // Weights and depth are affine along the row: step them.
            let fx = pa as f64 + 0.5;
            let mut b0 = e[0][0] + e[0][1] * fx + e[0][2] * fy;
            let mut b1 = e[1][0] + e[1][1] * fx + e[1][2] * fy;
            let mut z = b0 * iz[0] + b1 * iz[1] + (1.0 - b0 - b1) * iz[2];
            let dz = e[0][1] * (iz[0] - iz[2]) + e[1][1] * (iz[1] - iz[2]);
            // The span's slices: no bounds check and no branch on the pass or the shading in
            // the sample loop (the values and their order are those of a plain indexed loop).
            let span = py * width + pa..=py * width + pb;
            let depth = &mut self.inv_depth[span.clone()];
            let (step0, step1) = (e[0][1], e[1][1]);
            match pass {
                Pass::Surface if flat => {
                    for (d, c) in depth.iter_mut().zip(&mut self.colour[span]) {
                        let zf = z as f32;
                        if zf > *d {
                            *d = zf;
                            *c = rgb[0];
                        }
                        z += dz;
                    }
                }
                Pass::Surface => {
                    for (d, c) in depth.iter_mut().zip(&mut self.colour[span]) {
                        let zf = z as f32;
                        if zf > *d {
                            *d = zf;
                            let (w0, w1) = (b0 as f32, b1 as f32);
                            let w2 = 1.0 - w0 - w1;
                            *c = std::array::from_fn(|k| {
                                (rgb[0][k] * w0 + rgb[1][k] * w1 + rgb[2][k] * w2).max(0.0)
                            });
                        }
                        b0 += step0;
                        b1 += step1;
                        z += dz;
                    }
                }
                // Only where a surface was drawn: the background takes no shadow.
                Pass::Shadow => {
                    for (d, s) in depth.iter().zip(&mut self.shadowed[span]) {
                        if z as f32 > *d {
                            *s |= *d > 0.0;
                        }
                        z += dz;
                    }
                }
            }
        }
    }
}

/// A 64-bit mix of `x` (splitmix64's finaliser): cheap, well-spread noise bits.
fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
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
        let light = Light::of(&Appearance::default());
        let mut tris = Vec::new();
        push_box(
            &mut tris,
            &Obb::new(Vec3::new(0.0, 0.0, 0.5), Vec3::repeat(0.05), 0.0),
            [1.0, 0.0, 0.0],
            &light,
        );
        let mut far = Vec::new();
        push_box(
            &mut far,
            &Obb::new(Vec3::zeros(), Vec3::repeat(0.2), 0.0),
            [0.0, 0.0, 1.0],
            &light,
        );
        let mut img = Image::new(64, 64);
        // Draw the far box last: the z-buffer, not the order, must decide.
        let style = FrameStyle::default();
        Rasterizer::default().draw(&cam, &[&tris, &far], &[], &style, &mut img);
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
        tris.push(Tri::flat([v[0], v[1], v[2]], [0.0, 1.0, 0.0]));
        tris.push(Tri::flat([v[0], v[2], v[3]], [0.0, 1.0, 0.0]));
        let mut img = Image::new(64, 64);
        let style = FrameStyle::default();
        Rasterizer::default().draw(&cam, &[&tris], &[], &style, &mut img);
        assert_eq!(
            img.pixel(32, 63)[1],
            255,
            "floor under the camera must be drawn"
        );
        assert_eq!(img.pixel(32, 0), [0, 0, 0], "sky above the horizon");
    }
}
