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
    /// What the selector wants to run.
    pub proposed: String,
    /// How the last primitive on this clip ended (`None` at the start of a clip).
    pub last_outcome: Option<Outcome>,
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

/// Both ends of the operator channel, as the scheduler holds them.
pub struct OperatorLink {
    /// Proposals go out here.
    pub proposals: Sender<Proposal>,
    /// Verdicts come back here.
    pub verdicts: Receiver<Verdict>,
}

/// Starts an operator at the terminal: each proposal is shown on stderr and answered on stdin
/// (empty line: accept; `o NAME`: override; `s`: stop). At the end of stdin every further
/// proposal is accepted.
pub fn terminal_operator() -> (OperatorLink, JoinHandle<()>) {
    spawn_operator(|p: &Proposal| {
        let last = p
            .last_outcome
            .as_ref()
            .map(|o| format!(" (last {o})"))
            .unwrap_or_default();
        eprint!("clip {} after {:?}{last}: selector proposes {:?} [enter: accept | o NAME: override | s: stop] ", p.clip, p.history, p.proposed);
        let mut line = String::new();
        match std::io::stdin().lock().read_line(&mut line) {
            Ok(0) | Err(_) => Verdict::Accept,
            Ok(_) => parse_verdict(&line),
        }
    })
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

/// Starts an operator thread that answers with `answer`: the same channel a person at the
/// terminal or an automated oracle uses.
pub fn spawn_operator(
    mut answer: impl FnMut(&Proposal) -> Verdict + Send + 'static,
) -> (OperatorLink, JoinHandle<()>) {
    let (ptx, prx) = crossbeam_channel::bounded::<Proposal>(1);
    let (vtx, vrx) = crossbeam_channel::bounded::<Verdict>(1);
    let handle = std::thread::spawn(move || {
        for p in prx {
            if vtx.send(answer(&p)).is_err() {
                break;
            }
        }
    });
    (
        OperatorLink {
            proposals: ptx,
            verdicts: vrx,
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
