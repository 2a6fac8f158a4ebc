//! A fake SERL robot server on the loopback interface, for tests: it integrates the pose
//! targets it receives as a stiff impedance controller would, answers `/getstate`, records
//! every call, and can be told to fail, stall or answer garbage.

use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// How the fake answers from now on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    /// As a SERL server does.
    None,
    /// Every call: HTTP 500.
    Error500,
    /// Every call: no answer for 2 s.
    Stall,
    /// Getters: a body that is not JSON.
    Garbage,
}

/// One call the fake received.
#[derive(Clone, Debug, PartialEq)]
pub struct Call {
    /// Seconds since the fake started.
    pub t: f64,
    /// The route (`/pose`).
    pub route: String,
    /// For `/pose`, the target.
    pub pose: Option<[f64; 7]>,
}

struct Arm {
    position: Vector3<f64>,
    rotation: UnitQuaternion<f64>,
    target: (Vector3<f64>, UnitQuaternion<f64>),
    velocity: Vector3<f64>,
    gripper: f64,
    gripper_goal: f64,
    last: Instant,
}

/// Fastest the fake TCP follows its target (m/s): stiffer than any commanded speed.
const FOLLOW_SPEED: f64 = 1.0;
/// Finger travel per second (of the 0-1 opening).
const FINGER_RATE: f64 = 4.0;

impl Arm {
    fn advance(&mut self) {
        let now = Instant::now();
        let dt = now.duration_since(self.last).as_secs_f64();
        self.last = now;
        if dt <= 0.0 {
            return;
        }
        let d = self.target.0 - self.position;
        let step = (FOLLOW_SPEED * dt).min(d.norm());
        let before = self.position;
        if d.norm() > 0.0 {
            self.position += d.normalize() * step;
        }
        self.velocity = (self.position - before) / dt;
        self.rotation = self
            .rotation
            .try_slerp(&self.target.1, (dt / 0.05).min(1.0), 1e-9)
            .unwrap_or(self.target.1);
        let g = self.gripper_goal - self.gripper;
        self.gripper += g.clamp(-FINGER_RATE * dt, FINGER_RATE * dt);
    }

    fn pose(&self) -> [f64; 7] {
        let c = self.rotation.coords;
        [
            self.position.x,
            self.position.y,
            self.position.z,
            c[0],
            c[1],
            c[2],
            c[3],
        ]
    }
}

struct Shared {
    arm: Arm,
    fault: Fault,
    calls: Vec<Call>,
    started: Instant,
    /// Where closed fingers stop (0-1): 0 empty, above 0 on a cord.
    closed_at: f64,
}

/// A running fake server; stops when dropped.
pub struct FakeSerl {
    url: String,
    shared: Arc<Mutex<Shared>>,
    server: Arc<tiny_http::Server>,
    thread: Option<JoinHandle<()>>,
}

fn lock(m: &Mutex<Shared>) -> MutexGuard<'_, Shared> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl FakeSerl {
    /// Starts a fake on a free loopback port with the TCP at `pose` (`[x, y, z, qx, qy, qz,
    /// qw]`, base frame), fingers open.
    pub fn start(pose: [f64; 7]) -> std::io::Result<Self> {
        let server =
            Arc::new(tiny_http::Server::http("127.0.0.1:0").map_err(std::io::Error::other)?);
        let port = server
            .server_addr()
            .to_ip()
            .map(|a| a.port())
            .ok_or_else(|| std::io::Error::other("the fake has no IP address"))?;
        let rotation =
            UnitQuaternion::from_quaternion(Quaternion::new(pose[6], pose[3], pose[4], pose[5]));
        let position = Vector3::new(pose[0], pose[1], pose[2]);
        let shared = Arc::new(Mutex::new(Shared {
            arm: Arm {
                position,
                rotation,
                target: (position, rotation),
                velocity: Vector3::zeros(),
                gripper: 1.0,
                gripper_goal: 1.0,
                last: Instant::now(),
            },
            fault: Fault::None,
            calls: Vec::new(),
            started: Instant::now(),
            closed_at: 0.0,
        }));
        let (s, srv) = (shared.clone(), server.clone());
        let thread = std::thread::spawn(move || {
            for req in srv.incoming_requests() {
                let s = s.clone();
                // One thread per call, so that a stalled answer does not hold up the next.
                std::thread::spawn(move || answer(&s, req));
            }
        });
        Ok(Self {
            url: format!("http://127.0.0.1:{port}"),
            shared,
            server,
            thread: Some(thread),
        })
    }

    /// The fake's address (`http://127.0.0.1:PORT`).
    pub fn url(&self) -> &str {
        &self.url
    }

    /// How the fake answers from now on.
    pub fn set_fault(&self, fault: Fault) {
        lock(&self.shared).fault = fault;
    }

    /// Where the fingers stop when closed (0 empty; e.g. 0.08 on a 6.35 mm cord).
    pub fn set_closed_at(&self, opening: f64) {
        lock(&self.shared).closed_at = opening;
    }

    /// Seconds since the fake started (the clock of [`Call::t`]).
    pub fn elapsed(&self) -> f64 {
        lock(&self.shared).started.elapsed().as_secs_f64()
    }

    /// Every call received so far.
    pub fn calls(&self) -> Vec<Call> {
        lock(&self.shared).calls.clone()
    }

    /// The TCP pose now (base frame).
    pub fn pose(&self) -> [f64; 7] {
        let mut s = lock(&self.shared);
        s.arm.advance();
        s.arm.pose()
    }
}

impl Drop for FakeSerl {
    fn drop(&mut self) {
        self.server.unblock();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn respond(req: tiny_http::Request, status: u16, body: String) {
    let _ = req.respond(tiny_http::Response::from_string(body).with_status_code(status));
}

fn answer(shared: &Mutex<Shared>, mut req: tiny_http::Request) {
    let route = req.url().to_string();
    let mut body = String::new();
    let _ = req.as_reader().read_to_string(&mut body);
    let fault = {
        let mut s = lock(shared);
        s.arm.advance();
        let pose = (route == "/pose")
            .then(|| serde_json::from_str::<serde_json::Value>(&body).ok())
            .flatten()
            .and_then(|v| serde_json::from_value::<[f64; 7]>(v["arr"].clone()).ok());
        let t = s.started.elapsed().as_secs_f64();
        s.calls.push(Call {
            t,
            route: route.clone(),
            pose,
        });
        s.fault
    };
    match fault {
        Fault::Error500 => return respond(req, 500, "Internal Server Error".into()),
        Fault::Stall => {
            std::thread::sleep(Duration::from_secs(2));
        }
        _ => {}
    }
    let mut s = lock(shared);
    let text = match route.as_str() {
        "/getstate" if fault == Fault::Garbage => "<html>not json".to_string(),
        "/getstate" => {
            let v = s.arm.velocity;
            serde_json::json!({
                "pose": s.arm.pose(),
                "vel": [v.x, v.y, v.z, 0.0, 0.0, 0.0],
                "force": vec![0.0; 3],
                "torque": vec![0.0; 3],
                "q": vec![0.0; 7],
                "dq": vec![0.0; 7],
                "jacobian": vec![vec![0.0; 7]; 6],
                "gripper_pos": s.arm.gripper,
            })
            .to_string()
        }
        "/pose" => {
            let Some(p) = s.calls.last().and_then(|c| c.pose) else {
                drop(s);
                return respond(req, 400, "bad pose".into());
            };
            let q = Quaternion::new(p[6], p[3], p[4], p[5]);
            s.arm.target = (
                Vector3::new(p[0], p[1], p[2]),
                UnitQuaternion::from_quaternion(q),
            );
            "Moved".into()
        }
        "/clearerr" => "Clear".into(),
        "/close_gripper" => {
            s.arm.gripper_goal = s.closed_at;
            "Closed".into()
        }
        "/open_gripper" => {
            s.arm.gripper_goal = 1.0;
            "Opened".into()
        }
        _ => {
            drop(s);
            return respond(req, 404, format!("no route {route}"));
        }
    };
    drop(s);
    respond(req, 200, text);
}

/// Test cameras: writes a `size` MJPG video of `frames` flat frames of colour `bgr` to `path`
/// (OpenCV's own writer, so that the backend reads it back through `VideoCapture`).
pub fn write_video(
    path: &std::path::Path,
    frames: usize,
    size: [u32; 2],
    bgr: [u8; 3],
) -> opencv::Result<()> {
    use opencv::core::{Mat, Scalar, Size, CV_8UC3};
    use opencv::prelude::*;
    use opencv::videoio::VideoWriter;
    let (w, h) = (size[0] as i32, size[1] as i32);
    let name = path.to_string_lossy();
    let mut out = VideoWriter::new(
        &name,
        VideoWriter::fourcc('M', 'J', 'P', 'G')?,
        5.0,
        Size::new(w, h),
        true,
    )?;
    if !out.is_opened()? {
        return Err(opencv::Error::new(0, format!("cannot write {name}")));
    }
    let [b, g, r] = bgr.map(f64::from);
    let m = Mat::new_rows_cols_with_default(h, w, CV_8UC3, Scalar::new(b, g, r, 0.0))?;
    for _ in 0..frames {
        out.write(&m)?;
    }
    out.release()
}

/// Test calibrations: writes an OpenCV FileStorage YAML calibration of a `size` pinhole camera
/// with focal length `f` (pixels), centred, and the extrinsic `key` (`camera_to_base` or
/// `camera_to_tcp`) as the row-major 4x4 `transform`.
pub fn write_calibration(
    path: &std::path::Path,
    size: [u32; 2],
    f: f64,
    key: &str,
    transform: [f64; 16],
) -> std::io::Result<()> {
    let list = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:?}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let (cx, cy) = (
        f64::from(size[0]) / 2.0 - 0.5,
        f64::from(size[1]) / 2.0 - 0.5,
    );
    std::fs::write(
        path,
        format!(
            "%YAML:1.0\n---\nimage_width: {}\nimage_height: {}\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ {} ]\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ 0., 0., 0., 0., 0. ]\n{key}: !!opencv-matrix\n   rows: 4\n   cols: 4\n   dt: d\n   data: [ {} ]\n",
            size[0],
            size[1],
            list(&[f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0]),
            list(&transform),
        ),
    )
}
