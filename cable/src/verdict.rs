//! What a failed cable-routing episode means: the failure classifier of the paper's work
//! cell (it names the cell's primitives, which the generic scheduler never does).

use tether_runtime::outcome::{FailureClass, PrimitiveRun};

/// The primitive that grasps the cord; a clip on which it never succeeded was lost at pickup.
pub const PICKUP: &str = "pickup";

/// Classifies an episode that finished with some clip unrouted by its first unrouted clip:
/// returns the class, a detail and that clip. `at_advance[i]` is whether clip `i` was routed
/// when the episode moved on from it (`None`: it never did).
pub fn classify(
    routed: &[bool],
    runs: &[PrimitiveRun],
    at_advance: &[Option<bool>],
) -> (FailureClass, String, usize) {
    let first = routed.iter().position(|r| !r).unwrap_or(0);
    let on_first: Vec<&PrimitiveRun> = runs.iter().filter(|p| p.clip == first).collect();
    let picked = on_first
        .iter()
        .any(|p| p.name == PICKUP && p.outcome.succeeded());
    let tried = on_first.iter().any(|p| p.name == PICKUP);
    match at_advance.get(first).copied().flatten() {
        _ if tried && !picked => (
            FailureClass::PickupMissed,
            format!("no pickup succeeded on clip {first}"),
            first,
        ),
        Some(false) => (
            FailureClass::GoNextUnrouted,
            format!("moved on while clip {first} was not routed"),
            first,
        ),
        Some(true) => (
            FailureClass::ClipLost,
            format!("clip {first} was routed when the episode moved on, and lost later"),
            first,
        ),
        None => (FailureClass::NotRouted, format!("routed {routed:?}"), first),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tether_runtime::outcome::Outcome;

    fn run(name: &str, clip: usize, ok: bool) -> PrimitiveRun {
        PrimitiveRun {
            name: name.into(),
            clip,
            ticks: 1,
            outcome: if ok {
                Outcome::Succeeded
            } else {
                Outcome::Failed {
                    reason: "no".into(),
                }
            },
            achieved: None,
        }
    }

    #[test]
    fn the_first_unrouted_clip_names_the_failure() {
        let runs = [run("pickup", 0, false), run("go_next", 0, true)];
        let (c, _, at) = classify(&[false, false], &runs, &[Some(false), None]);
        assert_eq!(
            (c, at),
            (FailureClass::PickupMissed, 0),
            "a missed pickup comes first"
        );
        let runs = [run("pickup", 0, true), run("pickup", 1, true)];
        let (c, _, at) = classify(&[true, false], &runs, &[Some(true), Some(false)]);
        assert_eq!((c, at), (FailureClass::GoNextUnrouted, 1));
        let (c, d, at) = classify(&[false, true], &runs, &[Some(true), Some(true)]);
        assert_eq!((c, at), (FailureClass::ClipLost, 0), "{d}");
        let (c, _, _) = classify(&[true, false], &runs, &[Some(true), None]);
        assert_eq!(c, FailureClass::NotRouted);
    }
}
