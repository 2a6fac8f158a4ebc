//! # tether-cable
//!
//! The cable-routing work cell of the paper, on top of the generic host: its task-file tables
//! (clips, cord, cameras) and the simulator backend (`cell`, `sim_backend`), the simulated
//! teleoperator and `tether collect route`, the single-clip protocol of Table II, the route-tick
//! benchmark scenes, and the failure classifier that says what a failed routing episode means.
//! Nothing in `tether-runtime` depends on this crate.

pub mod attempts;
pub mod bench;
pub mod cell;
pub mod collect;
pub mod collect_selector;
pub mod demonstrator;
pub mod expert;
pub mod replay;
pub mod sim_backend;
pub mod single_clip;
pub mod stage;
pub mod strip;
pub mod verdict;
