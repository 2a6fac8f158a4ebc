//! Plugin calls under a deadline. Every call into a plugin runs on a worker thread; the
//! plugin's hardware requests come back over a channel and are served by the thread that owns
//! the host context, so the host stays in control while the plugin runs. When a call's own
//! time (wall time not spent serving its requests) passes its budget, the host stops the arm
//! at once and gives the worker up: the stuck thread is left behind (Rust cannot kill a
//! thread), never joined, and a new episode gets a new worker.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{bounded, select, unbounded, Receiver, Sender};
use tether_skill_api::host::HostHardware;

use crate::context::HostContext;
use tether_skill_api::{
    CameraCalibration, ClipEstimate, Features, GripperCommand, Image, Level, Pose, SkillError,
    Tensor, Twist4,
};

/// A hardware request from the plugin thread, run on the host's thread.
type Request = Box<dyn FnOnce(&mut dyn HostHardware) + Send>;

/// A plugin call, run on the worker thread.
type Job = Box<dyn FnOnce(&mut Proxy) + Send>;

/// A plugin object shared with the worker thread (locked only while a call runs).
pub type Shared<T> = Arc<Mutex<T>>;

/// Locks a shared plugin object; a poisoned lock (a panic outside the ABI guard) still
/// yields the object.
pub fn lock<T>(shared: &Shared<T>) -> MutexGuard<'_, T> {
    shared.lock().unwrap_or_else(|e| e.into_inner())
}

/// Why a watched call did not return a value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CallError {
    /// The call ran past its budget; the arm was stopped.
    #[error("did not return within {0:?} of its own time (the host stopped the arm)")]
    Timeout(Duration),
    /// The worker thread is gone (an earlier call timed out, or it died).
    #[error("the plugin thread is gone: {0}")]
    Gone(String),
}

/// The thread plugin calls run on, for one episode.
pub struct Worker {
    jobs: Option<Sender<Job>>,
    requests: Receiver<Request>,
    thread: Option<JoinHandle<()>>,
    abandoned: bool,
    cancel: Arc<AtomicBool>,
}

impl Worker {
    /// Starts a worker thread.
    pub fn start() -> std::io::Result<Self> {
        let (jobs, job_rx) = unbounded::<Job>();
        let (req_tx, requests) = unbounded::<Request>();
        let cancel = Arc::new(AtomicBool::new(false));
        let flag = cancel.clone();
        let thread = std::thread::Builder::new()
            .name("plugin".into())
            .spawn(move || {
                let mut proxy = Proxy {
                    requests: req_tx,
                    cancel: flag,
                };
                while let Ok(job) = job_rx.recv() {
                    job(&mut proxy);
                }
            })?;
        Ok(Self {
            jobs: Some(jobs),
            requests,
            thread: Some(thread),
            abandoned: false,
            cancel,
        })
    }

    /// Whether a call has timed out and the worker was given up.
    pub fn abandoned(&self) -> bool {
        self.abandoned
    }

    /// Runs `job` on the worker with `ctx` lent to it through the request channel; returns
    /// its value, or, when its own time passes `budget`, stops the arm at once (on this
    /// thread) and gives the worker up.
    pub fn call<R: Send + 'static>(
        &mut self,
        ctx: &mut HostContext,
        budget: Duration,
        job: impl FnOnce(&mut dyn HostHardware) -> R + Send + 'static,
    ) -> Result<R, CallError> {
        let jobs = match (&self.jobs, self.abandoned) {
            (Some(j), false) => j,
            _ => return Err(CallError::Gone("an earlier call timed out".into())),
        };
        let (done_tx, done_rx) = bounded::<R>(1);
        let sent = jobs.send(Box::new(move |proxy: &mut Proxy| {
            let r = job(proxy);
            let _ = done_tx.send(r);
        }));
        if sent.is_err() {
            return Err(CallError::Gone("the plugin thread has exited".into()));
        }
        let mut left = budget;
        loop {
            let waiting = Instant::now();
            select! {
                recv(done_rx) -> r => {
                    return r.map_err(|_| CallError::Gone("the plugin thread died during the call".into()));
                }
                recv(self.requests) -> req => {
                    left = left.saturating_sub(waiting.elapsed());
                    if let Ok(req) = req {
                        req(ctx); // host time: not the plugin's
                    }
                }
                default(left) => {
                    ctx.stop_arm();
                    self.cancel.store(true, Ordering::SeqCst);
                    self.abandon();
                    return Err(CallError::Timeout(budget));
                }
            }
        }
    }

    fn abandon(&mut self) {
        self.abandoned = true;
        self.jobs = None;
        // Never joined: the thread may never return. It exits if it ever does, since its job
        // channel is closed and its requests find nobody serving them.
        self.thread = None;
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        self.jobs = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The hardware as the plugin thread sees it: each call is sent to the host's thread and
/// waits for its answer. Once the host has given the call up, commands fail and queries
/// answer neutral values (the plugin's results are ignored then).
struct Proxy {
    requests: Sender<Request>,
    cancel: Arc<AtomicBool>,
}

impl Proxy {
    fn ask<R: Send + 'static>(
        &self,
        f: impl FnOnce(&mut dyn HostHardware) -> R + Send + 'static,
    ) -> Option<R> {
        let (tx, rx) = bounded::<R>(1);
        self.requests
            .send(Box::new(move |hw: &mut dyn HostHardware| {
                let _ = tx.send(f(hw));
            }))
            .ok()?;
        rx.recv().ok()
    }

    fn gone() -> SkillError {
        SkillError::hardware("the host gave this call up (watchdog): command not executed")
    }
}

impl HostHardware for Proxy {
    fn tcp_pose(&self) -> Pose {
        self.ask(|hw| hw.tcp_pose())
            .unwrap_or(Pose::from_xyz_yaw(0.0, 0.0, 0.0, 0.0))
    }
    fn send_twist(&mut self, twist: Twist4) -> Result<(), SkillError> {
        self.ask(move |hw| hw.send_twist(twist))
            .unwrap_or_else(|| Err(Self::gone()))
    }
    fn move_to(&mut self, pose: Pose) -> Result<(), SkillError> {
        self.ask(move |hw| hw.move_to(pose))
            .unwrap_or_else(|| Err(Self::gone()))
    }
    fn start_move(&mut self, pose: Pose) -> Result<(), SkillError> {
        self.ask(move |hw| hw.start_move(pose))
            .unwrap_or_else(|| Err(Self::gone()))
    }
    fn move_done(&self) -> bool {
        self.ask(|hw| hw.move_done()).unwrap_or(true)
    }
    fn gripper(&mut self, command: GripperCommand) -> Result<(), SkillError> {
        self.ask(move |hw| hw.gripper(command))
            .unwrap_or_else(|| Err(Self::gone()))
    }
    fn holding(&self) -> bool {
        self.ask(|hw| hw.holding()).unwrap_or(false)
    }
    fn capture(&mut self, camera: &str) -> Result<Image, SkillError> {
        let camera = camera.to_string();
        self.ask(move |hw| hw.capture(&camera))
            .unwrap_or_else(|| Err(Self::gone()))
    }
    fn calibration(&self, camera: &str) -> Result<CameraCalibration, SkillError> {
        let camera = camera.to_string();
        self.ask(move |hw| hw.calibration(&camera))
            .unwrap_or_else(|| Err(Self::gone()))
    }
    fn current_clip(&self) -> usize {
        self.ask(|hw| hw.current_clip()).unwrap_or(0)
    }
    fn clip(&self, index: usize) -> Option<ClipEstimate> {
        self.ask(move |hw| hw.clip(index)).flatten()
    }
    fn clip_count(&self) -> usize {
        self.ask(|hw| hw.clip_count()).unwrap_or(0)
    }
    fn privileged_clip_pose(&self, index: usize) -> Result<ClipEstimate, SkillError> {
        self.ask(move |hw| hw.privileged_clip_pose(index))
            .unwrap_or_else(|| Err(Self::gone()))
    }
    fn random_unit(&mut self) -> f64 {
        self.ask(|hw| hw.random_unit()).unwrap_or(0.5)
    }
    fn random_normal(&mut self) -> f64 {
        self.ask(|hw| hw.random_normal()).unwrap_or(0.0)
    }
    fn features(&self, camera: &str, frame_id: Option<u64>) -> Option<Features> {
        let camera = camera.to_string();
        self.ask(move |hw| hw.features(&camera, frame_id)).flatten()
    }
    fn log(&self, level: Level, message: &str) {
        let message = message.to_string();
        let _ = self.ask(move |hw| hw.log(level, &message));
    }
    fn now(&self) -> f64 {
        self.ask(|hw| hw.now()).unwrap_or(f64::NAN)
    }
    fn control_period(&self) -> f64 {
        self.ask(|hw| hw.control_period()).unwrap_or(0.2)
    }
    fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::SeqCst)
    }
    fn infer_head(&mut self, model: &str, inputs: Vec<Tensor>) -> Result<Vec<Tensor>, SkillError> {
        let model = model.to_string();
        self.ask(move |hw| hw.infer_head(&model, inputs))
            .unwrap_or_else(|| Err(Self::gone()))
    }
    fn infer(&mut self, model: &str, inputs: Vec<Tensor>) -> Result<Vec<Tensor>, SkillError> {
        let model = model.to_string();
        self.ask(move |hw| hw.infer(&model, inputs))
            .unwrap_or_else(|| Err(Self::gone()))
    }
    fn model_manifest(&self, model: &str) -> Result<String, SkillError> {
        let model = model.to_string();
        self.ask(move |hw| hw.model_manifest(&model))
            .unwrap_or_else(|| Err(Self::gone()))
    }
}
