//! Finds a coloured marker on the cable in an RGB image: threshold the marker's hue in HSV
//! (OpenCV), keep the largest connected region, and report its centre and orientation.
//! Shared by the `pickup` and `perturb` primitives.

use opencv::core::{self, Mat, Point, Scalar, Vector};
use opencv::imgproc;
use opencv::prelude::*;
use tether_skill_api::{CameraCalibration, Image};

/// A detected marker region.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Detection {
    /// Centre of the region (pixels).
    pub centre: [f64; 2],
    /// Orientation of the region's long axis in the image (rad, from +u toward +v).
    pub angle: f64,
    /// Area (pixels).
    pub area: f64,
}

/// Why no marker was found.
#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    /// The image is not a complete RGB8 image.
    #[error("image is {width}x{height} with {bytes} bytes; expected RGB8")]
    BadImage {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
        /// Bytes given.
        bytes: usize,
    },
    /// No pixel of the marker colour, or only specks.
    #[error("no region of colour {0:?} larger than {1} pixels")]
    NotFound([u8; 3], f64),
    /// OpenCV failed.
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}

/// OpenCV's HSV (H in 0..180, S and V in 0..256) of an RGB colour.
pub fn rgb_to_hsv(rgb: [u8; 3]) -> [f64; 3] {
    let [r, g, b] = rgb.map(|c| c as f64 / 255.0);
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let d = max - min;
    let h = if d == 0.0 {
        0.0
    } else if max == r {
        60.0 * (((g - b) / d).rem_euclid(6.0))
    } else if max == g {
        60.0 * ((b - r) / d + 2.0)
    } else {
        60.0 * ((r - g) / d + 4.0)
    };
    let s = if max == 0.0 { 0.0 } else { d / max };
    [h / 2.0, s * 255.0, max * 255.0]
}

/// Finds the largest region of `colour` in `image` (hue within +-10 of the colour's, saturation
/// and value not too low). Regions under `min_area` pixels are ignored.
pub fn find_marker(
    image: &Image,
    colour: [u8; 3],
    min_area: f64,
) -> Result<Detection, DetectError> {
    let (w, h) = (image.width as i32, image.height as i32);
    if image.data.len() != 3 * (w as usize) * (h as usize) || w == 0 || h == 0 {
        return Err(DetectError::BadImage {
            width: image.width,
            height: image.height,
            bytes: image.data.len(),
        });
    }
    let flat = Mat::from_slice(image.data.as_slice())?;
    let rgb = flat.reshape(3, h)?;
    let mut hsv = Mat::default();
    imgproc::cvt_color_def(&rgb, &mut hsv, imgproc::COLOR_RGB2HSV)?;
    let [hue, sat, _] = rgb_to_hsv(colour);
    let [_, _, val] = rgb_to_hsv(colour);
    let (s_min, v_min) = ((sat * 0.5).max(60.0), (val * 0.5).max(50.0));
    let mut mask = Mat::default();
    let lo = hue - 10.0;
    let hi = hue + 10.0;
    core::in_range(
        &hsv,
        &Scalar::new(lo.max(0.0), s_min, v_min, 0.0),
        &Scalar::new(hi.min(180.0), 256.0, 256.0, 0.0),
        &mut mask,
    )?;
    // Red wraps around hue 0 / 180.
    if lo < 0.0 || hi > 180.0 {
        let (wlo, whi) = if lo < 0.0 {
            (lo + 180.0, 180.0)
        } else {
            (0.0, hi - 180.0)
        };
        let mut more = Mat::default();
        core::in_range(
            &hsv,
            &Scalar::new(wlo, s_min, v_min, 0.0),
            &Scalar::new(whi, 256.0, 256.0, 0.0),
            &mut more,
        )?;
        let mut both = Mat::default();
        core::bitwise_or_def(&mask, &more, &mut both)?;
        mask = both;
    }
    let mut contours: Vector<Vector<Point>> = Vector::new();
    imgproc::find_contours_def(
        &mask,
        &mut contours,
        imgproc::RETR_EXTERNAL,
        imgproc::CHAIN_APPROX_NONE,
    )?;
    let mut best: Option<(f64, Vector<Point>)> = None;
    for c in contours.iter() {
        // Thin regions have tiny polygon areas: count the pixels the contour encloses instead.
        let area = imgproc::contour_area_def(&c)?.max(c.len() as f64 * 0.5);
        if area >= min_area && best.as_ref().is_none_or(|b| area > b.0) {
            best = Some((area, c));
        }
    }
    let (area, contour) = best.ok_or(DetectError::NotFound(colour, min_area))?;
    let m = imgproc::moments_def(&contour)?;
    let centre = if m.m00.abs() > 1e-9 {
        [m.m10 / m.m00, m.m01 / m.m00]
    } else {
        // A degenerate (line-like) contour: the mean of its points.
        let n = contour.len().max(1) as f64;
        let (sx, sy) = contour
            .iter()
            .fold((0.0, 0.0), |a, p| (a.0 + p.x as f64, a.1 + p.y as f64));
        [sx / n, sy / n]
    };
    let angle = 0.5 * (2.0 * m.mu11).atan2(m.mu20 - m.mu02);
    // Pixel centres are at +0.5.
    Ok(Detection {
        centre: [centre[0] + 0.5, centre[1] + 0.5],
        angle,
        area,
    })
}

/// Where a detection lies on the table: the ray through its centre meets the plane at `z`
/// (the cable's centre height), and the long axis gives a direction on the table (rad).
pub fn to_table(det: &Detection, calib: &CameraCalibration, z: f64) -> Option<([f64; 3], f64)> {
    let p = calib.pixel_to_plane(det.centre[0], det.centre[1], z)?;
    let (du, dv) = (det.angle.cos() * 5.0, det.angle.sin() * 5.0);
    let q = calib.pixel_to_plane(det.centre[0] + du, det.centre[1] + dv, z)?;
    Some((p, (q[1] - p[1]).atan2(q[0] - p[0])))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A grey image with a red bar from (20, 30) to (60, 34).
    fn image_with_bar(colour: [u8; 3]) -> Image {
        let (w, h) = (80u32, 64u32);
        let mut data = vec![150u8; (3 * w * h) as usize];
        for y in 30..34 {
            for x in 20..60 {
                let i = 3 * (y * w + x) as usize;
                data[i..i + 3].copy_from_slice(&colour);
            }
        }
        Image {
            width: w,
            height: h,
            data,
            camera: "top".into(),
            frame_id: 1,
            time: 0.0,
        }
    }

    #[test]
    fn finds_the_centre_and_axis_of_a_bar() {
        for colour in [[220, 40, 40], [40, 180, 60], [40, 80, 220], [230, 200, 30]] {
            let d = find_marker(&image_with_bar(colour), colour, 5.0).expect("found");
            assert!(
                (d.centre[0] - 40.0).abs() < 1.0 && (d.centre[1] - 32.0).abs() < 1.0,
                "{colour:?}: {d:?}"
            );
            assert!(d.angle.abs() < 0.05, "horizontal bar: {d:?}");
        }
    }

    #[test]
    fn a_marker_beside_a_clip_is_grasped_along_its_axis_away_from_it() {
        let clip = [[0.0, 0.02]];
        // 2 cm from the clip, axis along x: with no clearance, or one met, the centre.
        let at = [0.0, 0.0, 0.003];
        assert_eq!(clear_of_clips(at, 0.0, &clip, 0.0, 0.02), at);
        assert_eq!(clear_of_clips(at, 0.0, &clip, 0.015, 0.02), at);
        // Nearer than 3 cm: the end of the slide (either end is as far; the grid's first).
        let g = clear_of_clips(at, 0.0, &clip, 0.03, 0.02);
        assert!(
            (g[0].abs() - 0.02).abs() < 1e-9 && g[1] == 0.0 && g[2] == 0.003,
            "{g:?}"
        );
        // A clip ahead on the axis: away from it, not past it.
        let g = clear_of_clips(at, 0.0, &[[0.01, 0.0]], 0.03, 0.02);
        assert!((g[0] + 0.02).abs() < 1e-9, "{g:?}");
        // Two clips: the point farthest from the nearer of them.
        let g = clear_of_clips(at, 0.0, &[[0.025, 0.0], [-0.025, 0.0]], 0.03, 0.02);
        assert!(g[0].abs() < 1e-9, "{g:?}");
        // No clips: nothing to clear.
        assert_eq!(clear_of_clips(at, 0.0, &[], 0.03, 0.02), at);
    }

    #[test]
    fn another_colour_is_not_found() {
        let e = find_marker(&image_with_bar([40, 180, 60]), [40, 80, 220], 5.0)
            .expect_err("blue is absent");
        assert!(matches!(e, DetectError::NotFound(..)), "{e}");
        let bad = Image {
            width: 10,
            height: 10,
            data: vec![0u8; 5],
            camera: "top".into(),
            frame_id: 0,
            time: 0.0,
        };
        assert!(matches!(
            find_marker(&bad, [1, 2, 3], 1.0),
            Err(DetectError::BadImage { .. })
        ));
    }
}

/// Where and how to grasp the cable at a marker seen by the top camera.
#[derive(Clone, Debug, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct GraspParams {
    /// Where the arm waits while the top camera looks (out of its view), base frame (m).
    pub park: [f64; 3],
    /// Height of the cable's centre line for the ray cast (m): the table, not a depth map.
    pub cable_height: f64,
    /// TCP height when closing the fingers (m).
    pub grasp_height: f64,
    /// Height above the marker before descending (m).
    pub approach_height: f64,
    /// Smallest marker region accepted (pixels).
    pub min_area: f64,
    /// Camera to look with.
    pub camera: String,
    /// Least horizontal distance (m) from every clip estimate at which the fingers close; 0:
    /// none. A marker seen nearer a clip than this is grasped at the point of its axis, within
    /// `slide` of its centre, farthest from the clips: the fingers closing over a clip's jaws
    /// miss the cord, and on a cord that does not move every retry misses the same way.
    pub clearance: f64,
    /// How far along the marker's axis the grasp may move for `clearance` (m; the markers
    /// are 6 cm long).
    pub slide: f64,
}

impl Default for GraspParams {
    fn default() -> Self {
        Self {
            park: [0.0, -0.45, 0.35],
            cable_height: 0.003175,
            grasp_height: 0.0015,
            approach_height: 0.06,
            min_area: 3.0,
            camera: "top".into(),
            clearance: 0.0,
            slide: 0.02,
        }
    }
}

impl GraspParams {
    /// Refuses a `clearance` or `slide` no marker grasp can mean, naming the key.
    pub fn check(&self) -> Result<(), tether_skill_api::SkillError> {
        use tether_skill_api::SkillError;
        if !(0.0..=0.1).contains(&self.clearance) {
            return Err(SkillError::config(format!(
                "grasp.clearance {} m must be in 0-0.1 m (0: none)",
                self.clearance
            ))
            .at_key("grasp.clearance"));
        }
        if !(0.0..=0.03).contains(&self.slide) {
            return Err(SkillError::config(format!(
                "grasp.slide {} m must be in 0-0.03 m (half a 6 cm marker)",
                self.slide
            ))
            .at_key("grasp.slide"));
        }
        Ok(())
    }
}

/// The grasp point for a marker seen at `at` (base frame) with its axis along `along` (rad):
/// `at` itself when it lies at least `clearance` from every clip in `clips` (x, y), else the
/// point of the axis within `slide` of `at` farthest from the nearest clip (the nearest to
/// `at` among equals).
pub fn clear_of_clips(
    at: [f64; 3],
    along: f64,
    clips: &[[f64; 2]],
    clearance: f64,
    slide: f64,
) -> [f64; 3] {
    let nearest = |x: f64, y: f64| {
        clips
            .iter()
            .map(|c| (c[0] - x).hypot(c[1] - y))
            .fold(f64::INFINITY, f64::min)
    };
    if clearance <= 0.0 || nearest(at[0], at[1]) >= clearance {
        return at;
    }
    const STEPS: i32 = 20;
    let (dx, dy) = (along.cos(), along.sin());
    let mut best = (nearest(at[0], at[1]), 0.0f64);
    for i in -STEPS..=STEPS {
        let t = slide * i as f64 / STEPS as f64;
        let d = nearest(at[0] + t * dx, at[1] + t * dy);
        if d > best.0 + 1e-9 || ((d - best.0).abs() <= 1e-9 && t.abs() < best.1.abs()) {
            best = (d, t);
        }
    }
    [at[0] + best.1 * dx, at[1] + best.1 * dy, at[2]]
}

/// How a grasp attempt ended.
#[derive(Clone, Debug, PartialEq)]
pub enum GraspOutcome {
    /// The fingers hold the cable at this point (base frame), fingers along `yaw`.
    Holding([f64; 3], f64),
    /// The marker was not seen.
    NotSeen(String),
    /// Seen and reached, but the fingers closed on nothing.
    Missed([f64; 3]),
}

/// Parks the arm, finds the current clip's marker with the top camera, and grasps the cable
/// there. Uses images only.
pub fn grasp_at_marker(
    hw: &mut tether_skill_api::Hardware<'_>,
    p: &GraspParams,
) -> Result<GraspOutcome, tether_skill_api::SkillError> {
    use tether_skill_api::{GripperCommand, Pose, SkillError};
    let clip = hw.current_clip();
    let colour = hw
        .clip(clip)
        .ok_or_else(|| SkillError::unavailable(format!("no clip {clip}")))?
        .marker;
    hw.gripper(GripperCommand::Open)?;
    hw.move_to(Pose::from_xyz_yaw(p.park[0], p.park[1], p.park[2], 0.0))?;
    let image = hw.capture(&p.camera)?;
    let calib = hw.calibration(&p.camera)?;
    let det = match find_marker(&image, colour, p.min_area) {
        Ok(d) => d,
        Err(DetectError::NotFound(..)) => {
            return Ok(GraspOutcome::NotSeen(format!(
                "marker {colour:?} not visible"
            )))
        }
        Err(e) => return Err(SkillError::other(e.to_string())),
    };
    let Some((at, along)) = to_table(&det, &calib, p.cable_height) else {
        return Ok(GraspOutcome::NotSeen(
            "marker ray does not meet the table".into(),
        ));
    };
    let clips: Vec<[f64; 2]> = (0..)
        .map_while(|i| hw.clip(i))
        .map(|c| [c.position[0], c.position[1]])
        .collect();
    let at = clear_of_clips(at, along, &clips, p.clearance, p.slide);
    // Fingers straddle the cable: pads along it. Keep the yaw within +-90 degrees.
    let yaw = (along + std::f64::consts::FRAC_PI_2).rem_euclid(std::f64::consts::PI)
        - std::f64::consts::FRAC_PI_2;
    hw.move_to(Pose::from_xyz_yaw(at[0], at[1], p.approach_height, yaw))?;
    hw.move_to(Pose::from_xyz_yaw(at[0], at[1], p.grasp_height, yaw))?;
    hw.gripper(GripperCommand::Close)?;
    if hw.holding() {
        Ok(GraspOutcome::Holding(at, yaw))
    } else {
        hw.gripper(GripperCommand::Open)?;
        hw.move_to(Pose::from_xyz_yaw(at[0], at[1], p.approach_height, yaw))?;
        Ok(GraspOutcome::Missed(at))
    }
}
