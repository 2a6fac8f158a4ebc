//! `tether run --backend franka` against a fake SERL robot server on the loopback interface.

use std::time::{Duration, Instant};

use crate::common::{root, tether, tether_with_input, text};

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

/// The default task on the `franka` backend at the fake's `url`, every camera a video file of
/// `d`; with `short` budgets (the arm runs in wall time).
fn franka_task(d: &std::path::Path, url: &str, short: bool) -> std::path::PathBuf {
    use tether_franka::fake::{write_calibration, write_video};
    // Four cameras read the one file, a frame per tick each: enough for every tick.
    let frames = if short { 400 } else { 5000 };
    write_video(&d.join("cam.avi"), frames, [128, 128], [40, 110, 60]).expect("video");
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
    let default =
        std::fs::read_to_string(root().join("configs/tasks/three_clips_a.toml")).expect("task");
    let mut task = default.replace("models = \"../../models/route\"", "");
    if short {
        task = task
            .replace("primitives_per_episode = 30", "primitives_per_episode = 4")
            .replace("ticks_per_primitive = 100", "ticks_per_primitive = 15");
        assert!(
            task.contains("ticks_per_primitive = 15"),
            "the default task's budgets moved"
        );
    }
    task.push_str(&format!(
        "\n[backend]\nname = \"franka\"\n\n[backend.franka]\nurl = \"{url}\"\n"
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
    path
}

/// A fake SERL server with the TCP at (x, 0, z) in the default task frame.
fn fake_at(x: f64, z: f64) -> tether_franka::fake::FakeSerl {
    let pose = tether_skill_api::Pose::from_xyz_yaw(x, 0.0, z, 0.0);
    tether_franka::fake::FakeSerl::start(tether_franka::frame::TaskFrame::default().to_base(&pose))
        .expect("fake")
}

/// Starts `tether run TASK --models models/route ARGS` with no stdin (no operator), its
/// output piped.
fn spawn_run(task: &std::path::Path, args: &[&std::ffi::OsStr]) -> std::process::Child {
    use std::process::{Command, Stdio};
    Command::new(env!("CARGO_BIN_EXE_tether"))
        .arg("run")
        .arg(task)
        .arg("--models")
        .arg(root().join("models/route"))
        .args(args)
        .env_remove("TETHER_PLUGIN_PATH")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("tether runs")
}

/// Waits for `child` to end, at most `secs` seconds; its output.
fn wait_exit(mut child: std::process::Child, secs: u64, what: &str) -> std::process::Output {
    let t0 = Instant::now();
    while child.try_wait().expect("wait").is_none() {
        assert!(
            t0.elapsed() < Duration::from_secs(secs),
            "{what}: still running after {secs} s"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    child.wait_with_output().expect("output")
}

/// Waits until `fake` has had `n` pose targets from `child`; panics with the run's own output
/// if it ended first.
fn wait_for_targets(
    fake: &tether_franka::fake::FakeSerl,
    n: usize,
    child: &mut std::process::Child,
) {
    // Generous: a debug build starting beside the suite's other runs on two cores takes tens
    // of seconds to load its models and reach the first target.
    let t0 = Instant::now();
    while fake.calls().iter().filter(|c| c.pose.is_some()).count() < n {
        if let Some(status) = child.try_wait().expect("wait") {
            use std::io::Read;
            let (mut o, mut e) = (String::new(), String::new());
            if let Some(mut s) = child.stdout.take() {
                let _ = s.read_to_string(&mut o);
            }
            if let Some(mut s) = child.stderr.take() {
                let _ = s.read_to_string(&mut e);
            }
            panic!("the run ended ({status}) before the arm had {n} targets: {o}\n{e}");
        }
        assert!(
            t0.elapsed() < Duration::from_secs(240),
            "the arm was never commanded in 240 s"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The default task on the Franka backend against a fake server and cameras fed from a video
/// file: the episode runs to its end, is recorded, and every pose target the server received is
/// inside the task's workspace box and no faster than its speed limit. With no truth to judge
/// by, the operator's verdict on each clip (typed at the end) is the episode's, recorded.
/// Its budgets are cut (4 primitives, 15 ticks each: the arm runs in wall time); the ignored
/// test below runs the task's own.
#[test]
fn the_default_task_runs_against_a_fake_server_and_file_cameras_inside_its_limits() {
    default_task_on_the_fake(true, Duration::from_secs(120));
}

/// The same with the default task's own budgets (30 primitives of up to 100 ticks at 5 Hz,
/// minutes of wall time): `cargo test -p tether-cli --test e2e -- --ignored full_budgets`.
#[test]
#[ignore = "minutes of wall time"]
fn the_default_task_with_its_full_budgets_runs_against_a_fake_server_inside_its_limits() {
    default_task_on_the_fake(false, Duration::from_secs(900));
}

fn default_task_on_the_fake(short: bool, limit: Duration) {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let frame = tether_franka::frame::TaskFrame::default();
    let fake = fake_at(0.0, 0.15);
    let path = franka_task(d, fake.url(), short);
    let models = root().join("models/route");
    let rec = d.join("rec");
    let t0 = Instant::now();
    let out = tether_with_input(
        &[
            "run",
            path.to_str().expect("utf-8"),
            "--models",
            models.to_str().expect("utf-8"),
            "--record",
            rec.to_str().expect("utf-8"),
            "--json",
        ],
        // A first answer with the wrong count is asked again.
        "y n\ny n y\n",
    );
    let (o, e) = text(&out);
    assert!(
        e.contains("is each of the 3 clip(s) routed") && e.contains("2 answer(s) for 3 clip(s)"),
        "{e}"
    );
    let result: serde_json::Value =
        serde_json::from_str(o.trim()).unwrap_or_else(|err| panic!("{err}: {o}\n{e}"));
    assert_eq!(
        result["routed"],
        serde_json::json!([true, false, true]),
        "{o}"
    );
    assert_eq!(result["judged_by"], "operator", "{o}");
    assert_eq!(result["success"], false, "{o}");
    assert!(t0.elapsed() < limit, "ran {:?}", t0.elapsed());
    eprintln!("{} s: {}", t0.elapsed().as_secs_f64(), o.trim());
    assert!(
        o.contains("franka") || e.contains("franka") || o.contains("state_machine"),
        "{o}\n{e}"
    );
    let records: Vec<_> = std::fs::read_dir(&rec)
        .unwrap_or_else(|err| panic!("{err}:\n{o}\n{e}"))
        .flatten()
        .collect();
    assert!(!records.is_empty(), "no episode record:\n{o}\n{e}");
    let record = std::fs::read_to_string(records[0].path()).expect("record");
    assert!(
        record.contains(r#"{"event":"judged","routed":[true,false,true],"by":"operator"}"#),
        "{record}"
    );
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

/// Ctrl-C during a run on the Franka backend: the arm holds within one control period (the
/// fake gets no target that moves it after that), the episode ends and is recorded.
#[test]
fn ctrl_c_stops_the_arm_within_one_control_period_and_keeps_the_record() {
    use std::process::Command;

    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let fake = fake_at(0.0, 0.15);
    let path = franka_task(d, fake.url(), false);
    let rec = d.join("rec");
    // No operator at the end: the episode is left unjudged.
    let mut child = spawn_run(&path, &["--record".as_ref(), rec.as_os_str()]);
    wait_for_targets(&fake, 5, &mut child);
    assert!(
        child.try_wait().expect("wait").is_none(),
        "the run ended before Ctrl-C"
    );
    let at = fake.elapsed();
    let ok = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill");
    assert!(ok.success());
    let out = wait_exit(child, 30, "after Ctrl-C");
    let (o, e) = text(&out);
    assert!(e.contains("stopping the arm"), "{o}\n{e}");
    // After one control period (0.2 s) every target the fake got holds one place.
    let late: Vec<[f64; 3]> = fake
        .calls()
        .iter()
        .filter(|c| c.t > at + 0.2)
        .filter_map(|c| c.pose.map(|p| [p[0], p[1], p[2]]))
        .collect();
    for p in &late {
        let d = ((p[0] - late[0][0]).powi(2)
            + (p[1] - late[0][1]).powi(2)
            + (p[2] - late[0][2]).powi(2))
        .sqrt();
        assert!(d < 1e-3, "a target {d} m away after the stop: {late:?}");
    }
    let whole: Vec<_> = std::fs::read_dir(&rec)
        .unwrap_or_else(|err| panic!("{err}:\n{o}\n{e}"))
        .flatten()
        .map(|f| f.file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        whole
            .iter()
            .any(|n| n.ends_with(".jsonl") && !n.contains("partial")),
        "{whole:?}"
    );
    let record = std::fs::read_to_string(
        rec.join(
            whole
                .iter()
                .find(|n| n.ends_with(".jsonl"))
                .expect("record"),
        ),
    )
    .expect("read record");
    assert!(record.contains("operator"), "{record}");
}

/// `tether check` on a task for the arm opens the backend without moving it: the server
/// answers, the TCP is inside the box, every camera gives a frame; an arm outside the box is
/// refused with what to do.
#[test]
fn check_reads_the_arm_and_its_cameras_without_moving_it() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let fake = fake_at(0.1, 0.15);
    let path = franka_task(d, fake.url(), true);
    let out = tether(&["check", path.to_str().expect("utf-8")]);
    let (o, e) = text(&out);
    assert!(out.status.success(), "{o}\n{e}");
    assert!(
        o.contains("backend franka: TCP at (0.100, 0.000, 0.150) m")
            && o.contains("inside the workspace box"),
        "{o}"
    );
    for cam in ["wrist45", "wrist225", "top", "side"] {
        assert!(o.contains(&format!("camera {cam}: 128x128 frame")), "{o}");
    }
    assert!(
        fake.calls().iter().all(|c| c.pose.is_none()),
        "check commanded the arm"
    );
    let high = fake_at(0.1, 0.60);
    let out = tether(&[
        "check",
        path.to_str().expect("utf-8"),
        "--backend-url",
        high.url(),
    ]);
    let (o, e) = text(&out);
    assert!(!out.status.success(), "{o}");
    assert!(
        o.contains("OUTSIDE")
            && e.contains("outside the task's workspace box")
            && e.contains("move the arm"),
        "{o}\n{e}"
    );
}

/// `tether eval` on the arm: before each trial the operator confirms the cell is laid out,
/// after it they judge each clip; ending the evaluation before a trial keeps the tables and
/// records of the trials that ran.
#[test]
fn eval_on_the_arm_asks_the_operator_to_lay_out_and_judge_each_trial() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let fake = fake_at(0.0, 0.15);
    let path = franka_task(d, fake.url(), true);
    let out_dir = d.join("eval");
    let out = tether_with_input(
        &[
            "eval",
            path.to_str().expect("utf-8"),
            "--models",
            root().join("models/route").to_str().expect("utf-8"),
            "--trials",
            "3",
            "--seed",
            "7",
            "--out",
            out_dir.to_str().expect("utf-8"),
        ],
        // Trial 1: ready, then its verdict; trial 2: the operator ends the evaluation.
        "\ny n y\ns\n",
    );
    let (o, e) = text(&out);
    assert!(out.status.success(), "{o}\n{e}");
    assert!(
        e.contains("next trial: franka with state_machine (seed 7)"),
        "{e}"
    );
    assert!(
        e.contains("stopped the evaluation after 1 of 3 trial(s)"),
        "{e}"
    );
    let trials = std::fs::read_to_string(out_dir.join("trials.csv")).expect("trials.csv");
    let rows: Vec<&str> = trials.lines().skip(1).collect();
    assert_eq!(rows.len(), 1, "{trials}");
    assert!(
        rows[0].contains(",7,false,") && rows[0].contains("1 0 1"),
        "{trials}"
    );
}

/// A fault in the middle of `tether run` (the server answers 500, stalls past the timeout or
/// answers garbage; a camera stops delivering) stops the arm, ends the episode as
/// `hardware_fault` with what failed, and keeps its record.
#[test]
fn a_fault_mid_episode_stops_the_arm_names_the_cause_and_keeps_the_record() {
    use tether_franka::fake::{write_video, Fault};

    for (cause, fault) in [
        ("500", Some(Fault::Error500)),
        ("no answer", Some(Fault::Stall)),
        ("malformed", Some(Fault::Garbage)),
        ("camera", None),
    ] {
        let dir = tempfile::tempdir().expect("temp dir");
        let d = dir.path();
        let fake = fake_at(0.0, 0.15);
        let path = franka_task(d, fake.url(), false);
        if cause == "camera" {
            // A few frames, then the camera has nothing more to give.
            write_video(&d.join("cam.avi"), 12, [128, 128], [40, 110, 60]).expect("video");
        }
        let rec = d.join("rec");
        let mut child = spawn_run(
            &path,
            &["--json".as_ref(), "--record".as_ref(), rec.as_os_str()],
        );
        if let Some(fault) = fault {
            wait_for_targets(&fake, 5, &mut child);
            fake.set_fault(fault);
        }
        let out = wait_exit(child, 60, cause);
        let (o, e) = text(&out);
        let result: serde_json::Value =
            serde_json::from_str(o.trim()).unwrap_or_else(|err| panic!("{cause}: {err}: {o}\n{e}"));
        assert_eq!(
            result["failure_class"], "hardware_fault",
            "{cause}: {o}\n{e}"
        );
        let detail = result["failure_detail"].as_str().unwrap_or_default();
        let named = match fault {
            Some(_) => detail.contains(cause) && detail.contains(fake.url()),
            None => {
                detail.contains("camera")
                    && ["wrist45", "wrist225", "top", "side"]
                        .iter()
                        .any(|c| detail.contains(c))
            }
        };
        assert!(
            named && detail.contains("stopped the arm"),
            "{cause}: {detail}"
        );
        let records: Vec<_> = std::fs::read_dir(&rec)
            .expect("records")
            .flatten()
            .map(|f| f.file_name().to_string_lossy().into_owned())
            .collect();
        assert!(
            records
                .iter()
                .any(|n| n.ends_with(".jsonl") && !n.contains("partial")),
            "{cause}: {records:?}"
        );
    }
}

/// A plugin that hangs in its tick on the arm: the watchdog ends the call, the scheduler
/// stops the arm (the last target the fake gets holds where the arm is), the run ends.
#[test]
fn the_watchdog_halts_the_arm_when_a_plugin_hangs() {
    use crate::common::{plugin_dir, test_plugins};
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let fake = fake_at(0.0, 0.15);
    let path = franka_task(d, fake.url(), true);
    let plugins = plugin_dir(&[(
        "libpanicky_skill.so",
        &test_plugins().join("libpanicky_skill.so"),
    )]);
    let t0 = Instant::now();
    let out = tether(&[
        "run",
        path.to_str().expect("utf-8"),
        "--selector",
        "run_stuck",
        "--json",
        "--plugin-dir",
        plugins.path().to_str().expect("utf-8"),
    ]);
    let (o, e) = text(&out);
    assert!(t0.elapsed() < Duration::from_secs(60), "{:?}", t0.elapsed());
    assert_eq!(out.status.code(), Some(3), "{o}\n{e}");
    let r: serde_json::Value =
        serde_json::from_str(o.trim()).unwrap_or_else(|err| panic!("{err}: {o}\n{e}"));
    assert_eq!(r["failure_class"], "plugin_timeout", "{r}");
    assert_eq!(r["failed_plugin"], "stuck", "{r}");
    let poses: Vec<[f64; 7]> = fake.calls().iter().filter_map(|c| c.pose).collect();
    let last = poses.last().expect("the arm was commanded");
    let at = fake.pose();
    let d =
        ((last[0] - at[0]).powi(2) + (last[1] - at[1]).powi(2) + (last[2] - at[2]).powi(2)).sqrt();
    assert!(
        d < 1e-3,
        "the last target is {d} m from where the arm is: {last:?} vs {at:?}"
    );
    // It moved at 0.1 m/s for one tick before it hung, and no further.
    let start = poses[0];
    let went = ((at[0] - start[0]).powi(2) + (at[1] - start[1]).powi(2)).sqrt();
    assert!(went < 0.1 * 0.2 + 0.1 * 0.1 + 5e-3, "the arm went {went} m");
}
