//! The operator's emergency stop for this process (Ctrl-C in `tether run`): once requested,
//! backends that can halt the arm between ticks do so within one control period, and the
//! scheduler ends the episode at its next decision.

use std::sync::atomic::{AtomicBool, Ordering};

static REQUESTED: AtomicBool = AtomicBool::new(false);

/// Asks every backend and the scheduler of this process to stop the arm.
pub fn request() {
    REQUESTED.store(true, Ordering::SeqCst);
}

/// Whether a stop has been asked for.
pub fn requested() -> bool {
    REQUESTED.load(Ordering::SeqCst)
}
