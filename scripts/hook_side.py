#!/usr/bin/env python3
"""Whether a route run takes the hook's side where the demonstrations take it (docs/experiments.md,
session 33).

    python3 scripts/hook_side.py out/runs/hk_s0 data/route_hook

A hooked insertion (`tether collect route --hook always`) presses to one side of the slot axis,
then sweeps back past it at table height and draws. The side is decided while pressing, from
where the cord crosses the slot line, and the press's lateral labels are small (a slant of
the descent); the sweep's are large, and follow from where the gripper already is. For the
insertion demonstrations of DATA (not the recoveries) this prints, per phase (the press: from
the first step below 35 mm to the sweep; the sweep: lateral labels beyond 0.015 m/s below 12
mm), on the run's training and held-out episodes apart: the label's median lateral speed (in
the run's normalised units), the policy's, how often the policy's sign is the label's, and the
policy's median standard deviation. With --readout it also fits a linear classifier of the
side to the run's own encoder features at the first press step (five-fold cross-validation
over all insertions; the encoder has seen most of them, so this is an upper figure): whether
the features carry what the head does not use.
"""

from __future__ import annotations

import argparse
import io
import sys
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "training"))
from tether_train.data import action_scale_from_stats, episode_tables, read_info, split_episodes  # noqa: E402
from tether_train.train_route import load_policy  # noqa: E402

HOVER_BELOW = 0.035  # m: the press phase starts at the first step below this
LOW_BELOW = 0.012  # m: the sweep happens below this
SWEEP_FROM = 0.015  # m/s: a lateral label this large while low is the sweep
DRAW_FROM = 0.03  # m/s: a forward label this large is the draw


def phases(z: np.ndarray, action: np.ndarray):
    """(side, press rows, sweep rows) of one hooked insertion, or None if it has no sweep.
    The side (+1 or -1, gripper frame) is where the press goes, opposite to the sweep."""
    draw = np.flatnonzero(action[:, 0] > DRAW_FROM)
    if len(draw) == 0:
        return None
    before = np.arange(draw[0])
    low = before[z[before] < LOW_BELOW]
    sweep = low[np.abs(action[low, 1]) > SWEEP_FROM]
    hover = np.flatnonzero(z < HOVER_BELOW)
    if len(sweep) == 0 or len(hover) == 0 or hover[0] >= sweep[0]:
        return None
    side = -np.sign(action[sweep, 1].sum())
    return side, np.arange(hover[0], sweep[0]), sweep


def readout(features: np.ndarray, side: np.ndarray, folds: int = 5, decay: float = 1e-2) -> float:
    """Cross-validated accuracy of an L2-regularised logistic regression of the side."""
    x = torch.tensor(features, dtype=torch.float32)
    y = torch.tensor(side > 0, dtype=torch.float32)
    parts = np.array_split(np.random.default_rng(0).permutation(len(y)), folds)
    right = 0
    for k in range(folds):
        test = parts[k]
        train = np.concatenate([parts[j] for j in range(folds) if j != k])
        mu, sd = x[train].mean(0), x[train].std(0) + 1e-6
        a, b = (x[train] - mu) / sd, (x[test] - mu) / sd
        w = torch.zeros(x.shape[1], requires_grad=True)
        c = torch.zeros(1, requires_grad=True)
        opt = torch.optim.LBFGS([w, c], max_iter=200)

        def closure():
            opt.zero_grad()
            loss = F.binary_cross_entropy_with_logits(a @ w + c, y[train]) + decay * (w * w).sum()
            loss.backward()
            return loss

        opt.step(closure)
        right += int(((b @ w + c > 0).float() == y[test]).sum())
    return right / len(y)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", type=Path, help="a trained run's directory (route_policy.pt)")
    p.add_argument("data", type=Path, help="hooked route demonstrations (tether collect route --hook always)")
    p.add_argument("--readout", action="store_true", help="also fit a linear readout of the side to the encoder's features")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    policy, cfg, seed = load_policy(args.run)
    scale = np.asarray(action_scale_from_stats(args.data), dtype=np.float32)
    info = read_info(args.data)
    cols = [f"observation.images.{c}" for c in cfg.cameras]
    need = cols + ["observation.z", "action", "recovery", "train"] + (["observation.cord_from"] if cfg.cord_from else [])
    rows = {"press": [], "sweep": []}
    first_features, first_side = [], []
    episodes, trained_on = [], []
    for ep, _, t in episode_tables(args.data, info, need):
        # The episodes the run's split was drawn from: those with a step it could train on.
        train = np.asarray(t.column("train").to_pylist(), dtype=bool)
        if not cfg.recovery:
            train &= ~np.asarray(t.column("recovery").to_pylist(), dtype=bool)
        if train.any():
            trained_on.append(ep)
        if t.column("recovery")[0].as_py():
            continue
        z = np.asarray(t.column("observation.z").to_pylist(), dtype=np.float32)[:, None]
        if cfg.cord_from:  # the head's low-dimensional input: z, then the cord's direction
            z = np.hstack([z, np.asarray(t.column("observation.cord_from").to_pylist(), dtype=np.float32)])
        action = np.asarray(t.column("action").to_pylist(), dtype=np.float32)
        found = phases(z[:, 0], action)
        if found is None:
            continue
        side, press, sweep = found
        steps = np.concatenate([press, sweep])
        images = [torch.stack([torch.from_numpy(np.array(Image.open(io.BytesIO(t.column(c)[int(i)].as_py()["bytes"])).convert("RGB")))
                               for i in steps]).permute(0, 3, 1, 2).float() / 255.0 for c in cols]
        with torch.no_grad():
            features = policy.features(images)
            mean, log_std = policy.head.pick(*policy.head.components(features, torch.from_numpy(z[steps])))
        if args.readout:
            first_features.append(torch.cat([f[0] for f in features]).numpy())
            first_side.append(side)
        episodes.append(ep)
        for j, i in enumerate(steps):
            phase = "press" if j < len(press) else "sweep"
            rows[phase].append((ep, side, action[i, 1] / scale[1], float(torch.tanh(mean[j, 1])), float(log_std[j, 1].exp())))
    if not episodes:
        print(f"{args.data}: no hooked insertion found (collected with --hook always?)", file=sys.stderr)
        return 2
    trained_on = np.asarray(trained_on)
    _, val = split_episodes(trained_on, seed, 0.05)
    held_out = set(trained_on[val].tolist())
    print(f"{args.run} on {args.data}: {len(episodes)} hooked insertions ({sum(e in held_out for e in episodes)} held out)")
    for phase, r in rows.items():
        r = np.array(r)
        for name, keep in (("training", ~np.isin(r[:, 0], list(held_out))), ("held-out", np.isin(r[:, 0], list(held_out)))):
            s = r[keep]
            if len(s) == 0:
                continue
            label, pred, std = s[:, 2], s[:, 3], s[:, 4]
            sided = np.abs(label) > 0.05
            agree = np.mean(np.sign(pred[sided]) == np.sign(label[sided])) if sided.any() else float("nan")
            print(f"  {phase:5} {name:8} {len(s):5} steps: label |vy| {np.median(np.abs(label)):.3f}, policy |vy| {np.median(np.abs(pred)):.3f}, "
                  f"sign = label's {agree:.2f} ({int(sided.sum())} labels beyond 0.05), policy std {np.median(std):.3f}")
    if args.readout:
        side = np.array(first_side)
        acc = readout(np.stack(first_features), side)
        print(f"  linear readout of the side from the encoder at the first press step: {acc:.2f} (majority {max(np.mean(side > 0), np.mean(side < 0)):.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
