//! # tether-runtime
//!
//! The tether host: loads primitives and selectors from plugin libraries, runs episodes on a
//! hardware backend (the simulator by default), and evaluates selectors.

pub mod backend;
pub mod bench;
pub mod blackboard;
pub mod collect;
pub mod demonstrator;
pub mod eval;
pub mod perception;
pub mod record;
pub mod registry;
pub mod safety;
pub mod scheduler;
pub mod single_clip;
pub mod task;
