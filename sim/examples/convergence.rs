//! Do outcomes converge in the substep? The blind scripted insertion of `tests/scripted_insertion.rs`
//! on the same seeds at several substeps: success rates, and between each step and the next
//! finer one how many outcomes flip each way and McNemar's exact test of the paired outcomes
//! (the rates agree at 5 % when p > 0.05).
//!
//! `cargo run --release -p tether-sim --example convergence -- [SEEDS] [SUBSTEP_MS ...]`
//! (defaults: 100 seeds, 0.5 0.25 0.125 ms).

#[path = "../tests/common/scripted.rs"]
mod scripted;

use std::time::Instant;

use tether_sim::CordShape;

/// Outcomes of seeds `first..first + n` at `substep`, on two threads.
fn outcomes(shape: CordShape, first: u64, n: u64, substep: f64) -> Vec<bool> {
    let half = n / 2;
    std::thread::scope(|s| {
        let a = s.spawn(|| {
            (first..first + half)
                .map(|i| scripted::trial_at(shape, i, Some(substep)).1)
                .collect::<Vec<_>>()
        });
        let mut b: Vec<bool> = (first + half..first + n)
            .map(|i| scripted::trial_at(shape, i, Some(substep)).1)
            .collect();
        let mut v = a.join().expect("worker");
        v.append(&mut b);
        v
    })
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let n: u64 = args.first().and_then(|a| a.parse().ok()).unwrap_or(100);
    let mut steps: Vec<f64> = args
        .iter()
        .skip(1)
        .filter_map(|a| a.parse::<f64>().ok())
        .map(|ms| ms * 1e-3)
        .collect();
    if steps.is_empty() {
        steps = vec![0.0005, 0.00025, 0.000125];
    }
    for shape in [CordShape::Easy, CordShape::Hard] {
        let mut prev: Option<(f64, Vec<bool>)> = None;
        for &h in &steps {
            let t = Instant::now();
            let o = outcomes(shape, 1000, n, h);
            let k = o.iter().filter(|&&x| x).count();
            let mut line = format!(
                "{shape:?} {:.4} ms: {k}/{n} ({:.0} s)",
                h * 1e3,
                t.elapsed().as_secs_f64()
            );
            if let Some((ph, po)) = &prev {
                let lost = po.iter().zip(&o).filter(|(a, b)| **a && !**b).count() as u32;
                let won = po.iter().zip(&o).filter(|(a, b)| !**a && **b).count() as u32;
                let p = scripted::mcnemar_p(lost, won);
                line += &format!(
                    "; against {:.4} ms: {lost} lost, {won} won, McNemar p {p:.3} ({})",
                    ph * 1e3,
                    if p > 0.05 {
                        "rates agree at 5 %"
                    } else {
                        "rates differ at 5 %"
                    }
                );
            }
            println!("{line}");
            prev = Some((h, o));
        }
    }
}
