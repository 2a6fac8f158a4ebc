//! `learned`: the paper's high-level policy. At each decision it runs the selector head
//! through the host: the host binds the encoder features of the head's cameras from its
//! blackboard; the plugin adds the history of at most six primitives of the current clip (as
//! tokens, right-aligned, 0 = padding, from the head's vocabulary) and the TCP height, and to
//! a head whose graph takes `history_outcome` how each of those primitives ended. It
//! picks the most likely primitive (or samples with a temperature). The paper's rule: it
//! advances with `go_next`, and `go_next` at the last clip ends the episode (the host's stage
//! bookkeeping). The task's `[budgets]` bound the decisions on a clip; `decisions_per_clip`,
//! when set, makes it move on after that many instead.

use serde::Deserialize;
use tether_skill_api::{
    export_plugin, outcome_tokens, Decision, Ending, Hardware, Selector, SelectorView, SkillError,
    Tensor,
};

/// Configuration (`[selector.config]` when the task's selector is `learned`).
#[derive(Debug, Clone, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// The selector head's model name (its manifest in the task's models directory).
    pub model: String,
    /// 0 picks the most likely primitive; above 0, samples from the softmax of logits divided
    /// by it (the host's seeded generator).
    pub temperature: f64,
    /// Decisions on one clip after which the selector moves on (`advance`); unset, the
    /// task's `[budgets] primitives_per_clip` alone bounds a clip (the host ends the episode
    /// there as `budget`).
    pub decisions_per_clip: Option<usize>,
    /// The primitive that advances to the next clip.
    pub advance: String,
    /// Below this probability (softmax of the logits) the head's pick of `advance` gives way
    /// to its most likely other primitive; 0 keeps the paper's rule. Moving on with the clip
    /// unrouted loses the episode, while a needless retry costs one decision.
    pub advance_confidence: f64,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            model: "selector_head".into(),
            temperature: 0.0,
            decisions_per_clip: None,
            advance: "go_next".into(),
            advance_confidence: 0.0,
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
struct SelectorTable {
    vocabulary: Vec<String>,
    history_length: usize,
}

#[derive(Debug, Clone, Deserialize)]
struct HeadManifest {
    selector: SelectorTable,
    #[serde(default)]
    inputs: Vec<InputSpec>,
}

/// One graph input of the head's manifest (`[[inputs]]`): only its name matters here.
#[derive(Debug, Clone, Deserialize)]
struct InputSpec {
    name: String,
}

/// The graph input of how each primitive of the history ended (`tether_skill_api::outcome_tokens`).
const HISTORY_OUTCOME: &str = "history_outcome";

/// The learned selector.
pub struct Learned {
    config: Config,
    table: Option<SelectorTable>,
    /// Whether the head's graph takes `history_outcome`.
    outcomes: bool,
    clip: usize,
    decisions: usize,
    /// How each primitive run on the current clip ended, oldest first.
    endings: Vec<Ending>,
}

impl Learned {
    /// The history as the head's tokens: vocabulary index + 1, right-aligned, 0 = padding
    /// (a primitive outside the vocabulary reads as padding).
    pub fn tokens(vocabulary: &[String], length: usize, history: &[&str]) -> Vec<f32> {
        let recent = &history[history.len().saturating_sub(length)..];
        let mut t = vec![0.0; length - recent.len()];
        t.extend(recent.iter().map(|name| {
            vocabulary
                .iter()
                .position(|v| v == name)
                .map_or(0.0, |i| (i + 1) as f32)
        }));
        t
    }

    /// The index chosen from `logits`: the largest, or a sample at `temperature` from `u`
    /// uniform in [0, 1).
    pub fn choose(logits: &[f32], temperature: f64, u: f64) -> usize {
        if temperature <= 0.0 {
            return logits
                .iter()
                .enumerate()
                .fold((0, f32::NEG_INFINITY), |best, (i, &l)| {
                    if l > best.1 {
                        (i, l)
                    } else {
                        best
                    }
                })
                .0;
        }
        let top = logits.iter().cloned().fold(f32::NEG_INFINITY, f32::max) as f64;
        let w: Vec<f64> = logits
            .iter()
            .map(|&l| ((l as f64 - top) / temperature).exp())
            .collect();
        let total: f64 = w.iter().sum();
        let mut acc = 0.0;
        for (i, wi) in w.iter().enumerate() {
            acc += wi / total;
            if u < acc {
                return i;
            }
        }
        w.len() - 1
    }

    /// `pick`, unless it is `advance` with a softmax probability below `confidence`: then the
    /// most likely other index.
    pub fn hold_back(
        logits: &[f32],
        pick: usize,
        advance: Option<usize>,
        confidence: f64,
    ) -> usize {
        if confidence <= 0.0 || advance != Some(pick) || logits.len() < 2 {
            return pick;
        }
        let top = logits.iter().cloned().fold(f32::NEG_INFINITY, f32::max) as f64;
        let total: f64 = logits.iter().map(|&l| (l as f64 - top).exp()).sum();
        if (logits[pick] as f64 - top).exp() / total >= confidence {
            return pick;
        }
        let mut others: Vec<f32> = logits.to_vec();
        others[pick] = f32::NEG_INFINITY;
        Self::choose(&others, 0.0, 0.0)
    }

    fn table(&mut self, hw: &Hardware<'_>) -> Result<SelectorTable, SkillError> {
        if let Some(t) = &self.table {
            return Ok(t.clone());
        }
        let text = hw.model_manifest(&self.config.model)?;
        let m: HeadManifest = toml::from_str(&text).map_err(|e| {
            SkillError::config(format!(
                "learned: the manifest of {:?} has no usable [selector] table (vocabulary, history_length): {e}",
                self.config.model
            ))
        })?;
        if m.selector.vocabulary.is_empty() || m.selector.history_length == 0 {
            return Err(SkillError::config(format!(
                "learned: {:?} has an empty vocabulary or history",
                self.config.model
            )));
        }
        self.outcomes = m.inputs.iter().any(|i| i.name == HISTORY_OUTCOME);
        self.table = Some(m.selector.clone());
        Ok(m.selector)
    }
}

impl Selector for Learned {
    const NAME: &'static str = "learned";
    const DESCRIPTION: &'static str =
        "the learned high-level policy: camera features, primitive history and z through the selector head";
    type Config = Config;

    fn new(config: Config) -> Result<Self, SkillError> {
        if config.decisions_per_clip == Some(0) {
            return Err(SkillError::config("decisions_per_clip must be at least 1")
                .at_key("decisions_per_clip"));
        }
        if !(0.0..1.0).contains(&config.advance_confidence) {
            return Err(SkillError::config(
                "advance_confidence must be at least 0 (the paper's rule) and below 1",
            )
            .at_key("advance_confidence"));
        }
        if !config.temperature.is_finite() || config.temperature < 0.0 {
            return Err(
                SkillError::config("temperature must be 0 (argmax) or positive")
                    .at_key("temperature"),
            );
        }
        Ok(Self {
            config,
            table: None,
            outcomes: false,
            clip: 0,
            decisions: 0,
            endings: Vec::new(),
        })
    }

    fn reset(&mut self, _task: &tether_skill_api::TaskInfo) -> Result<(), SkillError> {
        self.clip = 0;
        self.decisions = 0;
        self.endings.clear();
        Ok(())
    }

    fn observe_outcome(&mut self, _primitive: &str, ending: &Ending) {
        self.endings.push(ending.clone());
    }

    fn decide(
        &mut self,
        view: &SelectorView<'_>,
        hw: &mut Hardware<'_>,
    ) -> Result<Decision, SkillError> {
        if view.clip_index != self.clip {
            self.clip = view.clip_index;
            self.decisions = 0;
            self.endings.clear();
        }
        self.decisions += 1;
        if let Some(limit) = self.config.decisions_per_clip {
            if self.decisions > limit {
                hw.warn(&format!(
                    "learned: {limit} decisions on clip {}; moving on",
                    view.clip_index
                ));
                return Ok(Decision::Run(self.config.advance.clone()));
            }
        }
        let table = self.table(hw)?;
        let history: Vec<&str> = view.history().collect();
        let tokens = Self::tokens(&table.vocabulary, table.history_length, &history);
        let mut inputs = vec![
            Tensor::new("history", &[1, table.history_length as i64], tokens),
            Tensor::new("z", &[1, 1], vec![view.tcp_z as f32]),
        ];
        if self.outcomes {
            // The host's history holds the clip's last primitives, each of which this selector
            // was told the ending of; the endings it keeps are aligned with it from the right.
            let n = history.len().min(self.endings.len());
            let ended = outcome_tokens(
                &self.endings[self.endings.len() - n..],
                table.history_length,
            );
            inputs.push(Tensor::new(
                HISTORY_OUTCOME,
                &[1, table.history_length as i64],
                ended,
            ));
        }
        let out = hw.infer_head(&self.config.model, inputs)?;
        let logits = out
            .iter()
            .find(|t| t.name.as_str() == "logits")
            .map(|t| t.data.clone())
            .filter(|d| d.len() == table.vocabulary.len() && d.iter().all(|v| v.is_finite()))
            .ok_or_else(|| {
                SkillError::other(format!(
                    "learned: {:?} gave no finite logits for its {} primitives",
                    self.config.model,
                    table.vocabulary.len()
                ))
            })?;
        let u = if self.config.temperature > 0.0 {
            hw.random_unit()
        } else {
            0.0
        };
        let i = Self::choose(&logits, self.config.temperature, u);
        let advance = table
            .vocabulary
            .iter()
            .position(|v| *v == self.config.advance);
        let i = Self::hold_back(&logits, i, advance, self.config.advance_confidence);
        Ok(Decision::Run(table.vocabulary[i].clone()))
    }
}

export_plugin! { primitives: [], selectors: [Learned] }

#[cfg(test)]
mod tests {
    use super::*;

    fn voc() -> Vec<String> {
        ["pickup", "route", "perturb", "go_next"]
            .iter()
            .map(|s| s.to_string())
            .collect()
    }

    #[test]
    fn history_tokens_match_the_training_data() {
        // The layout of `tether collect selector` (cable/src/collect_selector.rs).
        assert_eq!(Learned::tokens(&voc(), 6, &[]), [0.0; 6]);
        assert_eq!(
            Learned::tokens(&voc(), 6, &["pickup", "route"]),
            [0.0, 0.0, 0.0, 0.0, 1.0, 2.0]
        );
        assert_eq!(
            Learned::tokens(
                &voc(),
                6,
                &["pickup", "route", "route", "pickup", "route", "route", "perturb"]
            ),
            [2.0, 2.0, 1.0, 2.0, 2.0, 3.0]
        );
        assert_eq!(
            Learned::tokens(&voc(), 6, &["route_scripted"]),
            [0.0; 6],
            "unknown is padding"
        );
    }

    #[test]
    fn argmax_or_sampling_at_a_temperature() {
        let l = [0.1f32, 2.0, -1.0, 1.9];
        assert_eq!(Learned::choose(&l, 0.0, 0.99), 1);
        // At a high temperature the draw follows u across all four.
        let picks: Vec<usize> = [0.01, 0.3, 0.6, 0.99]
            .iter()
            .map(|&u| Learned::choose(&l, 100.0, u))
            .collect();
        assert_eq!(picks, [0, 1, 2, 3]);
        // At a low one, almost always the best.
        assert_eq!(Learned::choose(&l, 0.01, 0.5), 1);
    }

    #[test]
    fn an_unsure_advance_gives_way_to_the_next_best() {
        // go_next (3) leads with a softmax probability of about 0.48.
        let l = [0.1f32, 1.9, -1.0, 2.0];
        assert_eq!(Learned::hold_back(&l, 3, Some(3), 0.0), 3, "paper's rule");
        assert_eq!(Learned::hold_back(&l, 3, Some(3), 0.4), 3, "sure enough");
        assert_eq!(Learned::hold_back(&l, 3, Some(3), 0.6), 1, "the next best");
        // Only the advance is held back.
        assert_eq!(
            Learned::hold_back(&[0.0, 2.0, 0.0, 1.9], 1, Some(3), 0.9),
            1
        );
        assert_eq!(Learned::hold_back(&l, 3, None, 0.9), 3);
    }

    const MANIFEST: &str = "[model]\nname = \"selector_head\"\n[selector]\nvocabulary = [\"pickup\", \"route\", \"perturb\", \"go_next\"]\nhistory_length = 6\n";

    /// A head that picks up first, routes after a pickup, moves on after a route.
    fn fake_head(inputs: &[Tensor]) -> Vec<Tensor> {
        let last = inputs
            .iter()
            .find(|t| t.name.as_str() == "history")
            .and_then(|t| t.data.last().copied())
            .unwrap_or(-1.0);
        let best = match last as i32 {
            0 => 0,
            1 => 1,
            _ => 3,
        };
        let mut logits = vec![-1.0f32; 4];
        logits[best] = 1.0;
        vec![Tensor::new("logits", &[1, 4], logits)]
    }

    fn fake_model() -> tether_skill_api::testing::FakeModel {
        tether_skill_api::testing::FakeModel {
            name: "selector_head".into(),
            manifest: MANIFEST.into(),
            run: fake_head,
        }
    }

    #[test]
    fn passes_the_selector_conformance_checks() {
        tether_skill_api::testing::check_selector_with::<Learned>("", vec![fake_model()])
            .expect("argmax");
        tether_skill_api::testing::check_selector_with::<Learned>(
            "temperature = 0.5",
            vec![fake_model()],
        )
        .expect("sampling");
    }

    #[test]
    fn follows_the_head_and_moves_on_after_its_budget() {
        use tether_skill_api::host::SelectorHandle;
        use tether_skill_api::testing::FakeHardware;
        let cfg = tether_skill_api::testing::build_selector::<Learned>("decisions_per_clip = 3")
            .expect("config");
        let mut h = SelectorHandle::in_process(cfg);
        let mut hw = FakeHardware::default();
        hw.models = vec![fake_model()];
        let mut run = |history: &[&str], clip: usize| {
            let hist: Vec<String> = history.iter().map(|s| s.to_string()).collect();
            match h.decide(clip, 2, &hist, 0.1, &mut hw).expect("decides") {
                Decision::Run(n) => n,
                other => panic!("{other:?}"),
            }
        };
        assert_eq!(run(&[], 0), "pickup");
        assert_eq!(run(&["pickup"], 0), "route");
        assert_eq!(run(&["pickup", "route"], 0), "go_next");
        // A fourth decision on clip 0 exceeds the budget of 3: it moves on whatever the head says.
        assert_eq!(run(&["pickup", "route", "route"], 0), "go_next");
        // A new clip starts a new budget.
        assert_eq!(run(&[], 1), "pickup");
    }

    /// A head that routes whatever it sees.
    fn always_route(_inputs: &[Tensor]) -> Vec<Tensor> {
        vec![Tensor::new("logits", &[1, 4], vec![-1.0, 1.0, -1.0, -1.0])]
    }

    #[test]
    fn by_default_only_the_tasks_budget_bounds_a_clip() {
        // A task that allows 40 primitives a clip gets 40 of the head's own picks: the plugin
        // forces no `go_next` of its own (it used to after 10, whatever `[budgets]` said).
        use tether_skill_api::host::SelectorHandle;
        use tether_skill_api::testing::{build_selector, FakeHardware, FakeModel};
        let mut h = SelectorHandle::in_process(build_selector::<Learned>("").expect("config"));
        let mut hw = FakeHardware::default();
        hw.models = vec![FakeModel {
            name: "selector_head".into(),
            manifest: MANIFEST.into(),
            run: always_route,
        }];
        let mut history: Vec<String> = Vec::new();
        for _ in 0..40 {
            match h.decide(0, 3, &history, 0.1, &mut hw).expect("decides") {
                Decision::Run(n) => {
                    assert_eq!(n, "route", "after {} decisions", history.len());
                    history.push(n);
                }
                other => panic!("{other:?}"),
            }
        }
    }

    const MANIFEST_OUTCOMES: &str = "[model]\nname = \"selector_head\"\n[[inputs]]\nname = \"history\"\nshape = [-1, 6]\n[[inputs]]\nname = \"history_outcome\"\nshape = [-1, 6]\n[selector]\nvocabulary = [\"pickup\", \"route\", \"perturb\", \"go_next\"]\nhistory_length = 6\n";

    /// A head that reads how the history ended: routes again after a route that failed, moves
    /// on after one that succeeded, picks up first. Without the input it says perturb.
    fn outcome_head(inputs: &[Tensor]) -> Vec<Tensor> {
        let last = |name: &str| {
            inputs
                .iter()
                .find(|t| t.name.as_str() == name)
                .map(|t| (t.data.last().copied().unwrap_or(-1.0), t.data.len()))
        };
        let best = match (last("history"), last("history_outcome")) {
            (Some((h, 6)), Some((o, 6))) => match (h as i32, o as i32) {
                (0, 0) => 0,
                (2, 2) | (1, 1) => 1,
                (2, 1) => 3,
                _ => 2,
            },
            _ => 2,
        };
        let mut logits = vec![-1.0f32; 4];
        logits[best] = 1.0;
        vec![Tensor::new("logits", &[1, 4], logits)]
    }

    #[test]
    fn a_head_that_reads_the_endings_gets_them_aligned_with_the_history() {
        use tether_skill_api::host::SelectorHandle;
        use tether_skill_api::testing::{build_selector, FakeHardware, FakeModel};
        let run_with = |manifest: &str| {
            let mut h = SelectorHandle::in_process(build_selector::<Learned>("").expect("config"));
            let mut hw = FakeHardware::default();
            hw.models = vec![FakeModel {
                name: "selector_head".into(),
                manifest: manifest.into(),
                run: outcome_head,
            }];
            let mut picks = Vec::new();
            let mut history: Vec<String> = Vec::new();
            let mut clip = 0;
            let endings = [
                Ending::Succeeded,
                Ending::Failed("not in".into()),
                Ending::Succeeded,
                Ending::Succeeded,
                Ending::Succeeded,
            ];
            for ending in endings {
                let pick = match h.decide(clip, 2, &history, 0.1, &mut hw).expect("decides") {
                    Decision::Run(n) => n,
                    other => panic!("{other:?}"),
                };
                h.observe_outcome(&pick, &ending);
                history.push(pick.clone());
                if pick == "go_next" {
                    clip += 1;
                    history.clear();
                }
                picks.push(pick);
            }
            picks
        };
        // pickup ok, route failed, route ok, go_next: the next clip starts with no endings.
        assert_eq!(
            run_with(MANIFEST_OUTCOMES),
            ["pickup", "route", "route", "go_next", "pickup"]
        );
        // A head without the input is not given one.
        assert_eq!(run_with(MANIFEST), ["perturb"; 5]);
    }

    #[test]
    fn a_missing_model_is_an_error_naming_it() {
        let e = tether_skill_api::testing::check_selector::<Learned>("model = \"my_head\"")
            .expect_err("no model");
        assert!(e.contains("my_head"), "{e}");
    }

    #[test]
    fn config_is_checked() {
        use tether_skill_api::testing::build_selector;
        assert!(build_selector::<Learned>("").is_ok());
        assert!(build_selector::<Learned>("decisions_per_clip = 0").is_err());
        assert!(build_selector::<Learned>("temperature = -1.0").is_err());
        assert!(build_selector::<Learned>("advance_confidence = 0.7").is_ok());
        assert!(build_selector::<Learned>("advance_confidence = 1.0").is_err());
        assert!(build_selector::<Learned>("advance_confidence = -0.1").is_err());
        assert!(
            build_selector::<Learned>("temprature = 1.0").is_err(),
            "unknown keys refused"
        );
    }
}
