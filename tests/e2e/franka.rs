//! `tether run --backend franka` against a fake SERL robot server on the loopback interface.

use std::time::{Duration, Instant};

use crate::common::{root, tether, text};

#[test]
fn a_robot_server_that_is_not_there_is_named_and_nothing_runs() {
    // A port that nobody listens on: one a fake held and gave back.
    let url = {
        let f = tether_franka::fake::FakeSerl::start([0.5, 0.0, 0.15, 1.0, 0.0, 0.0, 0.0])
            .expect("fake");
        f.url().to_string()
    };
    let task = root().join("configs/tasks/three_clips_a.toml");
    let t0 = Instant::now();
    let out = tether(&[
        "run",
        task.to_str().expect("utf-8 path"),
        "--backend",
        "franka",
        "--backend-url",
        &url,
    ]);
    let (_, err) = text(&out);
    assert!(!out.status.success());
    assert!(
        err.contains("franka backend could not start")
            && err.contains(&url)
            && err.contains("/getstate"),
        "{err}"
    );
    assert!(
        t0.elapsed() < Duration::from_secs(20),
        "gave up after {:?}",
        t0.elapsed()
    );
}

#[test]
fn a_bad_backend_table_is_refused_at_its_line() {
    let dir = tempfile::tempdir().expect("temp dir");
    let text_in = std::fs::read_to_string(root().join("configs/tasks/three_clips_a.toml"))
        .expect("default task");
    let path = dir.path().join("t.toml");
    std::fs::write(
        &path,
        format!("{text_in}\n[backend.franka]\nurl = \"http://robot:5000\"\nperiod = 0.5\n"),
    )
    .expect("write");
    let out = tether(&["check", path.to_str().expect("utf-8 path")]);
    let (o, e) = text(&out);
    assert!(!out.status.success(), "{o}");
    assert!(e.contains("backend.franka") && e.contains("5 Hz"), "{e}");
    std::fs::write(
        &path,
        format!("{text_in}\n[backend.franka]\nurl = \"http://robot:5000\"\nperoid = 0.1\n"),
    )
    .expect("write");
    let out = tether(&["check", path.to_str().expect("utf-8 path")]);
    let (_, e) = text(&out);
    assert!(!out.status.success());
    assert!(e.contains("t.toml:") && e.contains("peroid"), "{e}");
}

/// The default task on the Franka backend against a fake server and cameras fed from a video
/// file: the episode runs to its end, is recorded, and every pose target the server received is
/// inside the task's workspace box and no faster than its speed limit.
#[test]
fn the_default_task_runs_against_a_fake_server_and_file_cameras_inside_its_limits() {
    use tether_franka::fake::{write_calibration, write_video, FakeSerl};
    use tether_franka::frame::TaskFrame;
    use tether_skill_api::Pose;

    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    write_video(&d.join("cam.avi"), 400, [128, 128], [40, 110, 60]).expect("video");
    let down = [
        1.0, 0.0, 0.0, 0.5, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.9, 0.0, 0.0, 0.0, 1.0,
    ];
    let wrist = [
        1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.05, 0.0, 0.0, 0.0, 1.0,
    ];
    write_calibration(
        &d.join("fixed.yml"),
        [128, 128],
        120.0,
        "camera_to_base",
        down,
    )
    .expect("cal");
    write_calibration(
        &d.join("wrist.yml"),
        [128, 128],
        80.0,
        "camera_to_tcp",
        wrist,
    )
    .expect("cal");
    let frame = TaskFrame::default();
    let fake =
        FakeSerl::start(frame.to_base(&Pose::from_xyz_yaw(0.0, 0.0, 0.15, 0.0))).expect("fake");
    let default =
        std::fs::read_to_string(root().join("configs/tasks/three_clips_a.toml")).expect("task");
    // Short budgets: the arm runs in wall time.
    let mut task = default
        .replace("models = \"../../models/route\"", "")
        .replace("primitives_per_episode = 30", "primitives_per_episode = 4")
        .replace("ticks_per_primitive = 100", "ticks_per_primitive = 15");
    assert!(
        task.contains("ticks_per_primitive = 15"),
        "the default task's budgets moved"
    );
    task.push_str(&format!(
        "\n[backend]\nname = \"franka\"\n\n[backend.franka]\nurl = \"{}\"\n",
        fake.url()
    ));
    for (cam, cal) in [
        ("wrist45", "wrist.yml"),
        ("wrist225", "wrist.yml"),
        ("top", "fixed.yml"),
        ("side", "fixed.yml"),
    ] {
        task.push_str(&format!(
            "\n[backend.franka.cameras.{cam}]\nsource = \"cam.avi\"\ncalibration = \"{cal}\"\n"
        ));
    }
    let path = d.join("franka.toml");
    std::fs::write(&path, task).expect("task");
    let models = root().join("models/route");
    let rec = d.join("rec");
    let t0 = Instant::now();
    let out = tether(&[
        "run",
        path.to_str().expect("utf-8"),
        "--models",
        models.to_str().expect("utf-8"),
        "--record",
        rec.to_str().expect("utf-8"),
    ]);
    let (o, e) = text(&out);
    assert!(
        t0.elapsed() < Duration::from_secs(120),
        "ran {:?}",
        t0.elapsed()
    );
    assert!(
        o.contains("franka") || e.contains("franka") || o.contains("state_machine"),
        "{o}\n{e}"
    );
    let records: Vec<_> = std::fs::read_dir(&rec)
        .unwrap_or_else(|err| panic!("{err}:\n{o}\n{e}"))
        .flatten()
        .collect();
    assert!(!records.is_empty(), "no episode record:\n{o}\n{e}");
    let poses: Vec<[f64; 7]> = fake.calls().iter().filter_map(|c| c.pose).collect();
    assert!(!poses.is_empty(), "the arm was never commanded:\n{o}\n{e}");
    // The task's workspace box (task frame) and speed limit, checked on what the server got.
    let (lo, hi) = ([-0.6, -0.45, 0.0], [0.6, 0.4, 0.45]);
    let mut prev: Option<(f64, [f64; 3])> = None;
    for c in fake.calls().iter().filter(|c| c.pose.is_some()) {
        let p = frame
            .from_base(&c.pose.expect("pose"))
            .expect("finite")
            .position;
        for i in 0..3 {
            assert!(
                p[i] >= lo[i] - 1e-6 && p[i] <= hi[i] + 1e-6,
                "target {p:?} outside the box"
            );
        }
        if let Some((t, q)) = prev {
            let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
            // 0.25 m/s over the wall time between targets, with the stream's one-period lead.
            assert!(
                d <= 0.25 * (c.t - t) + 0.25 * 0.1 + 1e-3,
                "{d} m in {} s",
                c.t - t
            );
        }
        prev = Some((c.t, p));
    }
}
