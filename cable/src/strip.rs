//! A picture of one episode a newcomer can open: the side and top cameras at every decision,
//! in order, each tile labelled with the clip, the primitive chosen and how it ended.

use font8x8::UnicodeFonts;
use tether_runtime::tap::TapFrame;

/// One decision of an episode, as the picture shows it.
pub struct Moment {
    /// What the cameras saw when it was taken.
    pub frame: TapFrame,
    /// The clip (0-based).
    pub clip: usize,
    /// The primitive chosen.
    pub primitive: String,
    /// How it ended (`succeeded`, `failed: ...`), if it ran.
    pub outcome: Option<String>,
}

const TILE: usize = 128;
const LABEL: usize = 22;
const GAP: usize = 4;

/// One colour per primitive role, so that a run of retries stands out.
fn colour(primitive: &str) -> [u8; 3] {
    match primitive {
        "pickup" => [70, 130, 220],
        "perturb" => [230, 150, 40],
        "go_next" => [60, 170, 90],
        p if p.starts_with("route") => [200, 60, 60],
        _ => [120, 120, 120],
    }
}

fn fill(img: &mut tether_sim::Image, x0: usize, y0: usize, w: usize, h: usize, rgb: [u8; 3]) {
    for y in y0..(y0 + h).min(img.height) {
        for x in x0..(x0 + w).min(img.width) {
            let i = 3 * (y * img.width + x);
            img.data[i..i + 3].copy_from_slice(&rgb);
        }
    }
}

/// Draws `text` in the 8x8 basic font at (x0, y0), clipped to `max_w` pixels.
fn text(img: &mut tether_sim::Image, x0: usize, y0: usize, max_w: usize, s: &str, rgb: [u8; 3]) {
    for (k, c) in s.chars().enumerate() {
        let x = x0 + 8 * k;
        if x + 8 > x0 + max_w {
            break;
        }
        let glyph = font8x8::BASIC_FONTS.get(c).unwrap_or([0; 8]);
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits & (1 << col) != 0 {
                    fill(img, x + col, y0 + row, 1, 1, rgb);
                }
            }
        }
    }
}

/// Copies `src` (RGB8, any size) into the tile at (x0, y0), scaled to `TILE` x `TILE` by
/// nearest neighbour.
fn blit(img: &mut tether_sim::Image, x0: usize, y0: usize, src: &tether_skill_api::Image) {
    let (w, h) = (src.width as usize, src.height as usize);
    if w == 0 || h == 0 {
        return;
    }
    for y in 0..TILE {
        for x in 0..TILE {
            let (sx, sy) = (x * w / TILE, y * h / TILE);
            let s = 3 * (sy * w + sx);
            let d = 3 * ((y0 + y) * img.width + x0 + x);
            if s + 3 <= src.data.len() && d + 3 <= img.data.len() {
                img.data[d..d + 3].copy_from_slice(&src.data[s..s + 3]);
            }
        }
    }
}

/// The picture: `per_row` decisions a row; each tile the label band, then the frames of
/// `show` (indices into each frame's images, e.g. side and top), stacked.
pub fn strip(moments: &[Moment], show: &[usize], per_row: usize) -> tether_sim::Image {
    let per_row = per_row.max(1);
    let rows = moments.len().div_ceil(per_row).max(1);
    let tile_h = LABEL + TILE * show.len();
    let width = per_row.min(moments.len().max(1)) * (TILE + GAP) + GAP;
    let height = rows * (tile_h + GAP) + GAP;
    let mut img = tether_sim::Image {
        width,
        height,
        data: vec![245; 3 * width * height],
    };
    for (i, m) in moments.iter().enumerate() {
        let x0 = GAP + (i % per_row) * (TILE + GAP);
        let y0 = GAP + (i / per_row) * (tile_h + GAP);
        fill(&mut img, x0, y0, TILE, LABEL, colour(&m.primitive));
        let head = format!("{} c{} {}", i + 1, m.clip + 1, m.primitive);
        text(&mut img, x0 + 2, y0 + 2, TILE - 4, &head, [255, 255, 255]);
        let ended = match m.outcome.as_deref() {
            Some(o) => format!("t{:.1} {}", m.frame.time, o.split(':').next().unwrap_or(o)),
            None => format!("t{:.1}", m.frame.time),
        };
        text(&mut img, x0 + 2, y0 + 12, TILE - 4, &ended, [255, 255, 255]);
        for (k, &cam) in show.iter().enumerate() {
            if let Some(im) = m.frame.images.get(cam) {
                blit(&mut img, x0, y0 + LABEL + k * TILE, im);
            }
        }
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;
    use tether_skill_api::{GripperCommand, Image, Pose};

    fn moment(primitive: &str, grey: u8) -> Moment {
        let image = Image {
            width: 64,
            height: 64,
            data: vec![grey; 64 * 64 * 3],
            camera: "side".into(),
            frame_id: 1,
            time: 0.0,
        };
        Moment {
            frame: TapFrame {
                time: 1.0,
                grid_index: None,
                tcp: Pose::from_xyz_yaw(0.0, 0.0, 0.1, 0.0),
                holding: false,
                gripper: GripperCommand::Open,
                images: vec![image],
            },
            clip: 0,
            primitive: primitive.into(),
            outcome: Some("succeeded".into()),
        }
    }

    #[test]
    fn tiles_carry_each_decisions_frame_and_a_coloured_label() {
        let m = [
            moment("pickup", 10),
            moment("route", 200),
            moment("go_next", 90),
        ];
        let img = strip(&m, &[0], 2);
        assert_eq!(img.width, 2 * (TILE + GAP) + GAP);
        assert_eq!(img.height, 2 * (LABEL + TILE + GAP) + GAP);
        let px =
            |x: usize, y: usize| &img.data[3 * (y * img.width + x)..3 * (y * img.width + x) + 3];
        // The second tile's frame is the route frame's grey, its label band route's colour
        // (away from the text).
        assert_eq!(px(GAP + TILE + GAP + 60, GAP + LABEL + 60), [200, 200, 200]);
        assert_eq!(
            px(GAP + TILE + GAP + TILE - 2, GAP + LABEL - 2),
            colour("route")
        );
        // The label has text in it: some white pixels.
        let white =
            (GAP..GAP + LABEL).any(|y| (GAP..GAP + TILE).any(|x| px(x, y) == [255, 255, 255]));
        assert!(white);
    }
}
