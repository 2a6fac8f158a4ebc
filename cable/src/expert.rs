//! The simulated expert of `tether collect selector`: it stands in for the paper's person at
//! the keyboard, who watched the cell and triggered one primitive at a time. It sees the
//! simulator's truth (is the current clip routed, do the fingers hold the cord) and the
//! outcome of the last primitive, and chooses:
//!
//! - `go_next` once the current clip is routed (never before: it moves on only with the
//!   clip done; at the last clip this ends the episode);
//! - `pickup` when the fingers hold nothing, or after two routes in a row failed (grasp anew
//!   and carry the cord back to the route start);
//! - `perturb` when the marker could not be picked up twice in a row, or after four failed
//!   routes since the last perturb (the cord is in a shape routes keep failing from);
//! - `route` otherwise (a retry after one failure included).
//!
//! The counts ("two", "four") are its [`Patience`], which a collection or an evaluation may
//! change.

use tether_runtime::context::HostContext;
use tether_runtime::outcome::Outcome;
use tether_runtime::record::{Proposal, Verdict};
use tether_runtime::scheduler::Oracle;

/// The expert's names for the four primitives of the paper's hierarchy.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Roles {
    /// Grasps the cord at the current clip's marker.
    pub pickup: String,
    /// Inserts the cord into the clip.
    pub route: String,
    /// Stretches the cord to take up slack.
    pub perturb: String,
    /// Releases and moves near the next clip (advances the stage).
    pub go_next: String,
}

impl Default for Roles {
    fn default() -> Self {
        Self {
            pickup: "pickup".into(),
            route: "route".into(),
            perturb: "perturb".into(),
            go_next: "go_next".into(),
        }
    }
}

impl Roles {
    /// The four names in the order of their tokens (token = index + 1; 0 is padding).
    pub fn vocabulary(&self) -> [&str; 4] {
        [&self.pickup, &self.route, &self.perturb, &self.go_next]
    }

    /// The token of primitive `name` (1-4), 0 for anything else.
    pub fn token(&self, name: &str) -> i64 {
        self.vocabulary()
            .iter()
            .position(|n| *n == name)
            .map_or(0, |i| i as i64 + 1)
    }
}

/// Route failures in a row after which the expert grasps anew.
pub const REGRASP_AFTER: u32 = 2;
/// Failed routes since the last perturb after which the expert perturbs.
pub const PERTURB_AFTER_ROUTES: u32 = 4;
/// Failed pickups in a row after which the expert perturbs.
pub const PERTURB_AFTER_PICKUPS: u32 = 2;

/// How many failures the expert takes before it changes what it tries (each at least 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Patience {
    /// Failed routes in a row after which it grasps anew.
    pub regrasp_after: u32,
    /// Failed routes since the last perturb after which it perturbs.
    pub perturb_after_routes: u32,
    /// Failed pickups in a row after which it perturbs.
    pub perturb_after_pickups: u32,
}

impl Default for Patience {
    fn default() -> Self {
        Self {
            regrasp_after: REGRASP_AFTER,
            perturb_after_routes: PERTURB_AFTER_ROUTES,
            perturb_after_pickups: PERTURB_AFTER_PICKUPS,
        }
    }
}

impl Patience {
    /// The command-line flags that give this patience, empty for the default (so recorded
    /// commands of default collections read as before).
    pub fn flags(&self) -> String {
        let d = Self::default();
        let mut out = String::new();
        for (flag, v, dv) in [
            ("--regrasp-after", self.regrasp_after, d.regrasp_after),
            (
                "--perturb-after-routes",
                self.perturb_after_routes,
                d.perturb_after_routes,
            ),
            (
                "--perturb-after-pickups",
                self.perturb_after_pickups,
                d.perturb_after_pickups,
            ),
        ] {
            if v != dv {
                out.push_str(&format!(" {flag} {v}"));
            }
        }
        out
    }
}

/// What the expert counts on the current clip.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct Counts {
    routes_failed_in_row: u32,
    routes_failed_since_perturb: u32,
    pickups_failed_in_row: u32,
}

/// What the expert sees at a decision.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Seen {
    /// The current clip is routed (truth).
    pub routed: bool,
    /// The fingers hold the cord.
    pub holding: bool,
}

/// The simulated expert (an [`Oracle`]: it overrides whatever the selector proposes).
#[derive(Clone, Debug, Default)]
pub struct Expert {
    roles: Roles,
    patience: Patience,
    clip: Option<usize>,
    counts: Counts,
}

impl Expert {
    /// An expert that triggers the primitives named in `roles`, with the default
    /// [`Patience`].
    pub fn new(roles: Roles) -> Self {
        Self {
            roles,
            patience: Patience::default(),
            clip: None,
            counts: Counts::default(),
        }
    }

    /// The same expert with patience `patience`.
    pub fn with_patience(self, patience: Patience) -> Self {
        Self { patience, ..self }
    }

    /// The next primitive on clip `clip`, after `last` (the last primitive on this clip and
    /// how it ended), seeing `seen`.
    pub fn choose(&mut self, clip: usize, last: Option<(&str, &Outcome)>, seen: Seen) -> String {
        if self.clip != Some(clip) || last.is_none() {
            self.clip = Some(clip);
            self.counts = Counts::default();
        }
        let r = &self.roles;
        let k = &self.patience;
        let c = &mut self.counts;
        if let Some((name, outcome)) = last {
            if name == r.route {
                if seen.routed {
                    c.routes_failed_in_row = 0;
                } else {
                    c.routes_failed_in_row += 1;
                    c.routes_failed_since_perturb += 1;
                }
            } else if name == r.pickup {
                if outcome.succeeded() && seen.holding {
                    c.pickups_failed_in_row = 0;
                    c.routes_failed_in_row = 0;
                } else {
                    c.pickups_failed_in_row += 1;
                }
            } else if name == r.perturb {
                *c = Counts::default();
            }
        }
        let pick = if seen.routed {
            &r.go_next
        } else if c.pickups_failed_in_row >= k.perturb_after_pickups
            || c.routes_failed_since_perturb >= k.perturb_after_routes
        {
            &r.perturb
        } else if !seen.holding || c.routes_failed_in_row >= k.regrasp_after {
            &r.pickup
        } else {
            &r.route
        };
        pick.clone()
    }
}

impl Oracle for Expert {
    fn decide(&mut self, ctx: &mut HostContext, p: &Proposal) -> Verdict {
        let seen = Seen {
            routed: ctx
                .judge()
                .and_then(|r| r.get(p.clip).copied())
                .unwrap_or(false),
            holding: ctx.backend().holding(),
        };
        let last = p.history.last().map(String::as_str).zip(p.last_outcome());
        let pick = self.choose(p.clip, last, seen);
        if pick == p.proposed {
            Verdict::Accept
        } else {
            Verdict::Override(pick)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HELD: Seen = Seen {
        routed: false,
        holding: true,
    };
    const FREE: Seen = Seen {
        routed: false,
        holding: false,
    };
    const IN: Seen = Seen {
        routed: true,
        holding: true,
    };

    fn failed() -> Outcome {
        Outcome::Failed {
            reason: "not in".into(),
        }
    }

    #[test]
    fn picks_up_routes_and_moves_on_only_once_routed() {
        let mut e = Expert::default();
        assert_eq!(e.choose(0, None, FREE), "pickup");
        assert_eq!(
            e.choose(0, Some(("pickup", &Outcome::Succeeded)), HELD),
            "route"
        );
        // A route that says it succeeded but left the cord out is retried.
        assert_eq!(
            e.choose(0, Some(("route", &Outcome::Succeeded)), HELD),
            "route"
        );
        assert_eq!(e.choose(0, Some(("route", &failed())), IN), "go_next");
        // A new clip starts afresh: the fingers are open after go_next.
        assert_eq!(e.choose(1, None, FREE), "pickup");
    }

    #[test]
    fn grasps_anew_after_two_failed_routes_and_perturbs_after_four() {
        let mut e = Expert::default();
        let f = failed();
        assert_eq!(e.choose(0, None, FREE), "pickup");
        assert_eq!(
            e.choose(0, Some(("pickup", &Outcome::Succeeded)), HELD),
            "route"
        );
        assert_eq!(e.choose(0, Some(("route", &f)), HELD), "route");
        assert_eq!(e.choose(0, Some(("route", &f)), HELD), "pickup");
        assert_eq!(
            e.choose(0, Some(("pickup", &Outcome::Succeeded)), HELD),
            "route"
        );
        assert_eq!(e.choose(0, Some(("route", &f)), HELD), "route");
        assert_eq!(e.choose(0, Some(("route", &f)), HELD), "perturb");
        // After the perturb the cord lies free: pick it up, counts start again.
        assert_eq!(
            e.choose(0, Some(("perturb", &Outcome::Succeeded)), FREE),
            "pickup"
        );
        assert_eq!(
            e.choose(0, Some(("pickup", &Outcome::Succeeded)), HELD),
            "route"
        );
        assert_eq!(e.choose(0, Some(("route", &f)), HELD), "route");
    }

    #[test]
    fn a_patience_of_one_grasps_anew_after_every_failed_route() {
        let mut e = Expert::default().with_patience(Patience {
            regrasp_after: 1,
            perturb_after_routes: 3,
            ..Patience::default()
        });
        let (f, ok) = (failed(), Outcome::Succeeded);
        let mut seq = vec![e.choose(0, None, FREE)];
        for _ in 0..3 {
            seq.push(e.choose(0, Some(("pickup", &ok)), HELD));
            seq.push(e.choose(0, Some(("route", &f)), HELD));
        }
        assert_eq!(
            seq,
            ["pickup", "route", "pickup", "route", "pickup", "route", "perturb"]
        );
        assert_eq!(
            e.patience.flags(),
            " --regrasp-after 1 --perturb-after-routes 3"
        );
        assert_eq!(Patience::default().flags(), "");
    }

    #[test]
    fn perturbs_when_the_marker_cannot_be_picked_up() {
        let mut e = Expert::default();
        assert_eq!(e.choose(2, None, FREE), "pickup");
        assert_eq!(e.choose(2, Some(("pickup", &failed())), FREE), "pickup");
        assert_eq!(e.choose(2, Some(("pickup", &failed())), FREE), "perturb");
        // A pickup that "succeeded" with empty fingers is a failed one.
        assert_eq!(
            e.choose(2, Some(("perturb", &Outcome::Succeeded)), FREE),
            "pickup"
        );
        assert_eq!(
            e.choose(2, Some(("pickup", &Outcome::Succeeded)), FREE),
            "pickup"
        );
        assert_eq!(
            e.choose(2, Some(("pickup", &Outcome::Succeeded)), FREE),
            "perturb"
        );
    }

    #[test]
    fn tokens_follow_the_vocabulary() {
        let r = Roles::default();
        assert_eq!(r.vocabulary(), ["pickup", "route", "perturb", "go_next"]);
        assert_eq!(r.token("pickup"), 1);
        assert_eq!(r.token("go_next"), 4);
        assert_eq!(r.token("route_scripted"), 0);
    }
}
