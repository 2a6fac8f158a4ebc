//! The cell's cameras through OpenCV: `VideoCapture` on a device index, a file or a stream URL,
//! with the calibration from an OpenCV FileStorage file (YAML or XML), resized to the size the
//! models see.
//!
//! The calibration file holds what OpenCV's calibration tools write (`camera_matrix`,
//! `image_width`, `image_height`) plus the extrinsic as a 4x4 matrix: `camera_to_base` (the
//! robot's base frame) for a camera fixed in the cell, or `camera_to_tcp` for one on the wrist (a hand-eye calibration,
//! e.g. `cv::calibrateHandEye`), composed with the TCP pose at every capture. Lens distortion
//! (`distortion_coefficients`, OpenCV's 4-, 5- or 8-coefficient model) is undone before
//! resizing, so the images the models and the marker detector see are pinhole images with the
//! file's `camera_matrix`.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion};
use opencv::core::{self, FileStorage, Mat, Size};
use opencv::prelude::*;
use opencv::{imgproc, videoio};
use serde::Deserialize;
use tether_skill_api::{CameraCalibration, Image, Pose};

use crate::frame::{down, TaskFrame};

/// Where a camera's frames come from.
#[derive(Clone, Debug, PartialEq, Deserialize, schemars::JsonSchema)]
#[serde(untagged)]
pub enum Source {
    /// A device index (`0` for `/dev/video0`).
    Device(i32),
    /// A video file or a stream URL.
    Path(String),
}

/// One camera of the `[backend.franka.cameras]` table.
#[derive(Clone, Debug, PartialEq, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CameraEntry {
    /// Where its frames come from.
    pub source: Source,
    /// Its OpenCV calibration file, relative to the task file.
    pub calibration: PathBuf,
    /// The size its images are resized to (pixels; default the calibration's).
    #[serde(default)]
    pub size: Option<[u32; 2]>,
}

/// Why a camera could not be opened or read; names the camera and its file or device.
#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    /// A calibration file that cannot be read as one.
    #[error("camera {camera}: calibration {path}: {reason}")]
    Calibration {
        /// The camera.
        camera: String,
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// A source that does not open or stopped delivering.
    #[error("camera {camera} ({source_name}): {reason}")]
    Source {
        /// The camera.
        camera: String,
        /// Its device, file or URL.
        source_name: String,
        /// What happened.
        reason: String,
    },
}

/// Where a camera is mounted.
#[derive(Clone, Copy, Debug)]
enum Mount {
    Fixed(Isometry3<f64>),
    Wrist(Isometry3<f64>),
}

/// A calibration as read from its file.
#[derive(Clone, Copy, Debug)]
pub struct Calibration {
    /// fx, fy, cx, cy at the calibrated size (pixels).
    pub intrinsics: [f64; 4],
    /// The calibrated size (pixels).
    pub size: [u32; 2],
    /// k1, k2, p1, p2, k3, k4, k5, k6 (OpenCV's order); `None` when every one is zero.
    pub distortion: Option<[f64; 8]>,
    mount: Mount,
}

fn ocv(e: opencv::Error) -> String {
    e.message
}

fn matrix(fs: &FileStorage, key: &str, rows: i32, cols: i32) -> Result<Option<Vec<f64>>, String> {
    let node = fs.get(key).map_err(ocv)?;
    if node.empty().map_err(ocv)? {
        return Ok(None);
    }
    let m = node.mat().map_err(ocv)?;
    if m.rows() != rows || m.cols() != cols {
        return Err(format!(
            "{key} is {}x{}, {rows}x{cols} expected",
            m.rows(),
            m.cols()
        ));
    }
    let mut v = Vec::with_capacity((rows * cols) as usize);
    for r in 0..rows {
        for c in 0..cols {
            let x = *m
                .at_2d::<f64>(r, c)
                .map_err(|e| format!("{key}: {} (write it as doubles, dt: d)", e.message))?;
            if !x.is_finite() {
                return Err(format!("{key}[{r}][{c}] is not finite"));
            }
            v.push(x);
        }
    }
    Ok(Some(v))
}

/// Reads `distortion_coefficients` (1xN or Nx1, N = 4, 5 or 8); all zero or absent is `None`.
fn distortion(fs: &FileStorage) -> Result<Option<[f64; 8]>, String> {
    const KEY: &str = "distortion_coefficients";
    let node = fs.get(KEY).map_err(ocv)?;
    if node.empty().map_err(ocv)? {
        return Ok(None);
    }
    let m = node.mat().map_err(ocv)?;
    let n = m.rows() * m.cols();
    if m.rows().min(m.cols()) != 1 || ![4, 5, 8].contains(&n) {
        return Err(format!(
            "{KEY} is {}x{}: 4, 5 or 8 coefficients expected (k1 k2 p1 p2 [k3 [k4 k5 k6]]); \
             the thin-prism and tilted models are not supported, calibrate without them",
            m.rows(),
            m.cols()
        ));
    }
    let mut d = [0.0; 8];
    for (i, slot) in d.iter_mut().enumerate().take(n as usize) {
        let (r, c) = if m.rows() == 1 {
            (0, i as i32)
        } else {
            (i as i32, 0)
        };
        let x = *m
            .at_2d::<f64>(r, c)
            .map_err(|e| format!("{KEY}: {} (write it as doubles, dt: d)", e.message))?;
        if !x.is_finite() {
            return Err(format!("{KEY}[{i}] is not finite"));
        }
        *slot = x;
    }
    Ok(d.iter().any(|x| *x != 0.0).then_some(d))
}

/// Where the ideal (pinhole) normalised point (x, y) appears through the lens: OpenCV's
/// distortion model (radial as a rational function, tangential), as `cv::projectPoints`
/// applies it. Written here rather than taken from OpenCV's calib3d module, whose bindings
/// would add minutes to every build of the workspace for this one formula.
fn distort(d: &[f64; 8], x: f64, y: f64) -> (f64, f64) {
    let [k1, k2, p1, p2, k3, k4, k5, k6] = *d;
    let r2 = x * x + y * y;
    let radial = (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)));
    (
        x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
        y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
    )
}

fn isometry(m: &[f64], key: &str) -> Result<Isometry3<f64>, String> {
    let r = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    if (r.transpose() * r - Matrix3::identity()).abs().max() > 1e-3
        || (m[12], m[13], m[14], m[15]) != (0.0, 0.0, 0.0, 1.0)
    {
        return Err(format!(
            "{key} is not a rigid transform (rotation and translation)"
        ));
    }
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Ok(Isometry3::from_parts(
        Translation3::new(m[3], m[7], m[11]),
        q,
    ))
}

impl Calibration {
    /// Reads the calibration of `camera` from the FileStorage file `path`.
    pub fn load(camera: &str, path: &Path) -> Result<Self, CameraError> {
        let fail = |reason: String| CameraError::Calibration {
            camera: camera.into(),
            path: path.display().to_string(),
            reason,
        };
        if !path.is_file() {
            return Err(fail("no such file".into()));
        }
        let name = path
            .to_str()
            .ok_or_else(|| fail("not a UTF-8 path".into()))?;
        let fs = FileStorage::new_def(name, core::FileStorage_READ).map_err(|e| fail(e.message))?;
        if !fs.is_opened().map_err(|e| fail(e.message))? {
            return Err(fail("OpenCV cannot read it as a FileStorage file".into()));
        }
        let k = matrix(&fs, "camera_matrix", 3, 3)
            .map_err(&fail)?
            .ok_or_else(|| fail("no camera_matrix".into()))?;
        let dim = |key: &str| -> Result<u32, CameraError> {
            let n = fs.get(key).map_err(|e| fail(e.message))?;
            if n.empty().map_err(|e| fail(e.message))? {
                return Err(fail(format!("no {key}")));
            }
            let v = n.to_i32().map_err(|e| fail(e.message))?;
            u32::try_from(v)
                .ok()
                .filter(|v| *v > 0)
                .ok_or_else(|| fail(format!("{key} = {v}")))
        };
        let size = [dim("image_width")?, dim("image_height")?];
        let intrinsics = [k[0], k[4], k[2], k[5]];
        if intrinsics.iter().any(|v| *v <= 0.0) {
            return Err(fail(format!(
                "camera_matrix has fx, fy, cx, cy = {intrinsics:?}"
            )));
        }
        let distortion = distortion(&fs).map_err(&fail)?;
        let mount = match (
            matrix(&fs, "camera_to_base", 4, 4).map_err(&fail)?,
            matrix(&fs, "camera_to_tcp", 4, 4).map_err(&fail)?,
        ) {
            (Some(m), None) => Mount::Fixed(isometry(&m, "camera_to_base").map_err(&fail)?),
            (None, Some(m)) => Mount::Wrist(isometry(&m, "camera_to_tcp").map_err(&fail)?),
            _ => {
                return Err(fail(
                    "needs exactly one of camera_to_base (a fixed camera) and camera_to_tcp \
                     (a wrist camera)"
                        .into(),
                ))
            }
        };
        Ok(Self {
            intrinsics,
            size,
            distortion,
            mount,
        })
    }

    /// The maps that undo the lens distortion at the calibrated size, for `imgproc::remap`:
    /// for each pixel of the pinhole image (same `camera_matrix`), where it lies in the
    /// camera's image. `None` without distortion.
    fn undistortion(&self) -> Result<Option<(Mat, Mat)>, String> {
        let Some(d) = self.distortion else {
            return Ok(None);
        };
        let [w, h] = self.size;
        let [fx, fy, cx, cy] = self.intrinsics;
        let blank = || {
            Mat::new_rows_cols_with_default(
                h as i32,
                w as i32,
                core::CV_32FC1,
                core::Scalar::all(0.0),
            )
            .map_err(ocv)
        };
        let (mut mx, mut my) = (blank()?, blank()?);
        for v in 0..h as i32 {
            for u in 0..w as i32 {
                let (x, y) = distort(&d, (f64::from(u) - cx) / fx, (f64::from(v) - cy) / fy);
                *mx.at_2d_mut::<f32>(v, u).map_err(ocv)? = (fx * x + cx) as f32;
                *my.at_2d_mut::<f32>(v, u).map_err(ocv)? = (fy * y + cy) as f32;
            }
        }
        Ok(Some((mx, my)))
    }

    /// The calibration at `size` (intrinsics scaled) in the task frame `frame`, with the TCP at
    /// `tcp` (task frame).
    pub fn at(&self, size: [u32; 2], tcp: &Pose, frame: &TaskFrame) -> CameraCalibration {
        let sx = f64::from(size[0]) / f64::from(self.size[0]);
        let sy = f64::from(size[1]) / f64::from(self.size[1]);
        let [fx, fy, cx, cy] = self.intrinsics;
        let iso = match self.mount {
            // Calibrated in the robot's base frame.
            Mount::Fixed(t) => frame.task_to_base().inverse() * t,
            // Calibrated against the Franka's TCP frame, fingers down.
            Mount::Wrist(t) => {
                tcp.to_isometry() * Isometry3::from_parts(Translation3::identity(), down()) * t
            }
        };
        CameraCalibration {
            // Pixel centres: (c + 0.5) scales, not c.
            intrinsics: [
                fx * sx,
                fy * sy,
                (cx + 0.5) * sx - 0.5,
                (cy + 0.5) * sy - 0.5,
            ],
            size,
            camera_to_base: Pose::from_isometry(&iso),
        }
    }
}

/// An open camera.
pub struct Camera {
    name: String,
    source: String,
    capture: videoio::VideoCapture,
    /// Its calibration.
    pub calibration: Calibration,
    /// The size it delivers.
    pub size: [u32; 2],
    frames: u64,
    /// Maps from the pinhole image to the camera's (x, y), when its lens distorts.
    undistort: Option<(Mat, Mat)>,
}

impl Camera {
    /// Opens camera `name` of `entry`, its calibration path relative to `base`.
    pub fn open(name: &str, entry: &CameraEntry, base: &Path) -> Result<Self, CameraError> {
        let calibration = Calibration::load(name, &base.join(&entry.calibration))?;
        let source = match &entry.source {
            Source::Device(i) => format!("device {i}"),
            Source::Path(p) => p.clone(),
        };
        let fail = |reason: String| CameraError::Source {
            camera: name.into(),
            source_name: source.clone(),
            reason,
        };
        let capture = match &entry.source {
            Source::Device(i) => videoio::VideoCapture::new(*i, videoio::CAP_ANY),
            Source::Path(p) => {
                // A relative file path is the task file's, as the calibration's.
                let full = if p.contains("://") {
                    p.clone()
                } else {
                    base.join(p).display().to_string()
                };
                videoio::VideoCapture::from_file(&full, videoio::CAP_ANY)
            }
        }
        .map_err(|e| fail(e.message))?;
        if !capture.is_opened().map_err(|e| fail(e.message))? {
            return Err(fail("OpenCV cannot open it".into()));
        }
        let size = entry.size.unwrap_or(calibration.size);
        if size.contains(&0) {
            return Err(fail(format!("size {size:?}")));
        }
        let undistort = calibration.undistortion().map_err(&fail)?;
        Ok(Self {
            name: name.into(),
            source,
            capture,
            calibration,
            size,
            frames: 0,
            undistort,
        })
    }

    /// The next frame, RGB8 at [`Self::size`]; an error, never a stale frame, when the source
    /// delivers none.
    pub fn capture(&mut self) -> Result<Image, CameraError> {
        let fail = |reason: String| CameraError::Source {
            camera: self.name.clone(),
            source_name: self.source.clone(),
            reason,
        };
        let mut bgr = Mat::default();
        let got = self.capture.read(&mut bgr).map_err(|e| fail(e.message))?;
        if !got || bgr.empty() {
            return Err(fail("stopped delivering frames".into()));
        }
        // The intrinsics hold at the calibrated size only.
        let [cw, ch] = self.calibration.size;
        if (bgr.cols(), bgr.rows()) != (cw as i32, ch as i32) {
            return Err(fail(format!(
                "delivers {}x{} frames, calibrated at {cw}x{ch}: set the camera to the \
                 calibrated size or calibrate it at this one",
                bgr.cols(),
                bgr.rows()
            )));
        }
        if let Some((mx, my)) = &self.undistort {
            let mut pinhole = Mat::default();
            imgproc::remap(
                &bgr,
                &mut pinhole,
                mx,
                my,
                imgproc::INTER_LINEAR,
                core::BORDER_CONSTANT,
                core::Scalar::all(0.0),
            )
            .map_err(|e| fail(e.message))?;
            bgr = pinhole;
        }
        let mut rgb = Mat::default();
        imgproc::cvt_color_def(&bgr, &mut rgb, imgproc::COLOR_BGR2RGB)
            .map_err(|e| fail(e.message))?;
        let [w, h] = self.size;
        let mut out = Mat::default();
        imgproc::resize(
            &rgb,
            &mut out,
            Size::new(w as i32, h as i32),
            0.0,
            0.0,
            imgproc::INTER_AREA,
        )
        .map_err(|e| fail(e.message))?;
        let data = out.data_bytes().map_err(|e| fail(e.message))?.to_vec();
        self.frames += 1;
        Ok(Image {
            width: w,
            height: h,
            data,
            camera: self.name.clone(),
            frame_id: self.frames,
            time: 0.0,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::distort;

    #[test]
    fn the_lens_model_moves_points_as_opencv_documents() {
        // Radial only: x (1 + k1 r^2).
        let d = [-0.25, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let (x, y) = distort(&d, 0.6, 0.0);
        assert!((x - 0.546).abs() < 1e-12 && y == 0.0, "{x} {y}");
        // Tangential only: x + 2 p1 x y, y + p1 (r^2 + 2 y^2).
        let d = [0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 0.0, 0.0];
        let (x, y) = distort(&d, 0.2, 0.1);
        assert!(
            (x - 0.2004).abs() < 1e-12 && (y - 0.1007).abs() < 1e-12,
            "{x} {y}"
        );
        // The rational model's denominator: k4 = k1 cancels the radial term.
        let d = [0.1, 0.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0];
        let (x, _) = distort(&d, 0.5, 0.5);
        assert!((x - 0.5).abs() < 1e-12, "{x}");
    }
}
