//! The Python interpreter the host asks for ONNX Runtime's library and runs the training
//! package (`training/`, `tether_train`) with.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The interpreter: `TETHER_PYTHON` if set, otherwise `python3` on the `PATH`.
pub fn interpreter() -> String {
    std::env::var("TETHER_PYTHON").unwrap_or_else(|_| "python3".into())
}

/// A command for the interpreter with the training package at `training_dir` importable.
pub fn with_training(training_dir: &Path) -> Command {
    let mut c = Command::new(interpreter());
    c.env("PYTHONPATH", training_dir);
    c
}

/// `python -m tether_train`, ready for its subcommand's arguments.
pub fn tether_train(training_dir: &Path) -> Command {
    let mut c = with_training(training_dir);
    c.args(["-m", "tether_train"]);
    c
}

/// Runs `python -m tether_train parity-fixture ARGS --out OUT` (a seeded random policy exported
/// beside its PyTorch outputs) and returns the path of its `fixture.json`.
pub fn parity_fixture(training_dir: &Path, args: &[&str], out: &Path) -> Result<PathBuf, String> {
    let run = tether_train(training_dir)
        .arg("parity-fixture")
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .map_err(|e| {
            format!(
                "cannot run {} (install Python 3 and training/requirements.txt: .ci/run does): {e}",
                interpreter()
            )
        })?;
    if !run.status.success() {
        return Err(format!(
            "parity-fixture failed (pip install -r training/requirements.txt?):\n{}",
            String::from_utf8_lossy(&run.stderr)
        ));
    }
    Ok(out.join("fixture.json"))
}
