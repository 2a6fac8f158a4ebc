"""Reading a tether dataset (LeRobot v3 layout, written by `tether collect`) with pyarrow."""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
from PIL import Image

# Default physical size of one normalised action unit (m/s, m/s, m/s, rad/s), used when a
# dataset does not say.
DEFAULT_ACTION_SCALE = (0.05, 0.05, 0.05, 0.5)
# Most presses `observation.presses` counts (skill_api's PRESSES_CAP).
PRESSES_CAP = 3


class DatasetError(Exception):
    """A dataset that cannot be used, with the file at fault in the message."""


@dataclass
class RouteData:
    """Route demonstrations in memory: one row per step the policy learns from."""

    images: dict[str, np.ndarray]  # camera -> uint8 [N, H, W, 3]
    z: np.ndarray  # float32 [N, 1]
    cord_from: np.ndarray | None  # float32 [N, 2], when asked for
    action: np.ndarray  # float32 [N, 4], physical units
    episode: np.ndarray  # int64 [N]
    recovery: np.ndarray  # bool [N]
    action_scale: tuple[float, ...]
    root: Path
    episodes: int
    tcp_in_clip: np.ndarray | None = None  # float32 [N, 3], when asked for
    presses: np.ndarray | None = None  # float32 [N, 1], when asked for

    def __len__(self) -> int:
        return len(self.z)


def read_info(root: Path) -> dict:
    """`meta/info.json`, checked for the fields the reader relies on."""
    path = root / "meta" / "info.json"
    if not path.is_file():
        raise DatasetError(f"{path}: missing; is {root} a dataset written by `tether collect`?")
    try:
        info = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise DatasetError(f"{path}: not valid JSON: {e}") from e
    for key in ("codebase_version", "features", "fps", "data_path", "total_episodes"):
        if key not in info:
            raise DatasetError(f"{path}: no {key!r} field")
    return info


# Per-dimension action scale from the dataset's statistics: this many root-mean-squares of the
# labels map to the edge of the policy's range (tanh's +-1), capped at the largest label.
STATS_SCALE_RMS = 3.0


def action_scale_from_stats(root: str | Path) -> tuple[float, ...]:
    """One scale per action dimension from `meta/stats.json`: `STATS_SCALE_RMS` times the
    labels' root mean square (about zero, because the policy's range is centred on zero), at
    most the largest label. A constant scale for all three speeds leaves a dimension whose
    labels are small (lateral speed, yaw rate) a sliver of the range, and little weight in the
    likelihood; per dimension, each fills it alike."""
    path = Path(root) / "meta" / "stats.json"
    if not path.is_file():
        raise DatasetError(f"{path}: missing; per-dimension action scales come from it (or train with --action-norm fixed)")
    try:
        a = json.loads(path.read_text())["action"]
        mean, std = np.asarray(a["mean"], dtype=np.float64), np.asarray(a["std"], dtype=np.float64)
        top = np.maximum(np.abs(np.asarray(a["min"], dtype=np.float64)), np.abs(np.asarray(a["max"], dtype=np.float64)))
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
        raise DatasetError(f"{path}: no usable action statistics (mean, std, min, max): {e}") from e
    if mean.shape != (4,) or std.shape != (4,) or top.shape != (4,):
        raise DatasetError(f"{path}: action statistics must have 4 entries each")
    rms = np.sqrt(mean ** 2 + std ** 2)
    scale = np.minimum(STATS_SCALE_RMS * rms, top)
    if not np.all(np.isfinite(scale)) or np.any(scale <= 0):
        raise DatasetError(f"{path}: action statistics give unusable scales {scale.tolist()}")
    return tuple(float(v) for v in scale)


def episode_files(root: Path, info: dict) -> list[tuple[int, Path]]:
    """(episode index, data file) of every complete episode, from `meta/episodes`."""
    ep_dir = root / "meta" / "episodes"
    files = sorted(ep_dir.glob("chunk-*/file-*.parquet"))
    if not files:
        raise DatasetError(f"{ep_dir}: no episode tables; the dataset holds no complete episode")
    out = []
    for f in files:
        t = pq.read_table(f)
        need = ["episode_index", "data/chunk_index", "data/file_index"]
        missing = [c for c in need if c not in t.column_names]
        if missing:
            raise DatasetError(f"{f}: missing column(s) {', '.join(missing)}")
        for ep, chunk, file in zip(*(t.column(c).to_pylist() for c in need)):
            path = root / info["data_path"].format(chunk_index=chunk, file_index=file)
            out.append((ep, path))
    return out


def episode_tables(root: Path, info: dict, need: list[str], max_episodes: int | None = None):
    """(episode index, data file, table) of every complete episode (at most `max_episodes`),
    after checking that the metadata declares and every file holds the columns `need`."""
    for c in need:
        if c not in info["features"]:
            raise DatasetError(f"{root / 'meta' / 'info.json'}: no feature {c!r} "
                               f"(it has {', '.join(sorted(info['features']))})")
    files = episode_files(root, info)
    if max_episodes is not None:
        files = files[:max_episodes]
    for ep, path in files:
        if not path.is_file():
            raise DatasetError(f"{path}: data file of episode {ep} is missing")
        t = pq.read_table(path)
        missing = [c for c in need if c not in t.column_names]
        if missing:
            raise DatasetError(f"{path}: missing column(s) {', '.join(missing)}")
        yield ep, path, t


def split_episodes(episode: np.ndarray, seed: int, fraction: float):
    """Training and held-out row indices, holding out whole episodes (neighbouring rows of one
    episode are near-duplicates): `fraction` of them, at least one when there are two."""
    eps = np.unique(episode)
    rng = np.random.default_rng(seed)
    rng.shuffle(eps)
    n_val = max(1, int(round(len(eps) * fraction))) if len(eps) > 1 else 0
    val = set(eps[:n_val].tolist())
    is_val = np.array([e in val for e in episode])
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)


def _decode(cell, path: Path, column: str) -> np.ndarray:
    data = cell["bytes"] if isinstance(cell, dict) else cell
    if data is None:
        raise DatasetError(f"{path}: column {column!r} holds an empty image")
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))


def load_route(root: str | Path, cameras: tuple[str, ...] | list[str], recovery: bool = True,
               max_episodes: int | None = None, cord_from: bool = False,
               tcp_in_clip: bool = False, presses: bool = False) -> RouteData:
    """Loads the steps marked for training from every complete episode under `root`.

    `recovery=False` drops the recovery demonstrations (the paper's ablation); `cord_from`
    also reads `observation.cord_from`, `tcp_in_clip` `observation.tcp_in_clip`, `presses`
    `observation.presses` (datasets collected before they were recorded lack them)."""
    root = Path(root)
    info = read_info(root)
    scale = tuple(info.get("tether", {}).get("action_scale", DEFAULT_ACTION_SCALE))
    image_cols = [f"observation.images.{c}" for c in cameras]
    need = image_cols + ["observation.z", "action", "train", "recovery", "episode_index"]
    if cord_from:
        if "observation.cord_from" not in info["features"]:
            raise DatasetError(f"{root / 'meta' / 'info.json'}: no feature 'observation.cord_from'; the dataset "
                               "was collected before it was recorded: collect it again, or train without --cord-from")
        need.append("observation.cord_from")
    if tcp_in_clip:
        if "observation.tcp_in_clip" not in info["features"]:
            raise DatasetError(f"{root / 'meta' / 'info.json'}: no feature 'observation.tcp_in_clip'; the dataset "
                               "was collected before it was recorded: collect it again, or train without --tcp-in-clip")
        need.append("observation.tcp_in_clip")
    if presses:
        if "observation.presses" not in info["features"]:
            raise DatasetError(f"{root / 'meta' / 'info.json'}: no feature 'observation.presses'; the dataset "
                               "was collected before it was recorded: collect it again, or train without --presses")
        need.append("observation.presses")
    images = {c: [] for c in cameras}
    zs, cords, poses, counts, actions, eps, recs = [], [], [], [], [], [], []
    episodes = 0
    for _, path, t in episode_tables(root, info, need, max_episodes):
        episodes += 1
        train = np.asarray(t.column("train").to_pylist(), dtype=bool)
        rec = np.asarray(t.column("recovery").to_pylist(), dtype=bool)
        if not recovery:
            train &= ~rec
        keep = np.flatnonzero(train)
        if len(keep) == 0:
            continue
        for cam, col in zip(cameras, image_cols):
            cells = t.column(col).to_pylist()
            images[cam].extend(_decode(cells[i], path, col) for i in keep)
        zs.append(np.asarray(t.column("observation.z").to_pylist(), dtype=np.float32)[keep])
        if cord_from:
            c = np.asarray(t.column("observation.cord_from").to_pylist(), dtype=np.float32)
            if c.ndim != 2 or c.shape[1] != 2 or not np.all(np.isfinite(c)):
                raise DatasetError(f"{path}: observation.cord_from must be finite and 2-D per step")
            cords.append(c[keep])
        if tcp_in_clip:
            q = np.asarray(t.column("observation.tcp_in_clip").to_pylist(), dtype=np.float32)
            if q.ndim != 2 or q.shape[1] != 3 or not np.all(np.isfinite(q)):
                raise DatasetError(f"{path}: observation.tcp_in_clip must be finite and 3-D per step")
            poses.append(q[keep])
        if presses:
            n = np.asarray(t.column("observation.presses").to_pylist(), dtype=np.float32)
            if n.ndim != 1 or not np.all((n >= 0) & (n <= PRESSES_CAP)):
                raise DatasetError(f"{path}: observation.presses must be one count of 0-{PRESSES_CAP} per step")
            counts.append(n[keep])
        actions.append(np.asarray(t.column("action").to_pylist(), dtype=np.float32)[keep])
        eps.append(np.asarray(t.column("episode_index").to_pylist(), dtype=np.int64)[keep])
        recs.append(rec[keep])
    if not zs:
        raise DatasetError(f"{root}: no training steps (every episode filtered out)")
    action = np.concatenate(actions)
    if action.ndim != 2 or action.shape[1] != 4:
        raise DatasetError(f"{root}: action must be 4-D per step, found shape {action.shape}")
    return RouteData(
        images={c: np.stack(v) for c, v in images.items()},
        z=np.concatenate(zs).reshape(-1, 1),
        cord_from=np.concatenate(cords) if cord_from else None,
        tcp_in_clip=np.concatenate(poses) if tcp_in_clip else None,
        presses=np.concatenate(counts).reshape(-1, 1) if presses else None,
        action=action,
        episode=np.concatenate(eps),
        recovery=np.concatenate(recs),
        action_scale=scale,
        root=root,
        episodes=episodes,
    )
