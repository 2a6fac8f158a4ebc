"""The high-level primitive selector: a head over a frozen image encoder, the primitive history
and z, trained by cross-entropy on the expert's decisions (`tether collect selector`)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import torch
from torch import nn

from . import checkpoint
from .augment import randaugment, randaugment_each
from .config import SelectorConfig
from .data import DatasetError, _decode, episode_tables, read_info, split_episodes
from .export import _export, write_manifest
from .train_route import seed_everything, weight_args

log = logging.getLogger("tether_train")

HISTORY = 6  # primitive tokens per decision (the paper's history length)


@dataclass
class SelectorData:
    """Decision rows in memory (relabelled frames included, flagged)."""

    images: dict[str, np.ndarray]  # camera -> uint8 [N, H, W, 3]
    z: np.ndarray  # float32 [N, 1]
    history: np.ndarray  # int64 [N, 6], right-aligned tokens, 0 = padding
    outcome: np.ndarray | None  # int64 [N, 6], how each ended: 1 succeeded, 2 not, 0 padding
    label: np.ndarray  # int64 [N], index into vocabulary
    relabelled: np.ndarray  # bool [N]
    episode: np.ndarray  # int64 [N]
    vocabulary: list[str]
    episodes: int

    def __len__(self) -> int:
        return len(self.label)


def load_selector(root: str | Path, cameras: tuple[str, ...] | list[str], outcomes: bool = False,
                  include_failed: bool = False) -> SelectorData:
    """Loads every decision row of every complete episode under `root`; with `outcomes`, also how
    each primitive of the history ended (datasets collected before it was recorded lack it). The
    episodes of a `--keep-failed` collection not routed through every clip (`tether/success`
    false) are left out unless `include_failed`."""
    root = Path(root)
    info = read_info(root)
    failed = failed_episodes(root)
    extra = info.get("tether", {})
    vocabulary = extra.get("vocabulary")
    if extra.get("kind") != "selector_decisions" or not vocabulary:
        raise DatasetError(f"{root / 'meta' / 'info.json'}: not a selector dataset (written by `tether collect "
                           f"selector`: tether.kind 'selector_decisions' with a vocabulary)")
    image_cols = [f"observation.images.{c}" for c in cameras]
    need = image_cols + ["observation.z", "observation.history", "action", "relabelled", "episode_index"]
    if outcomes:
        if "observation.history_outcome" not in info["features"]:
            raise DatasetError(f"{root / 'meta' / 'info.json'}: no feature 'observation.history_outcome'; the dataset "
                               "was collected before it was recorded: collect it again, or train without --outcomes")
        need.append("observation.history_outcome")
    images = {c: [] for c in cameras}
    cols = {k: [] for k in need[len(image_cols):]}
    episodes = 0
    for ep, path, t in episode_tables(root, info, need):
        if ep in failed and not include_failed:
            continue
        episodes += 1
        for cam, col in zip(cameras, image_cols):
            images[cam].extend(_decode(cell, path, col) for cell in t.column(col).to_pylist())
        for k in cols:
            cols[k].extend(t.column(k).to_pylist())
    if not cols["action"]:
        raise DatasetError(f"{root}: no decisions")
    history = np.asarray(cols["observation.history"], dtype=np.float32)
    if history.ndim != 2 or history.shape[1] != HISTORY:
        raise DatasetError(f"{root}: observation.history must hold {HISTORY} tokens per row, found shape {history.shape}")
    outcome = None
    if outcomes:
        outcome = np.asarray(cols["observation.history_outcome"], dtype=np.float32)
        if outcome.shape != history.shape or not np.isin(outcome, (0, 1, 2)).all():
            raise DatasetError(f"{root}: observation.history_outcome must hold {HISTORY} tokens of 0, 1 or 2 per row")
        outcome = outcome.astype(np.int64)
    label = np.asarray(cols["action"], dtype=np.int64)
    if label.min() < 0 or label.max() >= len(vocabulary):
        raise DatasetError(f"{root}: labels outside the vocabulary {vocabulary}")
    return SelectorData(
        images={c: np.stack(v) for c, v in images.items()},
        z=np.asarray(cols["observation.z"], dtype=np.float32).reshape(-1, 1),
        history=history.astype(np.int64),
        outcome=outcome,
        label=label,
        relabelled=np.asarray(cols["relabelled"], dtype=bool),
        episode=np.asarray(cols["episode_index"], dtype=np.int64),
        vocabulary=list(vocabulary),
        episodes=episodes,
    )


def failed_episodes(root: Path) -> set[int]:
    """Indices of the episodes whose metadata says they were not routed (`tether/success` false)."""
    out = set()
    for f in sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet")):
        t = pq.read_table(f)
        if "tether/success" in t.column_names:
            out.update(e for e, ok in zip(t.column("episode_index").to_pylist(), t.column("tether/success").to_pylist())
                       if ok is False)
    return out


class SelectorHead(nn.Module):
    """Features of each camera, the history tokens and z -> one logit per primitive."""

    def __init__(self, feat_dim: int | list[int], n_cameras: int, n_primitives: int, cfg: SelectorConfig):
        super().__init__()
        self.use_history = cfg.history
        self.use_outcomes = cfg.history and cfg.outcomes
        # One width for every camera, or one per camera (an own encoder's differs).
        width_in = sum(feat_dim) if isinstance(feat_dim, list) else feat_dim * n_cameras
        self.image = nn.Sequential(nn.Linear(width_in, cfg.hidden), nn.ReLU())
        width = cfg.hidden
        if self.use_history:
            # Token 0 is padding; the rest are the primitives, so n + 1 embeddings.
            self.embed = nn.Embedding(n_primitives + 1, cfg.embed_dim)
            per_slot = cfg.embed_dim
            if self.use_outcomes:
                # Padding, succeeded, did not: each slot's ending beside its primitive.
                self.outcome_embed = nn.Embedding(3, cfg.embed_dim)
                per_slot += cfg.embed_dim
            self.history = nn.Sequential(nn.Linear(HISTORY * per_slot, cfg.hidden), nn.ReLU())
            width += cfg.hidden
        self.z = nn.Linear(1, cfg.z_dim)
        self.mlp = nn.Sequential(nn.Linear(width + cfg.z_dim, cfg.hidden), nn.ReLU(), nn.Linear(cfg.hidden, n_primitives))

    def forward(self, features: list[torch.Tensor], history: torch.Tensor, z: torch.Tensor,
                outcome: torch.Tensor | None = None):
        parts = [self.image(torch.cat(list(features), dim=-1))]
        if self.use_history:
            # Tokens arrive as floats (the host's tensors are float32) and index the table.
            slots = self.embed(history.round().long())
            if self.use_outcomes:
                slots = torch.cat([slots, self.outcome_embed(outcome.round().long())], dim=-1)
            parts.append(self.history(slots.flatten(1)))
        parts.append(self.z(z))
        return self.mlp(torch.cat(parts, dim=-1))


class OwnEncoder(nn.Module):
    """A small CNN trained with the selector head on the pixels of its cameras (one set of
    weights for all of them, as the host batches one encoder's cameras): float NCHW in [0, 1]
    -> `out_dim` features. Exported as the `selector_encoder` the host runs beside the route's."""

    def __init__(self, out_dim: int):
        super().__init__()
        def block(i: int, o: int) -> list[nn.Module]:
            return [nn.Conv2d(i, o, 3, 2, 1), nn.BatchNorm2d(o), nn.ReLU()]
        # Five stride-2 stages take 128 px to 4 px; what the head needs is where the cord lies
        # against the clip in the view, not the route encoder's features of it.
        self.net = nn.Sequential(*block(3, 16), *block(16, 32), *block(32, 64), *block(64, 64), *block(64, 64),
                                 nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Linear(64, out_dim))
        self.out_dim = out_dim

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.net(image)


class SelectorModel(nn.Module):
    """The head and its own encoder (if any) as one module: frozen features of some cameras and
    the pixels of the own encoder's cameras -> logits. What a training run checkpoints."""

    def __init__(self, head: SelectorHead, own: OwnEncoder | None, cameras: tuple[str, ...],
                 own_cameras: tuple[str, ...]):
        super().__init__()
        self.head, self.own = head, own
        self.cameras, self.own_cameras = tuple(cameras), tuple(own_cameras)

    def features(self, frozen: list[torch.Tensor], pixels: list[torch.Tensor]) -> list[torch.Tensor]:
        """Every camera's features in the head's camera order."""
        own = iter(self.own(torch.cat(pixels)).split(len(pixels[0]))) if pixels else iter(())
        frozen_it = iter(frozen)
        return [next(own) if c in self.own_cameras else next(frozen_it) for c in self.cameras]

    def forward(self, frozen, pixels, history, z, outcome=None):
        return self.head(self.features(frozen, pixels), history, z, outcome)


def own_pixels(images: np.ndarray, augment) -> torch.Tensor:
    """uint8 NHWC images as the own encoder's float NCHW input, through `augment` (photometric
    RandAugment) when given."""
    x = torch.from_numpy(images).permute(0, 3, 1, 2).contiguous()
    if augment is not None:
        x = randaugment_each(augment, x)
    return x.float() / 255.0


class FrozenEncoder:
    """The encoder the host runs (`encoder.onnx` of a model directory, through ONNX Runtime),
    frozen: the head learns from exactly the features it will see on the blackboard."""

    def __init__(self, models: Path, threads: int | None):
        import tomllib

        import onnxruntime as ort

        onnx, toml = Path(models) / "encoder.onnx", Path(models) / "encoder.toml"
        if not onnx.is_file() or not toml.is_file():
            raise DatasetError(f"{models}: no encoder.onnx with encoder.toml (a directory written by "
                               "`python -m tether_train route`, one encoder shared by its cameras)")
        manifest = tomllib.loads(toml.read_text())
        image = manifest.get("image", {})
        self.size = (int(image.get("height", 128)), int(image.get("width", 128)))
        self.scale = float(image.get("scale", 1.0 / 255.0))
        self.mean = np.asarray(image.get("mean", [0.0] * 3), dtype=np.float32).reshape(1, 3, 1, 1)
        self.std = np.asarray(image.get("std", [1.0] * 3), dtype=np.float32).reshape(1, 3, 1, 1)
        self.out_dim = int(manifest["outputs"][0]["shape"][1])
        opts = ort.SessionOptions()
        if threads:
            opts.intra_op_num_threads = threads
            opts.inter_op_num_threads = 1
        self.session = ort.InferenceSession(str(onnx), opts, providers=["CPUExecutionProvider"])
        self.meta = {"dir": str(models), "file": "encoder.onnx", "sha256": hashlib.sha256(onnx.read_bytes()).hexdigest(),
                     "config": manifest.get("model", {}).get("config"), "image_size": list(self.size)}

    def __call__(self, images: torch.Tensor) -> torch.Tensor:
        """Features of uint8 NCHW images."""
        if tuple(images.shape[2:]) != self.size:
            raise DatasetError(f"images are {tuple(images.shape[2:])}, the encoder takes {self.size}")
        x = (images.numpy().astype(np.float32) * self.scale - self.mean) / self.std
        return torch.from_numpy(self.session.run(None, {"image": x})[0])


def feature_cache_dir() -> Path:
    """Where encoded features are kept between runs (`$XDG_CACHE_HOME/tether/selector-features`)."""
    import os

    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "tether" / "selector-features"


class Batcher:
    """Training batches: images through RandAugment (when on) and the frozen encoder.

    The features of every unaugmented image are encoded once (validation reads them); with
    `augment_variants` K > 0 so are K RandAugment variants of every image, and a training step
    draws among them instead of running the encoder. Both are kept on disk under `cache` keyed
    by the dataset, the encoder, the augmentation and the seed, so a second run on the same data
    (the no-history ablation) encodes nothing."""

    def __init__(self, data: SelectorData, encoder: FrozenEncoder, cfg: SelectorConfig, rng: np.random.Generator,
                 seed: int = 0, data_key: str = "", cache: Path | None = None):
        self.data, self.encoder, self.rng = data, encoder, rng
        self.own_cameras = tuple(c for c in cfg.cameras if c in cfg.own_encoder)
        # The frozen encoder encodes only the cameras the own encoder does not.
        cfg = dataclasses.replace(cfg, cameras=tuple(c for c in cfg.cameras if c not in cfg.own_encoder))
        self.cfg = cfg
        self.augment = None
        if cfg.augment:
            self.augment = randaugment(cfg.randaugment_ops, cfg.randaugment_magnitude)
        k = cfg.augment_variants if self.augment is not None else 0
        spec = {"dataset": data_key, "rows": len(data), "encoder": encoder.meta["sha256"], "cameras": list(cfg.cameras),
                "variants": k, "ops": cfg.randaugment_ops, "magnitude": cfg.randaugment_magnitude, "seed": seed}
        name = hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()[:20]
        path = (cache / f"{name}.npz") if cache is not None else None
        if path is not None and path.is_file():
            with np.load(path) as f:
                self.clean = {c: f[f"clean_{c}"] for c in cfg.cameras}
                self.variants = {c: f[f"variants_{c}"] for c in cfg.cameras} if k else None
            log.info("features of %d rows x %d cameras (%d augmented variants) from %s", len(data), len(cfg.cameras), k,
                     path)
            return
        t0 = time.time()
        self.clean = {c: self._encode(data.images[c], augment=False) for c in cfg.cameras}
        self.variants = None
        if k:
            # A generator of its own: the run's torch state is then the same whether the
            # variants were computed or read from the cache.
            with torch.random.fork_rng():
                torch.manual_seed(seed + 7919)
                self.variants = {}
                for c in cfg.cameras:
                    self.variants[c] = np.stack([self._encode(data.images[c], augment=True) for _ in range(k)])
                    log.info("encoded %d augmented variants of camera %s (%.0f s)", k, c, time.time() - t0)
        log.info("encoded %d rows x %d cameras, %d augmented variants each, in %.0f s", len(data), len(cfg.cameras), k,
                 time.time() - t0)
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(".tmp.npz")
            arrays = {f"clean_{c}": v for c, v in self.clean.items()}
            if self.variants:
                arrays.update({f"variants_{c}": v for c, v in self.variants.items()})
            np.savez(tmp, **arrays)
            tmp.replace(path)
            log.info("features cached in %s", path)

    def _encode(self, images: np.ndarray, augment: bool, chunk: int = 256) -> np.ndarray:
        out = []
        for s in range(0, len(images), chunk):
            x = torch.from_numpy(images[s : s + chunk]).permute(0, 3, 1, 2).contiguous()
            if augment:
                x = randaugment_each(self.augment, x)
            out.append(self.encoder(x).numpy())
        return np.concatenate(out).astype(np.float32)

    def features(self, rows: np.ndarray, augment: bool) -> list[torch.Tensor]:
        if not self.cfg.cameras:
            return []
        if not augment or self.augment is None:
            return [torch.from_numpy(self.clean[c][rows]) for c in self.cfg.cameras]
        if self.variants is not None:
            k = self.cfg.augment_variants
            return [torch.from_numpy(self.variants[c][self.rng.integers(0, k, len(rows)), rows]) for c in self.cfg.cameras]
        batches = []
        for cam in self.cfg.cameras:
            x = torch.from_numpy(self.data.images[cam][rows]).permute(0, 3, 1, 2).contiguous()
            batches.append(randaugment_each(self.augment, x))
        # One encoder call for every camera, as the host batches them.
        return list(self.encoder(torch.cat(batches, dim=0)).split(len(rows), dim=0))

    def pixels(self, rows: np.ndarray, augment: bool) -> list[torch.Tensor]:
        """The own encoder's input images of `rows`, one batch per camera."""
        aug = self.augment if augment else None
        return [own_pixels(self.data.images[c][rows], aug) for c in self.own_cameras]

    def batch(self, rows: np.ndarray, augment: bool):
        """Frozen features, own-encoder pixels, history, z, label and (None unless loaded) the
        history's endings of `rows`."""
        d = self.data
        outcome = None if d.outcome is None else torch.from_numpy(d.outcome[rows].astype(np.float32))
        return (self.features(rows, augment), self.pixels(rows, augment),
                torch.from_numpy(d.history[rows].astype(np.float32)),
                torch.from_numpy(d.z[rows]), torch.from_numpy(d.label[rows]), outcome)

    def sample(self, idx: np.ndarray):
        rows = self.rng.choice(idx, size=min(self.cfg.batch, len(idx)), replace=len(idx) < self.cfg.batch)
        return self.batch(rows, augment=True)


def evaluate(head: SelectorModel, batcher: Batcher, rows: np.ndarray, n_classes: int, chunk: int = 256) -> dict:
    """Validation loss and accuracy over every row and over the decisions alone, accuracy per
    primitive and the confusion matrix (rows: label, columns: prediction) of the decisions."""
    head.eval()
    total, n = 0.0, 0
    preds, labels, flags = [], [], []
    with torch.no_grad():
        for s in range(0, len(rows), chunk):
            r = rows[s : s + chunk]
            f, px, h, z, y, o = batcher.batch(r, augment=False)
            logits = head(f, px, h, z, o)
            total += float(nn.functional.cross_entropy(logits, y, reduction="sum"))
            preds.append(logits.argmax(-1))
            labels.append(y)
            flags.append(torch.from_numpy(batcher.data.relabelled[r]))
            n += len(r)
    head.train()
    if n == 0:
        return {"val_loss": 0.0, "val_accuracy": 0.0, "val_decision_accuracy": 0.0,
                "val_accuracy_per_primitive": [0.0] * n_classes, "confusion": [[0] * n_classes for _ in range(n_classes)]}
    p, y, relab = torch.cat(preds), torch.cat(labels), torch.cat(flags)
    dec = ~relab
    conf = torch.zeros(n_classes, n_classes, dtype=torch.int64)
    for a, b in zip(y[dec].tolist(), p[dec].tolist()):
        conf[a, b] += 1
    per = [float(conf[k, k]) / max(1, int(conf[k].sum())) for k in range(n_classes)]
    return {"val_loss": total / n, "val_accuracy": float((p == y).float().mean()),
            "val_decision_accuracy": float((p[dec] == y[dec]).float().mean()) if bool(dec.any()) else 0.0,
            "val_accuracy_per_primitive": per, "confusion": conf.tolist()}


def train_selector(data_dir: Path, encoder_dir: Path, out: Path, cfg: SelectorConfig, seed: int,
                   threads: int | None = None, command: str | None = None, checkpoint_every: int | None = None,
                   resume: bool = False, stop_after: int | None = None, cache: Path | None = None) -> dict:
    """Trains the selector head on a frozen encoder; exports `selector_head.onnx` with its
    manifest and writes the training report. Checkpoints as `train_route` does."""
    if threads:
        torch.set_num_threads(threads)
    seed_everything(seed)
    t0 = time.time()
    unknown = [c for c in cfg.own_encoder if c not in cfg.cameras]
    if unknown:
        raise DatasetError(f"--own-encoder {','.join(unknown)}: the head reads only {', '.join(cfg.cameras)}")
    encoder = FrozenEncoder(encoder_dir, threads)
    enc_meta = encoder.meta
    data = load_selector(data_dir, cfg.cameras, outcomes=cfg.history and cfg.outcomes,
                         include_failed=cfg.include_failed)
    log.info("loaded %d rows (%d decisions) from %d episodes in %.1f s", len(data), int((~data.relabelled).sum()),
             data.episodes, time.time() - t0)
    n_classes = len(data.vocabulary)
    train_rows, val_rows = split_episodes(data.episode, seed, cfg.val_fraction)
    rng = np.random.default_rng(seed)
    data_key = checkpoint.fingerprint(data_dir, {}, 0, 0, None)["dataset"]
    batcher = Batcher(data, encoder, cfg, rng, seed=seed, data_key=data_key, cache=cache)
    dims = [cfg.own_dim if c in cfg.own_encoder else encoder.out_dim for c in cfg.cameras]
    own = OwnEncoder(cfg.own_dim) if cfg.own_encoder else None
    model = SelectorModel(SelectorHead(dims, len(cfg.cameras), n_classes, cfg), own, cfg.cameras, cfg.own_encoder)
    head = model.head
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, betas=cfg.betas, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: 0.5 * (1 + math.cos(math.pi * min(s, cfg.steps) / cfg.steps)))
    history = {"step": [], "train_loss": [], "val_step": [], "val_loss": [], "val_accuracy": [],
               "val_decision_accuracy": [], "val_accuracy_per_primitive": [], "confusion": []}
    cfg_json = {k: (list(v) if isinstance(v, tuple) else v) for k, v in cfg.__dict__.items()}
    key = checkpoint.fingerprint(data_dir, {**cfg_json, "encoder": enc_meta["sha256"]}, seed, torch.get_num_threads(), None)
    run = checkpoint.Progress(out, key, model, opt, sched, rng, history, cfg.steps, resume, log)
    history = run.history
    for step in run.steps():
        f, px, h, z, y, o = batcher.sample(train_rows)
        loss = nn.functional.cross_entropy(model(f, px, h, z, o), y)
        if not torch.isfinite(loss):
            raise FloatingPointError(f"training diverged at step {step} (loss {float(loss)})")
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        run.add(float(loss.detach()))
        if step % cfg.eval_every == 0 or step == cfg.steps:
            history["step"].append(step)
            history["train_loss"].append(run.take_mean())
            val = ""
            if len(val_rows):
                v = evaluate(model, batcher, val_rows, n_classes)
                history["val_step"].append(step)
                for k in ("val_loss", "val_accuracy", "val_decision_accuracy", "val_accuracy_per_primitive", "confusion"):
                    history[k].append(v[k])
                per = " ".join(f"{n} {a:.2f}" for n, a in zip(data.vocabulary, v["val_accuracy_per_primitive"]))
                val = f"val loss {v['val_loss']:.3f}, accuracy {v['val_accuracy']:.3f} (decisions {v['val_decision_accuracy']:.3f}; {per})"
            log.info("step %d/%d train loss %.3f %s (%.0f s)", step, cfg.steps, history["train_loss"][-1], val,
                     run.seconds())
        if run.after(step, checkpoint_every, stop_after):
            log.info("stopped after step %d; --resume continues", step)
            return {"stopped_at": step}
    train_seconds = run.seconds()
    command = command or "python -m tether_train " + " ".join(shlex.quote(a) for a in weight_args(sys.argv[1:]))
    info = read_info(Path(data_dir))
    dataset = f"{data_dir}: {info.get('tether', {}).get('command')} ({data.episodes} episodes, {len(data)} rows)"
    files = export_selector(head, cfg, out, dims, data.vocabulary, enc_meta, dataset, command, own=own)
    files += assemble_models(Path(encoder_dir), out, [c for c in cfg.cameras if c not in cfg.own_encoder])
    torch.save({"config": cfg_json, "state_dict": head.state_dict(), "seed": seed, "encoder": enc_meta,
                **({"own_encoder": own.state_dict()} if own is not None else {})},
               out / "selector_head.pt")
    report = {
        "config": cfg_json,
        "seed": seed,
        "dataset": str(data_dir),
        "encoder": enc_meta,
        "episodes": data.episodes,
        "vocabulary": data.vocabulary,
        "train_rows": int(len(train_rows)),
        "val_rows": int(len(val_rows)),
        "label_counts": [int((data.label[~data.relabelled] == k).sum()) for k in range(n_classes)],
        "train_seconds": round(train_seconds, 1),
        "torch_threads": torch.get_num_threads(),
        "command": command,
        "optimizer": f"AdamW lr {cfg.lr} wd {cfg.weight_decay} betas {cfg.betas}, cosine decay over {cfg.steps} steps, batch {cfg.batch}",
        "history": history,
        "files": [f.name for f in files],
    }
    (out / "selector_report.json").write_text(json.dumps(report, indent=2) + "\n")
    plot_report(history, data.vocabulary, out / "selector_report.png", cfg)
    checkpoint.remove(out)
    return report


class _SelectorGraph(nn.Module):
    """The head with one named argument per camera, then history, z and (when the head reads
    them) the history's endings, for export."""

    def __init__(self, head: SelectorHead, n_cameras: int):
        super().__init__()
        self.head, self.n = head, n_cameras

    def forward(self, *args):
        outcome = args[self.n + 2] if self.head.use_outcomes else None
        return self.head(list(args[: self.n]), args[self.n], args[self.n + 1], outcome)


OWN_ENCODER = "selector_encoder"


def export_selector(head: SelectorHead, cfg: SelectorConfig, out: Path, feat_dim: int | list[int], vocabulary: list[str],
                    encoder: dict, dataset: str, command: str, version: int = 1,
                    own: OwnEncoder | None = None) -> list[Path]:
    """Exports `selector_head.onnx` and its manifest into `out`, and with `own` the encoder
    trained with it (`selector_encoder.onnx`, for the cameras of `cfg.own_encoder`)."""
    head = head.eval().cpu()
    cams = list(cfg.cameras)
    dims = feat_dim if isinstance(feat_dim, list) else [feat_dim] * len(cams)
    files = []
    own_meta = {}
    if own is not None:
        own = own.eval().cpu()
        size = encoder.get("image_size") or [128, 128]
        path = out / f"{OWN_ENCODER}.onnx"
        with torch.no_grad():
            _export(own, (torch.rand(2, 3, *size),), path, ["image"], ["features"])
        write_manifest(
            out / f"{OWN_ENCODER}.toml",
            {"name": OWN_ENCODER, "kind": "encoder", "file": path.name, "version": version, "dataset": dataset,
             "trained_with": command, "config": cfg.name},
            [("image", [-1, 3, *size])],
            [("features", [-1, own.out_dim])],
            {"image": {"cameras": [c for c in cams if c in cfg.own_encoder], "height": size[0], "width": size[1],
                       "scale": 1.0 / 255.0, "mean": [0.0, 0.0, 0.0], "std": [1.0, 1.0, 1.0]}},
        )
        files += [path, out / f"{OWN_ENCODER}.toml"]
        own_meta = {"own_encoder": OWN_ENCODER, "own_encoder_sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
    feats = tuple(torch.randn(2, d) for d in dims)
    hist = torch.tensor([[0, 0, 0, 0, 1, 2], [1, 2, 2, 3, 1, 2]], dtype=torch.float32)
    args, names = feats + (hist, torch.rand(2, 1) * 0.1), [f"features_{c}" for c in cams] + ["history", "z"]
    inputs = [(f"features_{c}", [-1, d]) for c, d in zip(cams, dims)] + [("history", [-1, HISTORY]), ("z", [-1, 1])]
    if head.use_outcomes:
        args += (torch.tensor([[0, 0, 0, 0, 1, 2], [2, 1, 2, 2, 1, 1]], dtype=torch.float32),)
        names.append("history_outcome")
        inputs.append(("history_outcome", [-1, HISTORY]))
    with torch.no_grad():
        _export(_SelectorGraph(head, len(cams)).eval(), args, out / "selector_head.onnx", names, ["logits"],
                varargs=True)
    write_manifest(
        out / "selector_head.toml",
        {"name": "selector_head", "kind": "selector_head", "file": "selector_head.onnx", "version": version,
         "dataset": dataset, "trained_with": command, "config": cfg.name},
        inputs,
        [("logits", [-1, len(vocabulary)])],
        {"head": {"encoder": [OWN_ENCODER if c in cfg.own_encoder else "encoder" for c in cams] if own_meta
                  else "encoder", "cameras": cams},
         "selector": {"vocabulary": vocabulary, "history_length": HISTORY, "history_uses": cfg.history,
                      "tokens": "vocabulary index + 1, right-aligned, 0 = padding",
                      **({"outcome_tokens": "how each history slot's primitive ended: 1 = succeeded, 2 = did not, "
                                            "0 = padding"} if head.use_outcomes else {}),
                      "encoder_sha256": encoder["sha256"], "encoder_dir": encoder["dir"], **own_meta}},
    )
    return files + [out / "selector_head.onnx", out / "selector_head.toml"]


def assemble_models(encoder_dir: Path, out: Path, cameras: list[str]) -> list[Path]:
    """Makes `out` a models directory the learned hierarchy runs from: the encoder (the same
    graph, its manifest listing every camera either head reads, so the host encodes them all)
    and the route head of `encoder_dir` beside the selector head."""
    import shutil
    import tomllib

    import tomli_w

    written = []
    if Path(encoder_dir).resolve() != Path(out).resolve():
        for name in ("encoder.onnx", "route_head.onnx", "route_head.toml"):
            src = Path(encoder_dir) / name
            if src.is_file():
                shutil.copyfile(src, out / name)
                written.append(out / name)
    manifest = tomllib.loads((Path(encoder_dir) / "encoder.toml").read_text())
    have = list(manifest["image"]["cameras"])
    manifest["image"]["cameras"] = have + [c for c in cameras if c not in have]
    header = "# Written by tether_train; read by the tether host (inference/src/manifest.rs).\n"
    tmp = out / "encoder.toml.tmp"
    tmp.write_text(header + tomli_w.dumps(manifest))
    tmp.replace(out / "encoder.toml")
    return written + [out / "encoder.toml"]


def plot_report(history: dict, vocabulary: list[str], path: Path, cfg: SelectorConfig) -> None:
    """Loss and accuracy curves and the last confusion matrix, as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8))
    ax[0].plot(history["step"], history["train_loss"], ".-", label="train")
    if history["val_loss"]:
        ax[0].plot(history["val_step"], history["val_loss"], ".-", label="validation")
    ax[0].set_xlabel("step")
    ax[0].set_ylabel("cross-entropy")
    ax[0].legend()
    ax[0].set_title(f"selector, config {cfg.name}{'' if cfg.history else ', no history'}")
    if history["val_accuracy"]:
        ax[1].plot(history["val_step"], history["val_decision_accuracy"], ".-", label="decisions")
        for name, acc in zip(vocabulary, zip(*history["val_accuracy_per_primitive"])):
            ax[1].plot(history["val_step"], acc, label=name, alpha=0.6)
        ax[1].set_ylim(0, 1.05)
        ax[1].legend(fontsize=7)
        conf = np.asarray(history["confusion"][-1])
        ax[2].imshow(conf, cmap="Blues")
        for i in range(conf.shape[0]):
            for j in range(conf.shape[1]):
                ax[2].text(j, i, str(conf[i, j]), ha="center", va="center", fontsize=8)
        ax[2].set_xticks(range(len(vocabulary)), vocabulary, rotation=30, fontsize=8)
        ax[2].set_yticks(range(len(vocabulary)), vocabulary, fontsize=8)
        ax[2].set_xlabel("predicted")
        ax[2].set_ylabel("expert")
        ax[2].set_title("validation decisions")
    ax[1].set_xlabel("step")
    ax[1].set_ylabel("validation accuracy")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
