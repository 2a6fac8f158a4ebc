#!/usr/bin/env python3
"""Summarises `entry_probe` runs made with TRACE=1 (docs/experiments.md, sessions 25-27).

    python3 scripts/probe_summary.py out/probe/k2_route [out/probe/k2_flat_s0 ...] \
        [--teacher out/probe/k2_teacher]

Each argument is a prefix: PREFIX.csv is the probe's stdout, PREFIX.trace its stderr. Per run it
prints the staged scenes, the successes, how many of them ranged >= 8 mm sideways while low (a
hook), the failures at the 50-tick budget and the presses of each failure. With --teacher (a
probe run without MODELS on the same seeds), it also compares each run's first press with the
teacher's, scene by scene: where the TCP is (clip frame, mm) when it first descends below 6 mm
after being above 2 cm. The correlation and slope of the run's lateral aim against the
teacher's say whether the policy aims where the teacher does or only near the slot axis.
Per run it also prints where each press lands along the slot (the first, second, ... of a
scene) and how a retry moves from the press before it, and where each scene's first draw
begins (the first tick below 2 cm from which the TCP moves more than 4 mm along the slot), x
and height (docs/experiments.md, session 39).
"""

from __future__ import annotations

import argparse
import collections
import csv
import statistics

import numpy as np


def outcomes(prefix: str) -> dict[str, dict]:
    """The probe's rows of staged scenes, by seed."""
    with open(f"{prefix}.csv") as f:
        return {r["seed"]: r for r in csv.DictReader(f) if r.get("success") in ("0", "1")}


def trace_ticks(prefix: str) -> dict[str, list[tuple[int, float, float, float]]]:
    """Seed -> (tick, x, y, z) of every TRACE line of PREFIX.trace (TCP in mm, clip frame)."""
    ticks = collections.defaultdict(list)
    with open(f"{prefix}.trace") as f:
        for line in f:
            p = line.split()
            # TRACE seed t at x y z moved dx dy dz yaw a
            if len(p) >= 7 and p[0] == "TRACE":
                ticks[p[1]].append((int(p[2]), float(p[4]), float(p[5]), float(p[6])))
    return ticks


def first_press(ticks: list[tuple[int, float, float, float]]):
    """(the last tick above 20 mm before it, (x, y) in mm) of the first descent below 6 mm
    after being above 20 mm; None if the path never presses."""
    high = None
    for t, x, y, z in ticks:
        if z > 20:
            high = t
        if high is not None and z < 6:
            return high, (x, y)
    return None


def first_presses(prefix: str) -> dict[str, tuple[float, float]]:
    """TCP (x, y) in mm, clip frame, at the first descent below 6 mm after being above 20 mm."""
    found = {seed: first_press(pts) for seed, pts in trace_ticks(prefix).items()}
    return {seed: f[1] for seed, f in found.items() if f is not None}


def _pct(v: list[float]) -> str:
    """10th/50th/90th percentiles, mm."""
    if not v:
        return "-"
    return " / ".join(f"{np.percentile(v, q):.1f}" for q in (10, 50, 90))


def presses_and_draws(prefix: str) -> str:
    """Where the presses of each scene land along the slot, how retries move, and where the
    first draw begins."""
    by_press = collections.defaultdict(list)
    retry_dx, draw_x, draw_z = [], [], []
    for pts in trace_ticks(prefix).values():
        xs, armed = [], True
        for _, x, _, z in pts:
            if armed and z < 6:
                xs.append(x)
                armed = False
            elif z > 20:
                armed = True
        for k, x in enumerate(xs[:4]):
            by_press[k].append(x)
        retry_dx += [b - a for a, b in zip(xs, xs[1:])]
        for (_, x0, _, z0), (_, x1, _, _) in zip(pts, pts[1:]):
            if z0 < 20 and x1 - x0 > 4:
                draw_x.append(x0)
                draw_z.append(z0)
                break
    med = " ".join(f"press {k + 1} {np.median(v):.1f} ({len(v)})" for k, v in sorted(by_press.items()))
    dx = f"{np.median(retry_dx):+.1f}" if retry_dx else "-"
    return (f"  presses along the slot, median mm (count): {med}; a retry moves {dx} mm ({len(retry_dx)})\n"
            f"  first draws {len(draw_x)}: begun at x {_pct(draw_x)} mm, z {_pct(draw_z)} mm (10th / 50th / 90th)")


def summary(prefix: str) -> str:
    rows = outcomes(prefix).values()
    ok = [r for r in rows if r["success"] == "1"]
    fail = [r for r in rows if r["success"] == "0"]
    spans = [float(r["low_y_span_mm"]) for r in ok if r.get("low_y_span_mm")]
    wide = sum(s >= 8 for s in spans)
    budget = sum(r["ticks"] in ("50", "51") for r in fail)
    presses = sorted(int(r["presses"]) for r in fail if r.get("presses"))
    median = f"{statistics.median(spans):.1f}" if spans else "-"
    return (f"{prefix}: staged {len(rows)}, success {len(ok)}, ranging >= 8 mm {wide} (median span "
            f"{median} mm), failures {len(fail)}, at the budget {budget}, presses per failure {presses}")


def aim(prefix: str, teacher: dict[str, tuple[float, float]]) -> str:
    mine = first_presses(prefix)
    seeds = sorted(set(mine) & set(teacher))
    if len(seeds) < 3:
        return f"  first press: {len(seeds)} scenes pressed by both, too few to compare"
    ty = np.array([teacher[s][1] for s in seeds])
    my = np.array([mine[s][1] for s in seeds])
    corr = np.corrcoef(ty, my)[0, 1]
    slope = np.polyfit(ty, my, 1)[0]
    # The side matters more than the millimetres for a hook: it catches the cord only from the
    # side away from where the cord crosses the slot line.
    sided = abs(ty) >= 3
    same = int(np.sum(np.sign(ty[sided]) == np.sign(my[sided])))
    return (f"  first press vs the teacher's, {len(seeds)} scenes: lateral aim correlation {corr:.2f}, "
            f"slope {slope:.2f}; same side as the teacher's aim >= 3 mm: {same}/{int(sided.sum())}\n    "
            f"median |aim| teacher {np.median(abs(ty)):.1f} mm, this run "
            f"{np.median(abs(my)):.1f} mm; median distance past the clip teacher "
            f"{np.median([teacher[s][0] for s in seeds]):.1f} mm, this run {np.median([mine[s][0] for s in seeds]):.1f} mm")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", help="PREFIX of PREFIX.csv and PREFIX.trace")
    ap.add_argument("--teacher", help="PREFIX of the teacher's probe on the same seeds")
    args = ap.parse_args()
    teacher = first_presses(args.teacher) if args.teacher else None
    for prefix in args.runs:
        print(summary(prefix))
        print(presses_and_draws(prefix))
        if teacher is not None:
            print(aim(prefix, teacher))


if __name__ == "__main__":
    main()
