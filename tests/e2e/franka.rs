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
