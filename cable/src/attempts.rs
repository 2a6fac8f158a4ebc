//! Seeded collection attempts run on several threads and consumed in attempt order, so that a
//! collection with `--jobs N` writes exactly what one thread writes, only sooner.

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Duration;

/// How many attempts a worker may run ahead of the last one consumed, per worker: enough to
/// keep every thread busy while one slow attempt holds the line, few enough that the finished
/// attempts waiting for it (each a few MB of images) stay small.
const AHEAD_PER_JOB: usize = 2;

/// Runs `work(state, attempt)` for attempts `first`, `first + 1`, ... and hands each result to
/// `consume` in attempt order until `consume` breaks or returns an error (or `work` does).
/// With `jobs > 1`, `states` (one per thread, `states.len()` threads) run attempts ahead on
/// scoped threads; with one state everything runs on the caller's thread. Each attempt must
/// depend only on its index: then the results, and what `consume` does with them, are the
/// same for any number of threads. Attempts run ahead and not consumed are discarded.
pub fn in_order<S, T, E>(
    first: usize,
    states: &mut [S],
    work: impl Fn(&mut S, usize) -> Result<T, E> + Sync,
    mut consume: impl FnMut(usize, T) -> Result<ControlFlow<()>, E>,
) -> Result<(), E>
where
    S: Send,
    T: Send,
    E: Send,
{
    if states.len() <= 1 {
        let Some(state) = states.first_mut() else {
            return Ok(());
        };
        let mut attempt = first;
        loop {
            let result = work(state, attempt)?;
            if consume(attempt, result)?.is_break() {
                return Ok(());
            }
            attempt += 1;
        }
    }
    let window = AHEAD_PER_JOB * states.len();
    let next = AtomicUsize::new(first);
    // The first attempt not yet consumed: workers start nothing at or past it + `window`.
    let consumed = AtomicUsize::new(first);
    let stop = AtomicBool::new(false);
    let (tx, rx) = crossbeam_channel::unbounded::<(usize, Result<T, E>)>();
    std::thread::scope(|scope| {
        for state in states.iter_mut() {
            let (tx, next, consumed, stop, work) = (tx.clone(), &next, &consumed, &stop, &work);
            scope.spawn(move || {
                // A panicking attempt stops every worker, so the consumer is not left waiting
                // for it; the scope then re-raises the panic on the caller's thread.
                let _guard = StopOnPanic(stop);
                while !stop.load(Ordering::Acquire) {
                    let i = next.load(Ordering::Acquire);
                    if i >= consumed.load(Ordering::Acquire) + window {
                        std::thread::sleep(Duration::from_millis(5));
                        continue;
                    }
                    if next
                        .compare_exchange(i, i + 1, Ordering::AcqRel, Ordering::Acquire)
                        .is_err()
                    {
                        continue;
                    }
                    if tx.send((i, work(state, i))).is_err() {
                        return;
                    }
                }
            });
        }
        drop(tx);
        let mut done: BTreeMap<usize, Result<T, E>> = BTreeMap::new();
        let mut expected = first;
        let outcome = 'consume: loop {
            while let Some(result) = done.remove(&expected) {
                let flow = result.and_then(|t| consume(expected, t));
                expected += 1;
                consumed.store(expected, Ordering::Release);
                match flow {
                    Ok(ControlFlow::Continue(())) => {}
                    Ok(ControlFlow::Break(())) => break 'consume Ok(()),
                    Err(e) => break 'consume Err(e),
                }
            }
            match rx.recv() {
                Ok((i, result)) => {
                    done.insert(i, result);
                }
                // Every worker ended without the attempt awaited: one panicked (the scope
                // re-raises it below).
                Err(_) => break Ok(()),
            }
        };
        stop.store(true, Ordering::Release);
        // The workers finish the attempt they are in, then see `stop`; a send to the dropped
        // receiver ends them too.
        drop(rx);
        outcome
    })
}

/// Sets its flag when dropped during a panic.
struct StopOnPanic<'a>(&'a AtomicBool);

impl Drop for StopOnPanic<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0.store(true, Ordering::Release);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;

    /// What a consumer sees: attempts in order, each result the function of its index, up to
    /// the one that breaks; the same for one thread and for several, whatever the order in
    /// which the threads finish.
    #[test]
    fn results_come_in_attempt_order_and_the_same_for_any_number_of_threads() {
        let run = |jobs: usize| {
            let mut states: Vec<u64> = (0..jobs as u64).collect();
            let mut seen = Vec::new();
            in_order(
                3,
                &mut states,
                |_, i| {
                    // Uneven work, so that later attempts often finish first.
                    std::thread::sleep(Duration::from_micros(((i * 7919) % 13) as u64 * 200));
                    Ok::<_, String>(i * i)
                },
                |i, v| {
                    seen.push((i, v));
                    Ok(if seen.len() == 40 {
                        ControlFlow::Break(())
                    } else {
                        ControlFlow::Continue(())
                    })
                },
            )
            .expect("no errors");
            seen
        };
        let one = run(1);
        assert_eq!(one.len(), 40);
        assert_eq!(one[0], (3, 9));
        assert!(one.iter().all(|&(i, v)| v == i * i));
        assert_eq!(run(2), one);
        assert_eq!(run(4), one);
    }

    /// An attempt that fails ends the run with its error once every attempt before it has been
    /// consumed, and nothing after it is.
    #[test]
    fn an_error_stops_at_its_attempt() {
        for jobs in [1, 3] {
            let mut states = vec![(); jobs];
            let seen = Mutex::new(Vec::new());
            let r = in_order(
                0,
                &mut states,
                |_, i| {
                    if i == 5 {
                        Err(format!("attempt {i}"))
                    } else {
                        Ok(i)
                    }
                },
                |i, _| {
                    seen.lock().expect("lock").push(i);
                    Ok(ControlFlow::Continue(()))
                },
            );
            assert_eq!(r, Err("attempt 5".to_string()), "jobs {jobs}");
            assert_eq!(
                *seen.lock().expect("lock"),
                vec![0, 1, 2, 3, 4],
                "jobs {jobs}"
            );
        }
    }

    /// A panicking attempt does not hang the run: the panic reaches the caller.
    #[test]
    fn a_panicking_attempt_reaches_the_caller() {
        let r = std::panic::catch_unwind(|| {
            let mut states = vec![(); 2];
            in_order(
                0,
                &mut states,
                |_, i| {
                    if i == 1 {
                        panic!("attempt {i} panicked");
                    }
                    std::thread::sleep(Duration::from_millis(2));
                    Ok::<_, ()>(i)
                },
                |_, _| Ok(ControlFlow::Continue(())),
            )
        });
        assert!(r.is_err(), "the panic was swallowed");
    }

    /// Workers never run far ahead of the consumer: a consumer that stops at once leaves at
    /// most the window started.
    #[test]
    fn workers_stay_within_the_window() {
        let started = AtomicUsize::new(0);
        let mut states = vec![(); 2];
        in_order(
            0,
            &mut states,
            |_, i| {
                started.fetch_add(1, Ordering::SeqCst);
                std::thread::sleep(Duration::from_millis(if i == 0 { 50 } else { 1 }));
                Ok::<_, ()>(())
            },
            |_, _| Ok(ControlFlow::Break(())),
        )
        .expect("no errors");
        let n = started.load(Ordering::SeqCst);
        assert!(n <= AHEAD_PER_JOB * 2 + 2, "{n} attempts started");
    }
}
