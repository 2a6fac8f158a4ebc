//! How many times the gripper has pressed down since a route began, as the learned route's
//! head may take it (`presses`).
//!
//! The teacher retries a little closer to the clip each time (`RETRY_CLOSER`); from the wrist
//! images alone a learned route cannot tell a first try from a retry and presses again where
//! it pressed before (docs/experiments.md, session 38: a look-free teacher retrying at one
//! place routes what the learned route routes, 22 against 23 of 100 three-clip trials). The
//! count is the same rule over the TCP height wherever it is computed: the dataset's
//! `observation.presses` and the route plugin's input.

/// Height of the TCP over the table (m) below which a descent counts as a press.
pub const PRESS_BELOW: f64 = 0.01;

/// Height (m) the TCP must rise above before the next descent counts again: lifts clear of
/// the clip (4 cm) and hovers (3 cm) do, wiggles and draws at the table do not.
pub const PRESS_CLEAR: f64 = 0.02;

/// Largest count handed to a head: the teacher tries three times, so a fourth press looks
/// like the third.
pub const PRESSES_CAP: u32 = 3;

/// Counts presses over a sequence of TCP heights.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PressCounter {
    count: u32,
    low: bool,
}

impl PressCounter {
    /// A counter with no press seen.
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes the TCP height `z` (m over the table) and returns the presses so far, this one
    /// included, at most [`PRESSES_CAP`].
    pub fn observe(&mut self, z: f64) -> u32 {
        if !self.low && z < PRESS_BELOW {
            self.count += 1;
            self.low = true;
        } else if self.low && z > PRESS_CLEAR {
            self.low = false;
        }
        self.count.min(PRESSES_CAP)
    }
}

/// The count after each height of `zs` in turn ([`PressCounter::observe`] from a new counter).
pub fn presses(zs: impl IntoIterator<Item = f64>) -> Vec<u32> {
    let mut c = PressCounter::new();
    zs.into_iter().map(|z| c.observe(z)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_press_counts_once_until_the_gripper_lifts_clear() {
        // Hover, press, draw and wiggle at the table, lift to 4 cm, hover, press again.
        let zs = [
            0.03, 0.02, 0.009, 0.003, 0.003, 0.012, 0.004, 0.04, 0.03, 0.015, 0.003,
        ];
        assert_eq!(presses(zs), [0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 2]);
    }

    #[test]
    fn a_half_lift_is_not_a_new_press() {
        // Up to 1.5 cm and back down: still the same press.
        assert_eq!(presses([0.005, 0.015, 0.005, 0.019, 0.002]), [1; 5]);
    }

    #[test]
    fn the_count_stops_at_the_cap() {
        let zs = (0..10).flat_map(|_| [0.03, 0.003]);
        assert_eq!(presses(zs).last().copied(), Some(PRESSES_CAP));
    }
}
