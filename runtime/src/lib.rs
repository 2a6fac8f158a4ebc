//! # tether-runtime
//!
//! The tether host: loads primitives and selectors from plugin libraries, runs episodes on a
//! hardware backend, and evaluates selectors. Generic: what a work cell means (its task-file
//! tables, its simulator backend, demonstrators, protocols, failure classes) lives in cell
//! crates such as `tether-cable`, which plug in through `task::WorkCell` and `scheduler::Hooks`.

pub mod backend;
pub mod backends;
pub mod blackboard;
pub mod conformance;
pub mod context;
pub mod estop;
pub mod eval;
pub mod outcome;
pub mod perception;
pub mod record;
pub mod registry;
pub mod safety;
pub mod scheduler;
pub mod tap;
pub mod task;
pub mod testing;
pub mod validate;
pub mod watchdog;
