//! How the scene looks: light, surface colours, shadows and sensor noise. The physics never
//! reads any of it; a seeded draw per episode ([`Appearance::randomised`]) is the visual
//! randomisation a policy trained here needs before it meets real cameras.

use rand::Rng;
use serde::{Deserialize, Serialize};

/// Light, colours and sensor of one episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct Appearance {
    /// Direction towards the (distant) light in the table frame; normalised on use, z > 0.
    pub light_dir: [f64; 3],
    /// Diffuse light, RGB (1 = full strength).
    pub light: [f32; 3],
    /// Ambient light, RGB: what a face turned away from the light, or in shadow, receives.
    pub ambient: [f32; 3],
    /// Albedo of the table's two alternating 10 cm tiles.
    pub table: [[f32; 3]; 2],
    /// Albedo of the cord between its markers.
    pub cord: [f32; 3],
    /// Albedo of the clip jaws.
    pub jaw: [f32; 3],
    /// Albedo of the clip lips.
    pub lip: [f32; 3],
    /// Colour where no surface is seen (8-bit RGB).
    pub background: [u8; 3],
    /// Whether the cord and the arm cast shadows on the table.
    pub shadows: bool,
    /// Standard deviation of the sensor noise added to every pixel (8-bit levels; 0: none).
    pub noise: f32,
    /// Seed of the sensor noise; a frame's noise depends on it, the camera and the time only.
    pub noise_seed: u64,
}

impl Default for Appearance {
    /// The nominal look: a light from the front right, grey tiles, a white cord, dark clips,
    /// shadows on, no sensor noise.
    fn default() -> Self {
        Self {
            light_dir: [0.30, -0.45, 0.84],
            light: [0.62; 3],
            ambient: [0.38; 3],
            table: [[0.74, 0.73, 0.70], [0.66, 0.65, 0.62]],
            cord: [0.93, 0.93, 0.90],
            jaw: [0.16, 0.17, 0.20],
            lip: [0.24, 0.25, 0.29],
            background: [38, 40, 46],
            shadows: true,
            noise: 0.0,
            noise_seed: 0,
        }
    }
}

/// Ranges of the visual randomisation. Colours stay unsaturated (saturation under 0.2) and
/// the light bright enough that a saturated marker keeps its hue and stands out: the marker
/// detector thresholds hue within 10 (of 180) and saturation above 0.23.
pub mod ranges {
    /// Elevation of the light above the table (degrees); its azimuth is uniform.
    pub const LIGHT_ELEVATION_DEG: (f64, f64) = (40.0, 85.0);
    /// Diffuse strength.
    pub const LIGHT: (f32, f32) = (0.45, 0.80);
    /// Ambient strength.
    pub const AMBIENT: (f32, f32) = (0.25, 0.45);
    /// Per-channel tint of the light (a colour temperature).
    pub const TINT: f32 = 0.06;
    /// Brightness of the lighter table tile; the other is 0.03-0.12 darker.
    pub const TABLE_VALUE: (f32, f32) = (0.45, 0.85);
    /// Brightness of the cord.
    pub const CORD_VALUE: (f32, f32) = (0.80, 0.97);
    /// Brightness of the clip jaws.
    pub const CLIP_VALUE: (f32, f32) = (0.08, 0.35);
    /// Largest saturation of the table, cord and clips.
    pub const SATURATION: f32 = 0.18;
    /// Sensor noise (8-bit levels, standard deviation).
    pub const NOISE: (f32, f32) = (1.0, 4.0);
    /// Camera placement jitter: position (m, per axis) and aim (degrees, pan and tilt).
    pub const CAMERA_SHIFT: f64 = 0.004;
    /// Camera aim jitter (degrees).
    pub const CAMERA_TURN_DEG: f64 = 2.0;
}

impl Appearance {
    /// A look drawn from the ranges in [`ranges`].
    pub fn randomised(rng: &mut impl Rng) -> Self {
        use ranges::*;
        let azimuth = rng.gen_range(0.0..std::f64::consts::TAU);
        let elevation = rng
            .gen_range(LIGHT_ELEVATION_DEG.0..LIGHT_ELEVATION_DEG.1)
            .to_radians();
        let (se, ce) = elevation.sin_cos();
        let tint: [f32; 3] = std::array::from_fn(|_| 1.0 + rng.gen_range(-TINT..TINT));
        let strength = rng.gen_range(LIGHT.0..LIGHT.1);
        let ambient = rng.gen_range(AMBIENT.0..AMBIENT.1);
        let mut grey = |value: (f32, f32)| {
            let v = rng.gen_range(value.0..value.1);
            let s = rng.gen_range(0.0..SATURATION);
            let h = rng.gen_range(0.0..6.0f32);
            hsv_to_rgb(h, s, v)
        };
        let table0 = grey(TABLE_VALUE);
        let cord = grey(CORD_VALUE);
        let jaw = grey(CLIP_VALUE);
        let darker = rng.gen_range(0.03..0.12f32);
        // Scaled, not shifted, so that the darker tile keeps the lighter one's saturation.
        let top = table0.iter().copied().fold(1e-3, f32::max);
        let table1 = table0.map(|c| c * (1.0 - darker / top));
        let lip = jaw.map(|c| (c * 1.4).min(1.0));
        let bg = rng.gen_range(0.08..0.25f32);
        Self {
            light_dir: [ce * azimuth.cos(), ce * azimuth.sin(), se],
            light: tint.map(|t| t * strength),
            ambient: tint.map(|t| t * ambient),
            table: [table0, table1],
            cord,
            jaw,
            lip,
            background: [bg, bg * 1.03, bg * 1.12].map(|c| (c.min(1.0) * 255.0) as u8),
            shadows: true,
            noise: rng.gen_range(NOISE.0..NOISE.1),
            noise_seed: rng.gen(),
        }
    }
}

/// RGB of hue `h` (0..6, sextants), saturation `s` and value `v`.
fn hsv_to_rgb(h: f32, s: f32, v: f32) -> [f32; 3] {
    let c = v * s;
    let x = c * (1.0 - ((h % 2.0) - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [r + m, g + m, b + m]
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn randomised_looks_stay_in_their_ranges_and_follow_the_seed() {
        let draw = |seed| Appearance::randomised(&mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
        assert_eq!(draw(4), draw(4));
        assert_ne!(draw(4), draw(5));
        for seed in 0..200 {
            let a = draw(seed);
            assert!(a.light_dir[2] >= 40f64.to_radians().sin() - 1e-9);
            for c in [a.table[0], a.table[1], a.cord, a.jaw] {
                let (max, min) = (
                    c.iter().copied().fold(0.0, f32::max),
                    c.iter().copied().fold(1.0, f32::min),
                );
                assert!(max <= 1.0 && min >= 0.0);
                assert!(
                    max == 0.0 || (max - min) / max <= ranges::SATURATION + 1e-6,
                    "{c:?}"
                );
            }
            assert!(a.cord.iter().copied().fold(0.0, f32::max) >= ranges::CORD_VALUE.0 - 1e-6);
        }
    }
}
