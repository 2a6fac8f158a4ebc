//! A scripted insertion that knows the true clip pose succeeds more often on the easy cord
//! shape than on the hard one, and on neither always nor never (issue #2).

mod common {
    pub mod scripted;
}

use common::scripted::trial;
use tether_sim::CordShape;

fn success_count(shape: CordShape, trials: u64) -> u64 {
    (0..trials).filter(|&i| trial(shape, 1000 + i).1).count() as u64
}

#[test]
fn scripted_insertion_is_easier_on_the_easy_shape() {
    let easy = success_count(CordShape::Easy, 50);
    let hard = success_count(CordShape::Hard, 50);
    eprintln!("scripted insertion: easy {easy}/50, hard {hard}/50");
    assert!(
        easy > 0 && easy < 50,
        "easy shape: {easy}/50 must be neither 0 nor 100 %"
    );
    assert!(
        hard > 0 && hard < 50,
        "hard shape: {hard}/50 must be neither 0 nor 100 %"
    );
    // The paper's scripted baseline: 7/25 easy, 3/25 hard.
    assert!(
        easy >= 2 * hard && easy >= hard + 10,
        "easy {easy}/50 must clearly beat hard {hard}/50"
    );
}

/// Not a check: success by clip yaw over 200 fresh seeds per shape, for tuning.
/// `cargo test -p tether-sim --test scripted_insertion -- --ignored --nocapture`
#[test]
#[ignore]
fn report_rates_by_yaw() {
    let n = 200;
    for shape in [CordShape::Easy, CordShape::Hard] {
        let mut by_yaw = [[0u32; 2]; 5];
        for i in 0..n {
            let (yaw, ok) = trial(shape, 20_000 + i);
            let bin = ((yaw / 9.0) as usize).min(4);
            by_yaw[bin][0] += ok as u32;
            by_yaw[bin][1] += 1;
        }
        let total: u32 = by_yaw.iter().map(|b| b[0]).sum();
        eprintln!("{shape:?}: {total}/{n}; [successes, trials] per 9-degree yaw bin: {by_yaw:?}");
    }
}
