//! The cell's cameras through OpenCV: `VideoCapture` on a device index, a file or a stream URL,
//! with the calibration from an OpenCV FileStorage file (YAML or XML), resized to the size the
//! models see.
//!
//! The calibration file holds what OpenCV's calibration tools write (`camera_matrix`,
//! `image_width`, `image_height`) plus the extrinsic as a 4x4 matrix: `camera_to_base` (the
//! robot's base frame) for a camera fixed in the cell, or `camera_to_tcp` for one on the wrist (a hand-eye calibration,
//! e.g. `cv::calibrateHandEye`), composed with the TCP pose at every capture.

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
            mount,
        })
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
        Ok(Self {
            name: name.into(),
            source,
            capture,
            calibration,
            size,
            frames: 0,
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
        })
    }
}
