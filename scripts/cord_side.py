#!/usr/bin/env python3
"""Does the way the cord comes in (`observation.cord_from`) say the side of the teacher's press?

    python3 scripts/cord_side.py data/route_cf

Per clip index, over the non-recovery insertions of a route dataset collected with the column
(session 34 on): the correlation between the y of `cord_from` (gripper frame) and the mean
lateral label while pressing (descending between 4 and 25 mm, training steps), and among the
presses with a lateral speed above 4 mm/s the share whose sign is the cord's side. Reads no
images (docs/experiments.md, "The way the cord comes in, from the clip layout").
"""

from __future__ import annotations

import argparse
import collections
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "training"))
from tether_train.data import episode_tables, read_info  # noqa: E402

COLUMNS = ["observation.clip_index", "observation.cord_from", "observation.z", "action", "train",
           "recovery"]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("data", type=Path)
    args = p.parse_args()
    info = read_info(args.data)
    by_clip = collections.defaultdict(list)
    for _, _, t in episode_tables(args.data, info, COLUMNS):
        c = {k: t.column(k).to_pylist() for k in COLUMNS}
        if c["recovery"][0]:
            continue
        z = np.asarray(c["observation.z"])
        a = np.asarray(c["action"])
        cord_y = np.asarray(c["observation.cord_from"])[:, 1]
        press = (a[:, 2] < -0.005) & (z < 0.025) & (z > 0.004) & np.asarray(c["train"])
        if press.any():
            by_clip[c["observation.clip_index"][0]].append((cord_y[press].mean(), a[press, 1].mean()))
    for k in sorted(by_clip):
        cy, vy = np.asarray(by_clip[k]).T
        big = np.abs(vy) > 0.004
        same = (np.sign(cy[big]) == np.sign(vy[big])).mean() if big.any() else float("nan")
        print(f"clip {k}: {len(cy)} insertions; correlation {np.corrcoef(cy, vy)[0, 1]:.2f}; "
              f"presses above 4 mm/s sideways {int(big.sum())}, on the cord's side {same:.2f}")


if __name__ == "__main__":
    main()
