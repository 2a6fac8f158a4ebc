//! The Franka backend's cameras: frames from a video file written here, calibrations from
//! OpenCV FileStorage files, resizing, and a camera that stops delivering; and the host's whole
//! backend conformance suite against a fake SERL server with these cameras.

use std::path::Path;

use opencv::core::{Mat, Scalar, Size, CV_8UC3};
use opencv::prelude::*;
use opencv::videoio::VideoWriter;
use tether_franka::camera::{CameraEntry, Source};
use tether_franka::fake::FakeSerl;
use tether_franka::frame::TaskFrame;
use tether_franka::{FrankaBackend, FrankaConfig};
use tether_runtime::backend::Backend;
use tether_skill_api::Pose;

/// Writes a 64x48 MJPG video of `frames` frames, each one flat colour (BGR).
fn video(path: &Path, frames: usize) {
    let fourcc = VideoWriter::fourcc('M', 'J', 'P', 'G').expect("fourcc");
    let mut w = VideoWriter::new(
        path.to_str().expect("utf-8"),
        fourcc,
        5.0,
        Size::new(64, 48),
        true,
    )
    .expect("writer");
    assert!(
        w.is_opened().expect("opened"),
        "OpenCV cannot write MJPG here"
    );
    for i in 0..frames {
        let m = Mat::new_rows_cols_with_default(
            48,
            64,
            CV_8UC3,
            Scalar::new(200.0, 100.0, 20.0 + i as f64, 0.0),
        )
        .expect("frame");
        w.write(&m).expect("write");
    }
    w.release().expect("release");
}

/// A calibration file as OpenCV's FileStorage writes one (YAML).
fn calibration(path: &Path, extrinsic: &str) {
    std::fs::write(
        path,
        format!(
            "%YAML:1.0\n---\nimage_width: 64\nimage_height: 48\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 60., 0., 31.5, 0., 60., 23.5, 0., 0., 1. ]\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ 0., 0., 0., 0., 0. ]\n{extrinsic}"
        ),
    )
    .expect("write calibration");
}

/// The top camera 0.8 m above the base's (0.5, 0, 0), looking down.
const TOP: &str = "camera_to_base: !!opencv-matrix\n   rows: 4\n   cols: 4\n   dt: d\n   data: [ 1., 0., 0., 0.5, 0., -1., 0., 0., 0., 0., -1., 0.8, 0., 0., 0., 1. ]\n";
/// A wrist camera 5 cm along the TCP's z.
const WRIST: &str = "camera_to_tcp: !!opencv-matrix\n   rows: 4\n   cols: 4\n   dt: d\n   data: [ 1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0.05, 0., 0., 0., 1. ]\n";

fn cell(dir: &Path, frames: usize) -> FrankaConfig {
    video(&dir.join("cam.avi"), frames);
    calibration(&dir.join("top.yml"), TOP);
    calibration(&dir.join("wrist.yml"), WRIST);
    let entry = |cal: &str, size| CameraEntry {
        source: Source::Path("cam.avi".into()),
        calibration: cal.into(),
        size,
    };
    FrankaConfig {
        cameras: [
            ("top".to_string(), entry("top.yml", None)),
            ("wrist45".to_string(), entry("wrist.yml", Some([32, 24]))),
        ]
        .into_iter()
        .collect(),
        base_dir: dir.to_path_buf(),
        ..FrankaConfig::default()
    }
}

fn connect(cfg: FrankaConfig) -> (FakeSerl, Result<FrankaBackend, String>) {
    let fake =
        FakeSerl::start(TaskFrame::default().to_base(&Pose::from_xyz_yaw(0.0, 0.0, 0.15, 0.0)))
            .expect("fake");
    let cfg = FrankaConfig {
        url: fake.url().to_string(),
        ..cfg
    };
    let b = FrankaBackend::connect(cfg).map_err(|e| e.to_string());
    (fake, b)
}

/// Backends with the video-file cameras of `cell`, each on its own fake server; the closure
/// owns the fakes and the directory, so they live as long as the check using it.
fn with_cameras() -> impl FnMut() -> Box<dyn Backend> {
    let dir = tempfile::tempdir().expect("temp dir");
    let cfg = cell(dir.path(), 10);
    let mut fakes = Vec::new();
    move || {
        let _dir = &dir;
        let (f, b) = connect(cfg.clone());
        fakes.push(f);
        Box::new(b.expect("connect"))
    }
}

tether_runtime::backend_conformance!(
    conformance,
    with_cameras(),
    tether_runtime::testing::point_task(1, "none")
);

#[test]
fn cameras_are_resized_with_their_intrinsics() {
    let dir = tempfile::tempdir().expect("temp dir");
    let cfg = cell(dir.path(), 10);
    let (_f, b) = connect(cfg);
    let mut b = b.expect("connect");
    let img = b.capture("top").expect("top");
    assert_eq!((img.width, img.height, img.frame_id), (64, 48, 1));
    // BGR (200, 100, 20) as RGB, within JPEG's loss.
    let px = &img.data[..3];
    assert!(
        (px[0] as i32 - 20).abs() < 12 && (px[2] as i32 - 200).abs() < 12,
        "{px:?}"
    );
    let w = b.calibration("wrist45").expect("wrist");
    assert_eq!(w.size, [32, 24]);
    assert!(
        (w.intrinsics[0] - 30.0).abs() < 1e-9 && (w.intrinsics[2] - 15.5).abs() < 1e-9,
        "{w:?}"
    );
    // The wrist camera follows the TCP, 5 cm along its (downward) z: below the TCP.
    let tcp = b.tcp_pose().position;
    let cam = w.camera_to_base.position;
    assert!(
        (cam[2] - (tcp[2] - 0.05)).abs() < 1e-6 && (cam[0] - tcp[0]).abs() < 1e-6,
        "{cam:?} {tcp:?}"
    );
    // The top camera, 0.8 m above the task frame's origin (the base's (0.5, 0, 0)).
    let top = b.calibration("top").expect("top").camera_to_base.position;
    assert!(
        top.iter()
            .zip([0.0, 0.0, 0.8])
            .all(|(a, b)| (a - b).abs() < 1e-9),
        "{top:?}"
    );
}

#[test]
fn a_camera_that_stops_delivering_is_an_error_and_stops_the_arm() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (_f, b) = connect(cell(dir.path(), 3));
    let mut b = b.expect("connect");
    for _ in 0..3 {
        b.capture("top").expect("frame");
    }
    let e = b.capture("top").expect_err("the video has ended");
    assert!(
        e.message.contains("camera top") && e.message.contains("stopped delivering"),
        "{e:?}"
    );
    assert!(b.fault().is_some());
    assert!(b.command_twist([0.01, 0.0, 0.0], 0.0).is_err());
}

#[test]
fn bad_calibrations_and_sources_are_named() {
    let dir = tempfile::tempdir().expect("temp dir");
    let base = cell(dir.path(), 3);
    let with = |f: &dyn Fn(&mut FrankaConfig)| {
        let mut c = base.clone();
        f(&mut c);
        connect(c).1.err().expect("refused")
    };
    std::fs::write(
        dir.path().join("bad.yml"),
        "%YAML:1.0\n---\nimage_width: 64\n",
    )
    .expect("write");
    let e = with(&|c| c.cameras.get_mut("top").expect("top").calibration = "bad.yml".into());
    assert!(
        e.contains("camera top") && e.contains("bad.yml") && e.contains("camera_matrix"),
        "{e}"
    );
    calibration(&dir.path().join("both.yml"), &format!("{TOP}{}", WRIST));
    let e = with(&|c| c.cameras.get_mut("top").expect("top").calibration = "both.yml".into());
    assert!(e.contains("exactly one of camera_to_base"), "{e}");
    let e = with(&|c| c.cameras.get_mut("top").expect("top").calibration = "missing.yml".into());
    assert!(
        e.contains("missing.yml") && e.contains("no such file"),
        "{e}"
    );
    let e =
        with(&|c| c.cameras.get_mut("top").expect("top").source = Source::Path("none.avi".into()));
    assert!(
        e.contains("camera top (none.avi)") && e.contains("cannot open"),
        "{e}"
    );
}

/// A cell with one camera, `top`, from `source` with `calibration` (files in `dir`).
fn top_only(dir: &Path, source: &str, calibration: &str) -> FrankaConfig {
    FrankaConfig {
        cameras: [(
            "top".to_string(),
            CameraEntry {
                source: Source::Path(source.into()),
                calibration: calibration.into(),
                size: None,
            },
        )]
        .into_iter()
        .collect(),
        base_dir: dir.to_path_buf(),
        ..FrankaConfig::default()
    }
}

/// A lens with barrel distortion (k1 = -0.25): a dot the lens shows at x_d = x (1 + k1 x^2)
/// is where the pinhole camera of the same `camera_matrix` would see it, x, once captured.
#[test]
fn lens_distortion_is_undone_before_the_models_see_the_image() {
    use opencv::core::{Point, CV_8UC3};
    use opencv::imgproc;

    let dir = tempfile::tempdir().expect("temp dir");
    let (w, h, f, cx, cy): (i32, i32, f64, f64, f64) = (160, 120, 100.0, 79.5, 59.5);
    let (x, k1): (f64, f64) = (0.6, -0.25);
    let seen = cx + f * x * (1.0 + k1 * x * x);
    let fourcc = VideoWriter::fourcc('M', 'J', 'P', 'G').expect("fourcc");
    let path = dir.path().join("lens.avi");
    let mut vw = VideoWriter::new(
        path.to_str().expect("utf-8"),
        fourcc,
        5.0,
        Size::new(w, h),
        true,
    )
    .expect("writer");
    for _ in 0..3 {
        let mut m =
            Mat::new_rows_cols_with_default(h, w, CV_8UC3, Scalar::all(0.0)).expect("frame");
        // Sub-pixel centre: 4 fractional bits.
        imgproc::circle(
            &mut m,
            Point::new((seen * 16.0).round() as i32, (cy * 16.0).round() as i32),
            3 * 16,
            Scalar::all(255.0),
            -1,
            imgproc::LINE_AA,
            4,
        )
        .expect("dot");
        vw.write(&m).expect("write");
    }
    vw.release().expect("release");
    let cal = |coefficients: &str| {
        format!(
            "%YAML:1.0\n---\nimage_width: {w}\nimage_height: {h}\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ {f:?}, 0., {cx:?}, 0., {f:?}, {cy:?}, 0., 0., 1. ]\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: {}\n   dt: d\n   data: [ {coefficients} ]\n{TOP}",
            coefficients.split(',').count()
        )
    };
    // Where the dot's brightness is centred along its row.
    let centre = |lens: &str| -> f64 {
        std::fs::write(dir.path().join("lens.yml"), cal(lens)).expect("calibration");
        let (_f, b) = connect(top_only(dir.path(), "lens.avi", "lens.yml"));
        let img = b.expect("connect").capture("top").expect("frame");
        let (mut sum, mut at) = (0.0, 0.0);
        for v in 50..70 {
            for u in 0..w as usize {
                let g = f64::from(img.data[(v * w as usize + u) * 3]);
                if g > 40.0 {
                    sum += g;
                    at += g * u as f64;
                }
            }
        }
        at / sum
    };
    let plain = centre("0., 0., 0., 0., 0.");
    assert!(
        (plain - seen).abs() < 0.5,
        "without distortion the dot stays at {plain}, drawn at {seen}"
    );
    let undone = centre(&format!("{k1:?}, 0., 0., 0., 0."));
    let pinhole = cx + f * x;
    assert!(
        (undone - pinhole).abs() < 0.7,
        "the dot is at {undone}, the pinhole camera sees it at {pinhole} (the lens at {seen})"
    );
    // Models OpenCV has that this backend does not undo are refused, by name.
    std::fs::write(dir.path().join("lens.yml"), cal(&["0."; 12].join(", "))).expect("calibration");
    let (_f, b) = connect(top_only(dir.path(), "lens.avi", "lens.yml"));
    let e = b.err().expect("refused");
    assert!(
        e.contains("distortion_coefficients is 1x12") && e.contains("thin-prism"),
        "{e}"
    );
}

#[test]
fn a_camera_that_delivers_another_size_than_calibrated_is_an_error() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut cfg = cell(dir.path(), 3);
    std::fs::write(
        dir.path().join("big.yml"),
        std::fs::read_to_string(dir.path().join("top.yml"))
            .expect("top.yml")
            .replace("image_width: 64", "image_width: 128")
            .replace("image_height: 48", "image_height: 96"),
    )
    .expect("write");
    cfg.cameras.get_mut("top").expect("top").calibration = "big.yml".into();
    let (_f, b) = connect(cfg);
    let e = b
        .expect("connect")
        .capture("top")
        .expect_err("64x48 is not 128x96");
    assert!(
        e.message
            .contains("delivers 64x48 frames, calibrated at 128x96"),
        "{e:?}"
    );
}
