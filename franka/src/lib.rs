//! The real-arm backend: a Franka Panda behind the SERL robot server
//! (rail-berkeley/serl, `serl_robot_infra/robot_servers/franka_server.py`), an impedance
//! controller that takes pose targets over HTTP. The host's safety layer has already mapped and
//! checked every command; this backend turns twists and moves into a stream of pose targets,
//! reads the arm's state back, and stops the arm on any fault it sees.

pub mod backend;
pub mod camera;
pub mod client;
pub mod config;
pub mod fake;
pub mod frame;

pub use backend::FrankaBackend;
pub use client::{ClientError, RobotState, SerlClient};
pub use config::FrankaConfig;

use tether_runtime::backend::Backend;
use tether_runtime::task::Task;
use tether_runtime::validate::{self, Key, Problem};

/// The backend's name in task files and on the command line.
pub const NAME: &str = "franka";

/// The settings of `task`'s `[backend.franka]` table (defaults where it has none), or the
/// problems with it, at their key paths.
pub fn settings(task: &Task) -> Result<FrankaConfig, Vec<Problem>> {
    let at_table = |mut p: Problem| {
        p.path.insert(0, Key::Name("backend".into()));
        p
    };
    let mut cfg: FrankaConfig = validate::table(&task.file.backend.settings, NAME)
        .map_err(|p| vec![at_table(p)])?
        .unwrap_or_default();
    cfg.base_dir = task
        .path
        .parent()
        .map(|p| p.to_path_buf())
        .unwrap_or_default();
    cfg.check().map_err(|message| {
        vec![Problem {
            path: vec![Key::Name("backend".into()), Key::Name(NAME.into())],
            message,
        }]
    })?;
    Ok(cfg)
}

/// Opens the arm for `task`: its settings, then a connection to its server.
pub fn open(task: &Task) -> Result<Box<dyn Backend>, String> {
    let cfg = settings(task).map_err(|ps| {
        ps.iter()
            .map(|p| format!("{}: {}", p.key(), p.message))
            .collect::<Vec<_>>()
            .join("; ")
    })?;
    Ok(Box::new(
        FrankaBackend::connect(cfg).map_err(|e| e.to_string())?,
    ))
}
