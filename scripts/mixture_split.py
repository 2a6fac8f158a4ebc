#!/usr/bin/env python3
"""Whether a `--mixture K` route run keeps two sides apart (docs/experiments.md, sessions 31-32).

    python3 scripts/mixture_split.py out/runs/mix_s0 data/route_hook [--dim 1]

On the run's held-out episodes (the split training used), for one action dimension (1: the
lateral speed): how often two components point to opposite sides (each beyond 0.1 of the
normalised range), the median weight of the most probable one, and how often that one's sign
is the label's where the label is beyond 0.2. A mixture that has not split reads near 0, 0.5
and 0.5: the policy then averages, as one Gaussian does.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "training"))
from tether_train.data import action_scale_from_stats, load_route, split_episodes  # noqa: E402
from tether_train.train_route import Batcher, load_policy  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", type=Path, help="a trained run's directory (route_policy.pt)")
    p.add_argument("data", type=Path, help="the dataset it was trained on")
    p.add_argument("--dim", type=int, default=1, choices=range(4), help="action dimension (default 1, vy)")
    args = p.parse_args()
    policy, cfg, seed = load_policy(args.run)
    if cfg.mixture < 2:
        print(f"{args.run}: a one-Gaussian head (mixture {cfg.mixture}); nothing to split", file=sys.stderr)
        return 2
    data = load_route(args.data, cfg.cameras, recovery=cfg.recovery, cord_from=cfg.cord_from)
    if data.images[cfg.cameras[0]].shape[1:3] != (128, 128):
        policy, cfg, seed = load_policy(args.run, data.images[cfg.cameras[0]].shape[1:3])
    _, val = split_episodes(data.episode, seed, 0.05)
    batcher = Batcher(data, val, cfg, np.random.default_rng(0), action_scale_from_stats(args.data))
    images, z, a = batcher.batch(val, augment=False)
    d = args.dim
    with torch.no_grad():
        components = policy.components(images, z)
        mode = torch.tanh(policy.head.pick(*components)[0][:, d])
    mean, _, logits = components
    side = torch.tanh(mean[:, :, d])
    apart = ((side > 0.1).any(dim=1) & (side < -0.1).any(dim=1)).float().mean()
    weight = torch.softmax(logits[:, :, d], dim=1).max(dim=1).values.median()
    sided = a[:, d].abs() > 0.2
    agree = (torch.sign(mode[sided]) == torch.sign(a[sided, d])).float().mean()
    print(f"{args.run}: {len(val)} held-out steps, dimension {d}: components on opposite sides {apart:.2f}, "
          f"median top weight {weight:.2f}, chosen side = label's side {agree:.2f} ({int(sided.sum())} labels beyond 0.2)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
