//! The real-arm backend: a Franka Panda behind the SERL robot server
//! (rail-berkeley/serl, `serl_robot_infra/robot_servers/franka_server.py`), an impedance
//! controller that takes pose targets over HTTP. The host's safety layer has already mapped and
//! checked every command; this backend turns twists and moves into a stream of pose targets,
//! reads the arm's state back, and stops the arm on any fault it sees.

pub mod backend;
pub mod client;
pub mod config;
pub mod fake;
pub mod frame;

pub use backend::FrankaBackend;
pub use client::{ClientError, RobotState, SerlClient};
pub use config::FrankaConfig;
