#!/usr/bin/env python3
"""Which side a learned route's first press takes, judged by the teacher's own rule from the
learner's own state (docs/experiments.md, session 33).

    python3 scripts/probe_side.py out/probe/k2_mix out/runs/mix_s0 2 40 100

PREFIX is an `entry_probe` run made with TRACE=1 on MODELS (PREFIX.csv, PREFIX.trace; the
same K, N and FIRST_SEED, and the same LAYOUT if one was set, which this passes on). For each
scene it finds the learner's last tick above 20 mm before its first press (below 6 mm), runs
the probe again with the route stopped there (STOP_AT), and reads where the TCP was and where
the cord crossed the slot line then. The always-hook teacher's rule from that state (its aim
is the TCP's offset less the cord's, pushed out to 6 mm away from the cord when nearer the
axis) gives a side; the first press, where it lands 3 mm or more off the axis, is on that side
or the other. Comparing with the teacher's separate run on the same scene (probe_summary.py
--teacher) judges from the teacher's state instead, which the learner need not be in.
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from probe_summary import first_press, trace_ticks  # noqa: E402

SIDED = 3.0  # mm: presses nearer the axis than this have no side
AIM_MAX, HOOK_AIM = 30.0, 6.0  # mm: the demonstrator's AIM_MAX and HOOK_ALWAYS_AIM


def hovers(prefix: str) -> dict[str, tuple[int, float]]:
    """Seed -> (the last tick above 20 mm before the first press, the press's y in mm)."""
    found = {seed: first_press(pts) for seed, pts in trace_ticks(prefix).items()}
    return {seed: (f[0], f[1][1]) for seed, f in found.items() if f is not None}


def rule_side(tcp_y: float, cord_y: float) -> float:
    """The always-hook teacher's aim (mm) from a hover at tcp_y with the cord crossing at cord_y."""
    aim = max(-AIM_MAX, min(AIM_MAX, tcp_y - cord_y))
    if abs(aim) < HOOK_AIM:
        aim = -HOOK_AIM if cord_y > 0 else HOOK_AIM
    return aim


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("prefix", help="the TRACE=1 probe run on MODELS (PREFIX.csv, PREFIX.trace)")
    p.add_argument("models")
    p.add_argument("k")
    p.add_argument("n")
    p.add_argument("first_seed")
    p.add_argument("--probe", default="target/release/examples/entry_probe")
    p.add_argument("-v", "--verbose", action="store_true", help="one line per scene")
    args = p.parse_args()
    found = hovers(args.prefix)
    if not found:
        print(f"{args.prefix}.trace: no press found (made with TRACE=1?)", file=sys.stderr)
        return 2
    stop = Path(f"{args.prefix}.stop")
    stop.write_text("".join(f"{s} {t}\n" for s, (t, _) in found.items()))
    env = dict(os.environ, STOP_AT=str(stop))
    env.pop("TRACE", None)
    run = subprocess.run([args.probe, args.k, args.n, args.first_seed, args.models], env=env,
                         capture_output=True, text=True, check=True)
    at_hover = {r["seed"]: r for r in csv.DictReader(run.stdout.splitlines()) if r.get("end_cross_y")}
    with open(f"{args.prefix}.csv") as f:
        outcome = {r["seed"]: r["success"] == "1" for r in csv.DictReader(f) if r.get("success") in ("0", "1")}
    same = other = routed_same = routed_other = 0
    for seed, (_, press_y) in sorted(found.items(), key=lambda kv: int(kv[0])):
        r = at_hover.get(seed)
        if r is None or abs(press_y) < SIDED or seed not in outcome:
            continue
        tcp_y, cord_y = float(r["end_tcp_y"]) * 1e3, float(r["end_cross_y"]) * 1e3
        aim = rule_side(tcp_y, cord_y)
        agree = (press_y > 0) == (aim > 0)
        ok = outcome[seed]
        if agree:
            same += 1
            routed_same += ok
        else:
            other += 1
            routed_other += ok
        if args.verbose:
            print(f"  {seed}: TCP {tcp_y:+.0f} mm, cord {cord_y:+.0f} mm -> rule {aim:+.0f}; pressed {press_y:+.1f}"
                  f" {'same' if agree else 'other'}{' routed' if ok else ''}")
    print(f"{args.prefix}: first presses >= {SIDED:.0f} mm off the axis on the side the teacher's rule gives from the "
          f"learner's hover: {same}/{same + other}; routed {routed_same}/{same} of those, {routed_other}/{other} of the others")
    return 0


if __name__ == "__main__":
    sys.exit(main())
