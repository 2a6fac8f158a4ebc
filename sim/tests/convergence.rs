//! Outcomes converge in the substep: the blind scripted insertion, on the same 50 seeds per cord
//! shape, at the default substep and at half of it, succeeds at rates that agree within binomial
//! noise (McNemar's exact test of the paired outcomes at 5 %: the seeds that succeed at only one
//! of the two steps split as a fair coin would). Session 7 measured
//! 100 seeds: with the old Gauss-Seidel bending pass easy 61 -> 77 and hard 15 -> 21 between
//! 0.5 and 0.25 ms; with the direct bending solve easy 84/83 and hard 16/13 at 0.25/0.125 ms
//! (`cargo run --release -p tether-sim --example convergence`).

mod common {
    pub mod scripted;
}

use common::scripted::{self, trial_at};
use tether_sim::{CordShape, SolverParams};

#[test]
fn scripted_insertion_rates_agree_at_the_default_substep_and_at_half_of_it() {
    let h = SolverParams::default().substep;
    for shape in [CordShape::Easy, CordShape::Hard] {
        let seeds = 1000..1050u64;
        let (mut lost, mut won, mut at_h, mut at_half) = (0, 0, 0, 0);
        for seed in seeds {
            let a = trial_at(shape, seed, Some(h)).1;
            let b = trial_at(shape, seed, Some(h / 2.0)).1;
            at_h += a as u32;
            at_half += b as u32;
            lost += (a && !b) as u32;
            won += (!a && b) as u32;
        }
        let p = scripted::mcnemar_p(lost, won);
        eprintln!(
            "{shape:?}: {at_h}/50 at {} ms, {at_half}/50 at {} ms ({lost} lost, {won} won, p {p:.3})",
            h * 1e3,
            h * 5e2
        );
        assert!(
            p > 0.05,
            "{shape:?}: {at_h}/50 at {h} s against {at_half}/50 at half the step: McNemar p {p:.3}"
        );
    }
}
