//! The recorder and the operator: two threads beside the scheduler, fed through crossbeam
//! channels. The scheduler never blocks on disk; an operator (a person at the terminal, or an
//! oracle in tests) can accept, override or stop each decision.

use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::thread::JoinHandle;

use crossbeam_channel::{Receiver, Sender};
use serde::Serialize;

use crate::outcome::{EpisodeResult, Outcome};

/// What happened in an episode, one JSON line each.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum Event {
    /// The episode began.
    Start {
        /// Task name.
        task: String,
        /// Selector name.
        selector: String,
        /// Seed.
        seed: u64,
        /// Number of clips.
        clips: usize,
    },
    /// A decision: what the selector proposed and what ran.
    Decision {
        /// Current clip.
        clip: usize,
        /// History for this clip.
        history: Vec<String>,
        /// The selector's proposal.
        proposed: String,
        /// What was run (differs when the operator overrode it).
        chosen: String,
        /// `selector` or `operator`.
        by: &'static str,
    },
    /// One control tick of a primitive.
    Tick {
        /// Primitive.
        primitive: String,
        /// Tick index.
        tick: u32,
        /// TCP pose after the tick: x, y, z (m), yaw (rad).
        tcp: [f64; 4],
    },
    /// A primitive ended.
    Primitive {
        /// Name.
        name: String,
        /// Clip.
        clip: usize,
        /// Ticks.
        ticks: u32,
        /// Outcome.
        outcome: Outcome,
    },
    /// The verdict on each clip once the arm has stopped, by the backend (a simulator's
    /// truth) or by the operator (a real arm).
    Judged {
        /// Per clip, routed.
        routed: Vec<bool>,
        /// `backend` or `operator`.
        by: &'static str,
    },
    /// The episode ended.
    End {
        /// The record.
        result: EpisodeResult,
    },
}

/// Writes episodes as JSON lines into a directory on its own thread.
pub struct Recorder {
    sender: Option<Sender<Event>>,
    thread: Option<JoinHandle<Result<Vec<PathBuf>, String>>>,
}

impl Recorder {
    /// Starts the recorder thread writing into `dir`.
    pub fn start(dir: &Path) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let (tx, rx) = crossbeam_channel::unbounded::<Event>();
        let dir = dir.to_path_buf();
        let thread = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || write_loop(&dir, rx))?;
        Ok(Self {
            sender: Some(tx),
            thread: Some(thread),
        })
    }

    /// The channel the scheduler sends events on.
    pub fn sender(&self) -> Sender<Event> {
        self.sender.clone().expect("recorder running")
    }

    /// Closes the channel and waits for every file to be written; returns the files.
    pub fn finish(mut self) -> Result<Vec<PathBuf>, String> {
        drop(self.sender.take());
        match self.thread.take() {
            Some(t) => t
                .join()
                .map_err(|_| "recorder thread panicked".to_string())?,
            None => Ok(Vec::new()),
        }
    }
}

/// Episodes are written to `<name>.partial.jsonl` step by step (flushed per line, so a crash
/// loses nothing already sent) and renamed to `<name>.jsonl` once their `end` event is on disk.
/// One that never ends stays `.partial.jsonl`: kept, and marked incomplete by its name and
/// by a closing `incomplete` line when the channel closes early.
fn write_loop(dir: &Path, rx: Receiver<Event>) -> Result<Vec<PathBuf>, String> {
    let mut done = Vec::new();
    let mut current: Option<(std::fs::File, PathBuf, PathBuf)> = None;
    let err = |p: &Path, e: std::io::Error| format!("{}: {e}", p.display());
    for ev in rx {
        if let Event::Start {
            task,
            selector,
            seed,
            ..
        } = &ev
        {
            let stem = format!("{task}__{selector}__seed{seed}");
            let partial = dir.join(format!("{stem}.partial.jsonl"));
            let f = std::fs::File::create(&partial).map_err(|e| err(&partial, e))?;
            current = Some((f, partial, dir.join(format!("{stem}.jsonl"))));
        }
        let Some((f, partial, _)) = current.as_mut() else {
            continue;
        };
        let line = serde_json::to_string(&ev).map_err(|e| e.to_string())?;
        writeln!(f, "{line}")
            .and_then(|_| f.flush())
            .map_err(|e| err(partial, e))?;
        if matches!(ev, Event::End { .. }) {
            if let Some((f, partial, complete)) = current.take() {
                f.sync_all().map_err(|e| err(&partial, e))?;
                std::fs::rename(&partial, &complete).map_err(|e| err(&complete, e))?;
                done.push(complete);
            }
        }
    }
    if let Some((mut f, partial, _)) = current {
        let _ = writeln!(f, "{{\"event\":\"incomplete\"}}");
        done.push(partial);
    }
    Ok(done)
}

/// A decision put to the operator.
#[derive(Clone, Debug, PartialEq)]
pub struct Proposal {
    /// Current clip.
    pub clip: usize,
    /// History for this clip.
    pub history: Vec<String>,
    /// How each primitive of `history` ended, in the same order.
    pub outcomes: Vec<Outcome>,
    /// What the selector wants to run.
    pub proposed: String,
}

impl Proposal {
    /// How the last primitive on this clip ended (`None` at the start of a clip).
    pub fn last_outcome(&self) -> Option<&Outcome> {
        self.outcomes.last()
    }
}

/// The operator's answer.
#[derive(Clone, Debug, PartialEq)]
pub enum Verdict {
    /// Run what the selector proposed.
    Accept,
    /// Run this primitive instead (recorded as a correction for HG-DAgger).
    Override(String),
    /// End the episode now (e-stop).
    Stop,
}

/// What the scheduler puts to the operator.
#[derive(Clone, Debug, PartialEq)]
pub enum Question {
    /// A decision to accept, override or stop.
    Decide(Proposal),
    /// The episode is over and the backend cannot judge it (a real arm): which of its `clips`
    /// are routed?
    Judge {
        /// Clips in the task.
        clips: usize,
    },
    /// A trial of an evaluation is about to start on a backend that cannot lay out the cell
    /// itself (a real arm): is the cell laid out as the task says?
    Ready {
        /// The task.
        task: String,
        /// The selector of the trial.
        selector: String,
        /// The trial's seed.
        seed: u64,
    },
}

/// The operator's answer to a [`Question`].
#[derive(Clone, Debug, PartialEq)]
pub enum Answer {
    /// To [`Question::Decide`].
    Verdict(Verdict),
    /// To [`Question::Judge`]: per clip, routed or not; `None` when the operator declined.
    Routed(Option<Vec<bool>>),
    /// To [`Question::Ready`]: go (`true`) or end the evaluation (`false`).
    Ready(bool),
}

/// Both ends of the operator channel, as the scheduler holds them.
pub struct OperatorLink {
    /// Questions go out here.
    pub questions: Sender<Question>,
    /// Answers come back here, one per question.
    pub answers: Receiver<Answer>,
}

impl OperatorLink {
    /// The operator's verdict on `proposal`; `None` when the operator has gone (accept).
    pub fn decide(&self, proposal: Proposal) -> Option<Verdict> {
        match self.ask(Question::Decide(proposal))? {
            Answer::Verdict(v) => Some(v),
            _ => None,
        }
    }

    /// Whether the operator is ready for the trial of `task` with `selector` from `seed`;
    /// `false` when they end the evaluation or have gone.
    pub fn ready(&self, task: &str, selector: &str, seed: u64) -> bool {
        matches!(
            self.ask(Question::Ready {
                task: task.into(),
                selector: selector.into(),
                seed,
            }),
            Some(Answer::Ready(true))
        )
    }

    /// The operator's verdict on each of `clips` clips; `None` when they declined or have gone.
    pub fn judge(&self, clips: usize) -> Option<Vec<bool>> {
        match self.ask(Question::Judge { clips })? {
            Answer::Routed(Some(r)) if r.len() == clips => Some(r),
            _ => None,
        }
    }

    fn ask(&self, q: Question) -> Option<Answer> {
        self.questions.send(q).ok()?;
        self.answers.recv().ok()
    }
}

/// The operator's side of the channel: a person at the terminal, or an automated oracle.
pub trait Answers: Send + 'static {
    /// The verdict on a decision.
    fn decide(&mut self, proposal: &Proposal) -> Verdict;
    /// Per clip, routed or not, at the end of an episode the backend cannot judge; `None`
    /// leaves it unjudged.
    fn judge(&mut self, clips: usize) -> Option<Vec<bool>>;
    /// Whether the cell is laid out for the next trial of an evaluation (`false` ends it).
    fn ready(&mut self, task: &str, selector: &str, seed: u64) -> bool;
}

/// The operator at the terminal: questions on stderr, answers on stdin. Decisions are put to
/// them only when `decisions` is set (otherwise every proposal is accepted unasked); the
/// verdict at the end of an episode always is. At the end of stdin every further proposal is
/// accepted and the episode is left unjudged.
pub struct Terminal {
    /// Whether decisions are put to the operator.
    pub decisions: bool,
}

impl Answers for Terminal {
    fn decide(&mut self, p: &Proposal) -> Verdict {
        if !self.decisions {
            return Verdict::Accept;
        }
        let last = p
            .last_outcome()
            .map(|o| format!(" (last {o})"))
            .unwrap_or_default();
        eprint!("clip {} after {:?}{last}: selector proposes {:?} [enter: accept | o NAME: override | s: stop] ", p.clip, p.history, p.proposed);
        read_line().map_or(Verdict::Accept, |l| parse_verdict(&l))
    }

    fn ready(&mut self, task: &str, selector: &str, seed: u64) -> bool {
        eprint!("next trial: {task} with {selector} (seed {seed}): lay out the cell as the task file says, then enter [s: end the evaluation] ");
        read_line().is_some_and(|l| !matches!(l.trim(), "s" | "stop"))
    }

    fn judge(&mut self, clips: usize) -> Option<Vec<bool>> {
        loop {
            eprint!("episode over: is each of the {clips} clip(s) routed? one y or n per clip, first clip first (e.g. {}) [enter: leave unjudged] ", "y ".repeat(clips).trim_end());
            match parse_routed(&read_line()?, clips) {
                Ok(r) => return r,
                Err(e) => eprintln!("{e}"),
            }
        }
    }
}

/// One line from stdin; `None` at its end.
fn read_line() -> Option<String> {
    let mut line = String::new();
    match std::io::stdin().lock().read_line(&mut line) {
        Ok(0) | Err(_) => None,
        Ok(_) => Some(line),
    }
}

/// Starts an operator at the terminal (see [`Terminal`]).
pub fn terminal_operator(decisions: bool) -> (OperatorLink, JoinHandle<()>) {
    spawn_operator(Terminal { decisions })
}

/// Parses one line of operator input.
pub fn parse_verdict(line: &str) -> Verdict {
    let t = line.trim();
    if t == "s" || t == "stop" {
        Verdict::Stop
    } else if let Some(name) = t.strip_prefix("o ").or_else(|| t.strip_prefix("override ")) {
        Verdict::Override(name.trim().to_string())
    } else {
        Verdict::Accept
    }
}

/// Parses the operator's verdict on `clips` clips: one `y`/`n` (or `1`/`0`) per clip,
/// separated by spaces or commas or not at all; an empty line declines (`Ok(None)`).
pub fn parse_routed(line: &str, clips: usize) -> Result<Option<Vec<bool>>, String> {
    let marks: String = line
        .chars()
        .filter(|c| !c.is_whitespace() && *c != ',')
        .collect();
    if marks.is_empty() {
        return Ok(None);
    }
    let routed = marks
        .chars()
        .map(|c| match c.to_ascii_lowercase() {
            'y' | '1' => Ok(true),
            'n' | '0' => Ok(false),
            other => Err(format!("{other:?} is neither y nor n")),
        })
        .collect::<Result<Vec<_>, _>>()?;
    if routed.len() != clips {
        return Err(format!(
            "{} answer(s) for {clips} clip(s): give one y or n per clip",
            routed.len()
        ));
    }
    Ok(Some(routed))
}

/// Starts an operator thread that answers with `answers`: the same channel a person at the
/// terminal or an automated oracle uses.
pub fn spawn_operator(mut answers: impl Answers) -> (OperatorLink, JoinHandle<()>) {
    let (qtx, qrx) = crossbeam_channel::bounded::<Question>(1);
    let (atx, arx) = crossbeam_channel::bounded::<Answer>(1);
    let handle = std::thread::spawn(move || {
        for q in qrx {
            let a = match q {
                Question::Decide(p) => Answer::Verdict(answers.decide(&p)),
                Question::Judge { clips } => Answer::Routed(answers.judge(clips)),
                Question::Ready {
                    task,
                    selector,
                    seed,
                } => Answer::Ready(answers.ready(&task, &selector, seed)),
            };
            if atx.send(a).is_err() {
                break;
            }
        }
    });
    (
        OperatorLink {
            questions: qtx,
            answers: arx,
        },
        handle,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn operator_lines_parse() {
        assert_eq!(parse_verdict("\n"), Verdict::Accept);
        assert_eq!(
            parse_verdict("o perturb\n"),
            Verdict::Override("perturb".into())
        );
        assert_eq!(parse_verdict("s"), Verdict::Stop);
    }

    #[test]
    fn the_operators_verdict_on_each_clip_parses() {
        assert_eq!(
            parse_routed("y n y\n", 3),
            Ok(Some(vec![true, false, true]))
        );
        assert_eq!(parse_routed("Y,0,1", 3), Ok(Some(vec![true, false, true])));
        assert_eq!(parse_routed("yn", 2), Ok(Some(vec![true, false])));
        assert_eq!(parse_routed("  \n", 2), Ok(None));
        assert!(parse_routed("y", 2).is_err_and(|e| e.contains("1 answer(s) for 2 clip(s)")));
        assert!(parse_routed("y x", 2).is_err_and(|e| e.contains("'x'")));
    }

    /// An operator who answers from a script, as a test's oracle does.
    struct Scripted(Vec<Verdict>, Option<Vec<bool>>);
    impl Answers for Scripted {
        fn decide(&mut self, _: &Proposal) -> Verdict {
            if self.0.is_empty() {
                Verdict::Accept
            } else {
                self.0.remove(0)
            }
        }
        fn judge(&mut self, _: usize) -> Option<Vec<bool>> {
            self.1.clone()
        }
        fn ready(&mut self, _: &str, _: &str, seed: u64) -> bool {
            seed < 2
        }
    }

    #[test]
    fn the_link_carries_decisions_and_a_judgement_that_fits_the_clips() {
        let p = Proposal {
            clip: 0,
            history: vec![],
            outcomes: vec![],
            proposed: "route".into(),
        };
        let (link, h) = spawn_operator(Scripted(
            vec![Verdict::Override("pickup".into())],
            Some(vec![true, false]),
        ));
        assert_eq!(
            link.decide(p.clone()),
            Some(Verdict::Override("pickup".into()))
        );
        assert_eq!(link.decide(p), Some(Verdict::Accept));
        assert_eq!(link.judge(2), Some(vec![true, false]));
        assert_eq!(link.judge(3), None, "two answers do not judge three clips");
        assert!(link.ready("t", "learned", 1));
        assert!(!link.ready("t", "learned", 2));
        drop(link);
        h.join().expect("operator thread");
    }

    #[test]
    fn an_unfinished_episode_is_kept_and_marked_incomplete() {
        let dir = tempfile::tempdir().expect("temp");
        let rec = Recorder::start(dir.path()).expect("start");
        let tx = rec.sender();
        tx.send(Event::Start {
            task: "t".into(),
            selector: "s".into(),
            seed: 1,
            clips: 1,
        })
        .expect("send");
        tx.send(Event::Tick {
            primitive: "p".into(),
            tick: 0,
            tcp: [0.0; 4],
        })
        .expect("send");
        drop(tx);
        let files = rec.finish().expect("written");
        assert_eq!(files.len(), 1);
        assert!(files[0]
            .to_string_lossy()
            .ends_with("t__s__seed1.partial.jsonl"));
        let text = std::fs::read_to_string(&files[0]).expect("read");
        assert_eq!(text.lines().count(), 3, "start, tick, incomplete: {text}");
        assert!(text
            .lines()
            .last()
            .is_some_and(|l| l.contains("incomplete")));
    }
}
