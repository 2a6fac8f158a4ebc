"""Behaviour cloning of the route primitive: maximum likelihood of the demonstrated twist."""

from __future__ import annotations

import json
import logging
import math
import random
import shlex
import sys
import time
from pathlib import Path

import numpy as np
import torch

from . import checkpoint
from .augment import randaugment, randaugment_each
from .config import CONFIGS, RouteConfig
from .data import RouteData, action_scale_from_stats, load_route, split_episodes
from .export import export_route
from .models import RoutePolicy, mixture_log_prob, tanh_gaussian_log_prob, tanh_gaussian_log_prob_per_dim

log = logging.getLogger("tether_train")


def seed_everything(seed: int) -> None:
    """Seeds every generator training draws from (batches from a numpy generator of its own,
    RandAugment from torch's) and refuses kernels that are not deterministic, so that the same
    command, data and thread count give the same weights (tested)."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True)


# A trained run's PyTorch weights, config and seed (for diagnostics; the host reads the ONNX files).
POLICY_FILE = "route_policy.pt"


def load_policy(run: Path, image_size: tuple[int, int] = (128, 128)) -> tuple[RoutePolicy, RouteConfig, int]:
    """A trained run's policy from `run/route_policy.pt`, in eval mode, with its config and seed."""
    ck = torch.load(Path(run) / POLICY_FILE)
    saved = {k: tuple(v) if isinstance(v, list) else v for k, v in ck["config"].items()}
    cfg = CONFIGS[saved["name"]].with_overrides(**{k: v for k, v in saved.items() if k != "name"})
    policy = RoutePolicy(cfg, image_size)
    policy.load_state_dict(ck["state_dict"])
    return policy.eval(), cfg, ck["seed"]


class Batcher:
    """Draws training batches (with RandAugment when on) from the in-memory dataset."""

    def __init__(self, data: RouteData, idx: np.ndarray, cfg: RouteConfig, rng: np.random.Generator,
                 scale: tuple[float, ...]):
        self.data, self.idx, self.cfg, self.rng = data, idx, cfg, rng
        self.scale = np.asarray(scale, dtype=np.float32)
        # The head's low-dimensional input: z, then the cord's direction, the TCP in the
        # clip's frame and the presses so far where it reads them (RouteHead's order).
        self.low = np.concatenate([data.z] + ([data.cord_from] if cfg.cord_from else [])
                                  + ([data.tcp_in_clip] if cfg.tcp_in_clip else [])
                                  + ([data.presses] if cfg.presses else []), axis=1)
        self.pose_at = 1 + 2 * int(cfg.cord_from)
        self.augment = None
        if cfg.augment:
            self.augment = randaugment(cfg.randaugment_ops, cfg.randaugment_magnitude, cfg.augment_ops)

    def images(self, rows: np.ndarray, augment: bool) -> list[torch.Tensor]:
        out = []
        for cam in self.cfg.cameras:
            x = torch.from_numpy(self.data.images[cam][rows]).permute(0, 3, 1, 2).contiguous()  # uint8 NCHW
            if augment and self.augment is not None:
                x = randaugment_each(self.augment, x)
            out.append(x.float() / 255.0)
        return out

    def batch(self, rows: np.ndarray, augment: bool):
        low = self.low[rows]
        noise = np.asarray(self.cfg.tcp_in_clip_noise, dtype=np.float32)
        if augment and self.cfg.tcp_in_clip and noise.any():
            # Training batches only.
            low = low.copy()
            at = self.pose_at
            low[:, at:at + 3] += (self.rng.standard_normal((len(rows), 3)) * noise).astype(np.float32)
        z = torch.from_numpy(low)
        a = torch.from_numpy(np.clip(self.data.action[rows] / self.scale, -1.0, 1.0))
        return self.images(rows, augment), z, a

    def sample(self):
        rows = self.rng.choice(self.idx, size=min(self.cfg.batch, len(self.idx)), replace=len(self.idx) < self.cfg.batch)
        return self.batch(rows, augment=True)


def nll(policy, images, z, a, beta: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """The training loss (the mean negative log-likelihood, beta-weighted when beta > 0) and
    the plain mean negative log-likelihood (what the report shows)."""
    if getattr(policy, "head", None) is not None and policy.head.mixture > 1:
        return mixture_nll(*policy.components(images, z), a, beta)
    mean, log_std = policy(images, z)
    per_dim = tanh_gaussian_log_prob_per_dim(mean, log_std, a)
    plain = -per_dim.sum(dim=-1).mean()
    if beta == 0.0:
        return plain, plain
    weight = torch.exp(2.0 * beta * log_std).detach()
    return -(weight * per_dim).sum(dim=-1).mean(), plain


def mixture_nll(mean, log_std, logits, a, beta: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """`nll` for a mixture head (components (batch, K, 4)): the loss and the plain mean
    negative log-likelihood. The loss is one EM step per dimension: each component's
    log-density (beta-weighted as in `nll`) weighted by its responsibility for the label under
    equal weights, and the logits fitted to those responsibilities (cross-entropy); the
    responsibilities are not differentiated. Why not the plain mixture likelihood: on labels
    that go either way from one input (tests/test_route.py), the component that first fits the
    other dimensions took every label and the other died at 2 of 3 seeds with learned weights
    inside the responsibilities, at 1 of 4 with equal weights over the joint; with equal
    weights per dimension the two sides separated at 8 of 8."""
    per_dim = tanh_gaussian_log_prob_per_dim(mean, log_std, a[:, None, :])
    plain = -mixture_log_prob(mean, log_std, logits, a).mean()
    resp = torch.softmax(per_dim, dim=1).detach()
    weight = torch.exp(2.0 * beta * log_std).detach() if beta else 1.0
    fit = -(resp * weight * per_dim).sum(dim=(1, 2)).mean()
    choose = -(resp * torch.log_softmax(logits, dim=1)).sum(dim=(1, 2)).mean()
    return fit + choose, plain


def evaluate(policy, batcher: Batcher, rows: np.ndarray, chunk: int = 256) -> dict:
    """Validation NLL and the mean absolute error of the deterministic action tanh(mean) (of
    the most probable component, for a mixture head),
    overall, per action dimension, and near the table (z < 2 cm: the press and the draw); and
    per dimension the share of the labels' variance it explains (R^2: 0 for a policy that
    ignores what it sees, as a constant does)."""
    policy.eval()
    total, n = 0.0, 0
    errs, lows, labs = [], [], []
    with torch.no_grad():
        for s in range(0, len(rows), chunk):
            r = rows[s : s + chunk]
            images, z, a = batcher.batch(r, augment=False)
            components = policy.components(images, z)  # one encoder pass for both uses
            mean, log_std = policy.head.pick(*components)
            if policy.head.mixture > 1:
                total += float(-mixture_log_prob(*components, a).sum())
            else:
                total += float(-tanh_gaussian_log_prob(mean, log_std, a).sum())
            errs.append((torch.tanh(mean) - a).abs())
            labs.append(a)
            lows.append(z[:, 0] < LOW_Z)
            n += len(r)
    policy.train()
    if n == 0:
        return {"val_nll": 0.0, "val_action_mae": 0.0, "val_action_mae_per_dim": [0.0] * 4, "val_action_mae_low": 0.0,
                "val_action_r2_per_dim": [0.0] * 4}
    err = torch.cat(errs)
    labels = torch.cat(labs)
    low = torch.cat(lows)
    return {
        "val_nll": total / n,
        "val_action_mae": float(err.mean()),
        "val_action_mae_per_dim": [float(v) for v in err.mean(dim=0)],
        "val_action_mae_low": float(err[low].mean()) if bool(low.any()) else 0.0,
        "val_action_r2_per_dim": [float(v) for v in 1.0 - (err ** 2).mean(dim=0) / labels.var(dim=0, unbiased=False).clamp_min(1e-9)],
    }


# Height below which a step is "near the table" in the report (m).
LOW_Z = 0.02


def train_route(data_dir: Path, out: Path, cfg: RouteConfig, seed: int, threads: int | None = None,
                command: str | None = None, max_episodes: int | None = None, checkpoint_every: int | None = None,
                resume: bool = False, stop_after: int | None = None) -> dict:
    """Trains, exports `encoder.onnx` + `route_head.onnx` with manifests, writes the report.

    With `checkpoint_every`, the state is saved to `out/checkpoint.pt` that often; `resume`
    continues from it (the same weights as an uninterrupted run). `stop_after` ends the run
    after that step, checkpointed and not exported (`{"stopped_at": step}`), as a kill would."""
    if threads:
        torch.set_num_threads(threads)
    seed_everything(seed)
    t0 = time.time()
    data = load_route(data_dir, cfg.cameras, recovery=cfg.recovery, max_episodes=max_episodes,
                      cord_from=cfg.cord_from, tcp_in_clip=cfg.tcp_in_clip, presses=cfg.presses)
    log.info("loaded %d steps from %d episodes in %.1f s", len(data), data.episodes, time.time() - t0)
    if cfg.action_norm == "stats":
        scale = action_scale_from_stats(data_dir)
    elif cfg.action_norm == "fixed":
        scale = tuple(data.action_scale)
    else:
        raise ValueError(f"action_norm {cfg.action_norm!r}: use 'stats' or 'fixed'")
    clipped = (np.abs(data.action) >= np.asarray(scale, dtype=np.float32)).mean(axis=0)
    log.info("action scale %s (%s); labels at or past it: %s", [round(v, 4) for v in scale], cfg.action_norm,
             [f"{v:.1%}" for v in clipped])
    train_rows, val_rows = split_episodes(data.episode, seed, 0.05)
    rng = np.random.default_rng(seed)
    batcher = Batcher(data, train_rows, cfg, rng, scale)
    h, w = next(iter(data.images.values())).shape[1:3]
    policy = RoutePolicy(cfg, (h, w))
    opt = torch.optim.AdamW(policy.parameters(), lr=cfg.lr, betas=cfg.betas, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: 0.5 * (1 + math.cos(math.pi * min(s, cfg.steps) / cfg.steps)))
    history = {"step": [], "train_nll": [], "val_step": [], "val_nll": [], "val_action_mae": [],
               "val_action_mae_per_dim": [], "val_action_mae_low": [], "val_action_r2_per_dim": []}
    key = checkpoint.fingerprint(data_dir, config_json(cfg), seed, torch.get_num_threads(), max_episodes)
    run = checkpoint.Progress(out, key, policy, opt, sched, rng, history, cfg.steps, resume, log)
    history = run.history
    for step in run.steps():
        images, z, a = batcher.sample()
        loss, plain = nll(policy, images, z, a, cfg.nll_beta)
        if not torch.isfinite(loss):
            raise FloatingPointError(f"training diverged at step {step} (loss {float(loss)})")
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        run.add(float(plain.detach()))
        if step % cfg.eval_every == 0 or step == cfg.steps:
            history["step"].append(step)
            history["train_nll"].append(run.take_mean())
            if len(val_rows):
                v = evaluate(policy, batcher, val_rows)
                history["val_step"].append(step)
                history["val_nll"].append(v["val_nll"])
                history["val_action_mae"].append(v["val_action_mae"])
                history["val_action_mae_per_dim"].append(v["val_action_mae_per_dim"])
                history["val_action_mae_low"].append(v["val_action_mae_low"])
                history["val_action_r2_per_dim"].append(v["val_action_r2_per_dim"])
            val = ""
            if history["val_nll"]:
                r2 = " ".join(f"{v:.2f}" for v in history["val_action_r2_per_dim"][-1])
                val = f"val nll {history['val_nll'][-1]:.3f}, R^2 per dim (vx vy vz wz) {r2}"
            log.info("step %d/%d train nll %.3f %s (%.0f s)", step, cfg.steps, history["train_nll"][-1], val,
                     run.seconds())
        if run.after(step, checkpoint_every, stop_after):
            log.info("stopped after step %d; --resume continues", step)
            return {"stopped_at": step}
    train_seconds = run.seconds()
    command = command or "python -m tether_train " + " ".join(shlex.quote(a) for a in weight_args(sys.argv[1:]))
    files = export_route(policy, cfg, out, (h, w), scale, describe_dataset(data_dir, data), command)
    torch.save({"config": cfg.__dict__, "state_dict": policy.state_dict(), "seed": seed}, out / POLICY_FILE)
    report = {
        "config": config_json(cfg),
        "seed": seed,
        "dataset": str(data_dir),
        "episodes": data.episodes,
        "train_steps_rows": int(len(train_rows)),
        "val_rows": int(len(val_rows)),
        "recovery_rows": int(data.recovery.sum()),
        "action_scale": [float(v) for v in scale],
        "action_norm": cfg.action_norm,
        "labels_clipped_per_dim": [float(v) for v in clipped],
        "train_seconds": round(train_seconds, 1),
        "torch_threads": torch.get_num_threads(),
        "command": command,
        "optimizer": f"AdamW lr {cfg.lr} wd {cfg.weight_decay} betas {cfg.betas}, cosine decay over {cfg.steps} steps, batch {cfg.batch}",
        "history": history,
        "files": [f.name for f in files],
    }
    (out / "training_report.json").write_text(json.dumps(report, indent=2) + "\n")
    plot_report(history, out / "training_report.png", cfg)
    checkpoint.remove(out)
    return report


def weight_args(argv: list[str]) -> list[str]:
    """The command line without the options that do not change the weights (checkpointing, the
    feature cache)."""
    out, skip = [], False
    valued = ("--checkpoint-every", "--stop-after", "--feature-cache")
    for a in argv:
        if skip:
            skip = False
        elif a in ("--resume", "--no-feature-cache"):
            continue
        elif a in valued:
            skip = True
        elif not a.startswith(tuple(v + "=" for v in valued)):
            out.append(a)
    return out


def config_json(cfg: RouteConfig) -> dict:
    """The config as JSON values (tuples as lists)."""
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in cfg.__dict__.items()}


def describe_dataset(data_dir: Path, data: RouteData) -> str:
    """The dataset as the manifests name it: where it was read, the command that recorded it
    (from its `meta/info.json`) and what training used of it."""
    from .data import read_info

    info = read_info(Path(data_dir))
    command = info.get("tether", {}).get("command")
    used = f"{data.episodes} episodes, {len(data)} training steps{'' if data.recovery.any() else ', recovery dropped'}"
    return f"{data_dir}: {command} ({used})" if command else f"{data_dir} ({used})"


def plot_report(history: dict, path: Path, cfg: RouteConfig) -> None:
    """Loss curves as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
    ax[0].plot(history["step"], history["train_nll"], label="train")
    if history["val_nll"]:
        ax[0].plot(history["val_step"], history["val_nll"], label="validation")
    ax[0].set_xlabel("step")
    ax[0].set_ylabel("negative log-likelihood")
    ax[0].legend()
    ax[0].set_title(f"route, config {cfg.name}")
    if history["val_action_mae"]:
        ax[1].plot(history["val_step"], history["val_action_mae"], label="all steps")
        ax[1].plot(history["val_step"], history["val_action_mae_low"], label=f"z < {LOW_Z * 100:.0f} cm")
        ax[1].legend()
    ax[1].set_xlabel("step")
    ax[1].set_ylabel("validation |tanh(mean) - a| (normalised)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
