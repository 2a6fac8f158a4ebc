//! # tether-runtime
//!
//! The tether host: loads primitives and selectors from plugin libraries, runs episodes on a
//! hardware backend (the simulator by default), and evaluates selectors.

pub mod backend;
pub mod backends;
pub mod bench;
pub mod blackboard;
pub mod collect;
pub mod conformance;
pub mod context;
pub mod demonstrator;
pub mod eval;
pub mod outcome;
pub mod perception;
pub mod record;
pub mod registry;
pub mod safety;
pub mod scheduler;
pub mod single_clip;
pub mod task;
pub mod validate;
pub mod verdict;
pub mod watchdog;
