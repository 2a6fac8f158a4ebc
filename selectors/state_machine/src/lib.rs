//! `state_machine`: the paper's hand-written baseline: pickup, route twice, go_next, and
//! perturb before the pickup of every later clip. Which primitive routes is configuration.

use serde::Deserialize;
use tether_skill_api::{export_plugin, Decision, Hardware, Selector, SelectorView, SkillError};

/// Configuration (`[selector.config]` when the task's selector is `state_machine`).
#[derive(Debug, Clone, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// The primitive that routes (e.g. `route_scripted`, or the learned `route`).
    pub route: String,
    /// Route attempts per clip before go_next.
    pub routes_per_clip: usize,
    /// Perturb the cable before picking it up for every clip after the first.
    pub perturb_before_pickup: bool,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            route: "route_scripted".into(),
            routes_per_clip: 2,
            perturb_before_pickup: true,
        }
    }
}

/// The state machine.
pub struct StateMachine {
    config: Config,
}

impl StateMachine {
    /// The next primitive for a clip with this history.
    pub fn next(&self, clip_index: usize, history: &[&str]) -> &str {
        let c = &self.config;
        match history.last() {
            None if clip_index > 0 && c.perturb_before_pickup => "perturb",
            None => "pickup",
            Some(&"perturb") => "pickup",
            Some(_) if history.iter().filter(|p| **p == c.route).count() < c.routes_per_clip => {
                &c.route
            }
            Some(_) => "go_next",
        }
    }
}

impl Selector for StateMachine {
    const NAME: &'static str = "state_machine";
    const DESCRIPTION: &'static str =
        "pickup, route twice, go_next; perturb before each later pickup (paper baseline)";
    type Config = Config;

    fn new(config: Config) -> Result<Self, SkillError> {
        if config.route.is_empty() {
            return Err(SkillError::config("route must name a primitive").at_key("route"));
        }
        Ok(Self { config })
    }

    fn decide(
        &mut self,
        view: &SelectorView<'_>,
        _hw: &mut Hardware<'_>,
    ) -> Result<Decision, SkillError> {
        let history: Vec<&str> = view.history().collect();
        Ok(Decision::Run(
            self.next(view.clip_index, &history).to_string(),
        ))
    }
}

export_plugin! { primitives: [], selectors: [StateMachine] }

#[cfg(test)]
mod tests {
    use super::*;
    use tether_skill_api::testing::{build_selector, check_selector};

    #[test]
    fn passes_the_selector_conformance_checks() {
        check_selector::<StateMachine>("").expect("defaults");
        check_selector::<StateMachine>("route = \"route\"").expect("learned route");
    }

    #[test]
    fn follows_the_papers_sequence() {
        let sm = build_selector::<StateMachine>("").expect("defaults");
        let mut seq = Vec::new();
        for clip in 0..2 {
            let mut h: Vec<&str> = Vec::new();
            loop {
                let p = sm.next(clip, &h);
                seq.push(p.to_string());
                if p == "go_next" {
                    break;
                }
                h.push(p);
            }
        }
        assert_eq!(
            seq,
            [
                "pickup",
                "route_scripted",
                "route_scripted",
                "go_next",
                "perturb",
                "pickup",
                "route_scripted",
                "route_scripted",
                "go_next"
            ]
        );
    }

    #[test]
    fn the_route_role_is_configuration() {
        let sm = build_selector::<StateMachine>("route = \"route\"\nperturb_before_pickup = false")
            .expect("valid");
        assert_eq!(sm.next(1, &[]), "pickup");
        assert_eq!(sm.next(1, &["pickup"]), "route");
        assert!(
            build_selector::<StateMachine>("routes = 3").is_err(),
            "unknown keys are refused"
        );
    }
}
