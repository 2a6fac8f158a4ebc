"""A tiny dataset in the layout `tether collect` writes, built with pyarrow for the tests."""

from __future__ import annotations

import io
import json
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

CAMERAS = ["wrist45", "wrist225", "side"]


def _png(rng, size):
    buf = io.BytesIO()
    Image.fromarray(rng.integers(0, 256, (size, size, 3), dtype=np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def write_dataset(root: Path, episodes: int = 4, steps: int = 6, size: int = 32, drop: str | None = None,
                  seed: int = 0, cord_from: bool = False, tcp_in_clip: bool = False,
                  presses: bool = False) -> Path:
    """Writes `episodes` random episodes; `drop` leaves one column out of the data files;
    `cord_from` adds `observation.cord_from` (random unit vectors), `tcp_in_clip`
    `observation.tcp_in_clip` (random poses near a clip), `presses` `observation.presses`
    (counts 0-3)."""
    rng = np.random.default_rng(seed)
    (root / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
    (root / "data" / "chunk-000").mkdir(parents=True)
    image = {"dtype": "image", "shape": [size, size, 3], "names": ["height", "width", "channels"]}
    features = {f"observation.images.{c}": image for c in CAMERAS}
    features.update({
        "observation.z": {"dtype": "float32", "shape": [1]},
        "action": {"dtype": "float32", "shape": [4]},
        "train": {"dtype": "bool", "shape": [1]},
        "recovery": {"dtype": "bool", "shape": [1]},
        "episode_index": {"dtype": "int64", "shape": [1]},
    })
    if cord_from:
        features["observation.cord_from"] = {"dtype": "float32", "shape": [2], "names": ["x", "y"]}
    if tcp_in_clip:
        features["observation.tcp_in_clip"] = {"dtype": "float32", "shape": [3], "names": ["x", "y", "yaw"]}
    if presses:
        features["observation.presses"] = {"dtype": "int64", "shape": [1]}
    info = {"codebase_version": "v3.0", "fps": 5, "total_episodes": episodes, "features": features,
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
            "tether": {"action_scale": [0.08, 0.08, 0.08, 0.5]}}
    (root / "meta" / "info.json").write_text(json.dumps(info))
    all_actions = []
    for e in range(episodes):
        cols = {f"observation.images.{c}": [{"bytes": _png(rng, size), "path": None} for _ in range(steps)] for c in CAMERAS}
        cols["observation.z"] = rng.uniform(0.0, 0.1, steps).astype(np.float32)
        cols["action"] = [list(rng.uniform(-0.05, 0.05, 4).astype(np.float32)) for _ in range(steps)]
        all_actions.extend(cols["action"])
        rec = e % 2 == 1
        cols["train"] = [not (rec and t < 2) for t in range(steps)]
        cols["recovery"] = [rec] * steps
        cols["episode_index"] = [e] * steps
        if cord_from:
            angle = rng.uniform(-np.pi, np.pi, steps)
            cols["observation.cord_from"] = [[float(np.cos(a)), float(np.sin(a))] for a in angle]
        if tcp_in_clip:
            cols["observation.tcp_in_clip"] = [list(rng.normal(0.0, [0.03, 0.01, 0.2]).astype(np.float32))
                                               for _ in range(steps)]
        if presses:
            cols["observation.presses"] = [min(t // 2, 3) for t in range(steps)]
        if drop:
            cols.pop(drop)
        pq.write_table(pa.table(cols), root / "data" / "chunk-000" / f"file-{e:03d}.parquet")
    a = np.asarray(all_actions, dtype=np.float64)
    stats = {"action": {"mean": a.mean(0).tolist(), "std": a.std(0).tolist(), "min": a.min(0).tolist(),
                        "max": a.max(0).tolist(), "count": [len(a)]}}
    (root / "meta" / "stats.json").write_text(json.dumps(stats))
    pq.write_table(pa.table({"episode_index": list(range(episodes)), "data/chunk_index": [0] * episodes,
                             "data/file_index": list(range(episodes))}),
                   root / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    return root


@pytest.fixture
def tiny_dataset(tmp_path):
    return write_dataset(tmp_path / "ds")


VOCABULARY = ["pickup", "route", "perturb", "go_next"]
# The rule of the synthetic decisions: what follows the last primitive (token) of the history.
NEXT_AFTER = {0: 0, 1: 1, 2: 3, 3: 0, 4: 0}


def write_selector_dataset(root: Path, episodes: int = 6, decisions: int = 8, size: int = 32, seed: int = 0,
                           outcomes: bool = False, failed: tuple[int, ...] | None = None) -> Path:
    """Random images; each label follows from the last history token alone (`NEXT_AFTER`), so
    a head learns it from the history and cannot from the images. With `outcomes`, each history
    slot also has a random ending (observation.history_outcome: 1 succeeded, 2 not), and after a
    primitive that did not succeed the label is perturb. With `failed`, the episode metadata
    carries `tether/success` (false for those episodes), as a `--keep-failed` collection's."""
    rng = np.random.default_rng(seed)
    (root / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
    (root / "data" / "chunk-000").mkdir(parents=True)
    image = {"dtype": "image", "shape": [size, size, 3], "names": ["height", "width", "channels"]}
    features = {f"observation.images.{c}": image for c in CAMERAS}
    features.update({
        "observation.z": {"dtype": "float32", "shape": [1]},
        "observation.history": {"dtype": "float32", "shape": [6]},
        **({"observation.history_outcome": {"dtype": "float32", "shape": [6]}} if outcomes else {}),
        "action": {"dtype": "int64", "shape": [1]},
        "relabelled": {"dtype": "bool", "shape": [1]},
        "episode_index": {"dtype": "int64", "shape": [1]},
    })
    info = {"codebase_version": "v3.0", "fps": 5, "total_episodes": episodes, "features": features,
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
            "tether": {"kind": "selector_decisions", "vocabulary": VOCABULARY, "command": "synthetic"}}
    (root / "meta" / "info.json").write_text(json.dumps(info))
    for e in range(episodes):
        rows = []
        for _ in range(decisions):
            n = int(rng.integers(0, 7))
            hist = [0] * (6 - n) + [int(t) for t in rng.integers(1, 5, n)]
            ended = [0] * (6 - n) + [int(t) for t in rng.integers(1, 3, n)]
            label = NEXT_AFTER[hist[-1]]
            if outcomes and ended[-1] == 2:
                label = 2  # perturb after a primitive that did not succeed
            for relabelled in (True, False):
                rows.append((hist, label, relabelled, ended))
        cols = {f"observation.images.{c}": [{"bytes": _png(rng, size), "path": None} for _ in rows] for c in CAMERAS}
        cols["observation.z"] = rng.uniform(0.0, 0.1, len(rows)).astype(np.float32)
        cols["observation.history"] = [list(map(float, h)) for h, _, _, _ in rows]
        if outcomes:
            cols["observation.history_outcome"] = [list(map(float, o)) for _, _, _, o in rows]
        cols["action"] = [lab for _, lab, _, _ in rows]
        cols["relabelled"] = [r for _, _, r, _ in rows]
        cols["episode_index"] = [e] * len(rows)
        pq.write_table(pa.table(cols), root / "data" / "chunk-000" / f"file-{e:03d}.parquet")
    meta = {"episode_index": list(range(episodes)), "data/chunk_index": [0] * episodes,
            "data/file_index": list(range(episodes))}
    if failed is not None:
        meta["tether/success"] = [e not in failed for e in range(episodes)]
    pq.write_table(pa.table(meta), root / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    return root


@pytest.fixture(scope="session")
def tiny_encoder(tmp_path_factory):
    """A tiny route model directory (its encoder is what the selector reads)."""
    from tether_train.config import TINY
    from tether_train.train_route import train_route

    tmp = tmp_path_factory.mktemp("enc")
    out = tmp / "route"
    train_route(write_dataset(tmp / "ds"), out, TINY.with_overrides(steps=2, augment=False), seed=0, threads=1)
    return out
