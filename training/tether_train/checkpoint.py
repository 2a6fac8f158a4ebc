"""Checkpoints of a training run in progress, so that a run stopped at any moment (a closed
laptop, a session's end, a kill) continues where its last checkpoint was and ends with the
weights an uninterrupted run would have had (tested)."""

from __future__ import annotations

import hashlib
import json
import os
import random
from pathlib import Path

import numpy as np
import torch

# The file in a run's output directory; it is removed when the run has exported its models.
NAME = "checkpoint.pt"


class CheckpointError(Exception):
    """A checkpoint that does not belong to the run asked for (or cannot be read)."""


def fingerprint(data_dir: Path, cfg: dict, seed: int, threads: int, max_episodes: int | None) -> dict:
    """What decides a run's weights besides the code: the dataset's metadata, the config, the
    seed, the thread count (kernels reduce in a thread-count-dependent order) and the episode cap."""
    info = Path(data_dir) / "meta" / "info.json"
    stats = Path(data_dir) / "meta" / "stats.json"
    digest = hashlib.sha256()
    for f in (info, stats):
        digest.update(f.read_bytes() if f.is_file() else b"")
    return {
        "dataset": digest.hexdigest(),
        "config": json.loads(json.dumps(cfg)),
        "seed": seed,
        "threads": threads,
        "max_episodes": max_episodes,
    }


def save(out: Path, step: int, key: dict, policy, opt, sched, batch_rng: np.random.Generator, extra: dict) -> Path:
    """Writes the state after `step` atomically (a kill while writing leaves the previous one)."""
    state = {
        "step": step,
        "key": key,
        "policy": policy.state_dict(),
        "optimizer": opt.state_dict(),
        "scheduler": sched.state_dict(),
        "torch_rng": torch.get_rng_state(),
        "numpy_rng": np.random.get_state(),
        "python_rng": random.getstate(),
        "batch_rng": batch_rng.bit_generator.state,
        "extra": extra,
    }
    path = Path(out) / NAME
    tmp = path.with_suffix(".pt.partial")
    torch.save(state, tmp)
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def load(out: Path, key: dict) -> dict | None:
    """The checkpoint in `out` if there is one; refused, naming what differs, when it was written
    by a run with other data, config, seed or thread count."""
    path = Path(out) / NAME
    if not path.is_file():
        return None
    try:
        # Our own file, written by `save` (it holds generator states, not only tensors).
        state = torch.load(path, weights_only=False)
    except Exception as e:  # noqa: BLE001 - any unreadable file gets the same advice
        raise CheckpointError(f"{path}: cannot be read ({e}); delete it to train anew") from e
    theirs = state.get("key", {})
    differ = [k for k in key if theirs.get(k) != key[k]]
    if differ:
        detail = "; ".join(f"{k}: {theirs.get(k)!r} there, {key[k]!r} now" for k in differ if k != "dataset")
        if "dataset" in differ:
            detail = "the dataset's metadata changed" + ("; " + detail if detail else "")
        raise CheckpointError(f"{path} belongs to another run ({detail}); resume with the same command "
                              "and data, or use another --out")
    return state


def restore(state: dict, policy, opt, sched, batch_rng: np.random.Generator) -> int:
    """Puts the saved state back; returns the last step done."""
    policy.load_state_dict(state["policy"])
    opt.load_state_dict(state["optimizer"])
    sched.load_state_dict(state["scheduler"])
    torch.set_rng_state(state["torch_rng"])
    np.random.set_state(state["numpy_rng"])
    random.setstate(state["python_rng"])
    batch_rng.bit_generator.state = state["batch_rng"]
    return int(state["step"])


def remove(out: Path) -> None:
    """Deletes the checkpoint of a finished run."""
    (Path(out) / NAME).unlink(missing_ok=True)


class Progress:
    """A training loop's state: the steps left, the running mean of the loss, the history of
    what was logged, the time spent, and its checkpoints (restored from `out` when resuming)."""

    def __init__(self, out: Path, key: dict, model, opt, sched, batch_rng: np.random.Generator, history: dict,
                 steps: int, resume: bool, log=None):
        import time

        self._time = time.time
        self.out, self.key, self.model, self.opt, self.sched, self.rng = Path(out), key, model, opt, sched, batch_rng
        self.history, self.total = history, steps
        self.done, self.running, self.count, spent = 0, 0.0, 0, 0.0
        state = load(self.out, key) if resume else None
        if state is not None:
            self.done = restore(state, model, opt, sched, batch_rng)
            self.history, self.running, self.count, spent = (
                state["extra"][k] for k in ("history", "running", "count", "seconds"))
            if log is not None:
                log.info("resumed from %s at step %d/%d", self.out / NAME, self.done, steps)
        self.out.mkdir(parents=True, exist_ok=True)
        self.start = self._time() - spent

    def steps(self) -> range:
        """The steps still to run."""
        return range(self.done + 1, self.total + 1)

    def add(self, loss: float) -> None:
        """Counts one step's loss into the running mean."""
        self.running += loss
        self.count += 1

    def take_mean(self) -> float:
        """The mean loss since the last call (which starts a new one)."""
        mean = self.running / max(1, self.count)
        self.running, self.count = 0.0, 0
        return mean

    def seconds(self) -> float:
        """Training time so far, earlier sessions of a resumed run included."""
        return self._time() - self.start

    def save(self, step: int) -> None:
        """Checkpoints the state after `step`."""
        extra = {"history": self.history, "running": self.running, "count": self.count, "seconds": self.seconds()}
        save(self.out, step, self.key, self.model, self.opt, self.sched, self.rng, extra)

    def after(self, step: int, every: int | None, stop_after: int | None) -> bool:
        """Checkpoints after `step` when it is due; whether the run stops here (`stop_after`)."""
        last = step >= self.total
        if every and step % every == 0 and not last:
            self.save(step)
        if stop_after is not None and step >= stop_after and not last:
            self.save(step)
            return True
        return False
