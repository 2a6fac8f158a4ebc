"""`python -m tether_train route --data DIR --out DIR [--config paper|cpu]` and friends."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from .checkpoint import CheckpointError
from .config import AUGMENT_OPS, CONFIGS, SELECTOR_CONFIGS, SPATIAL
from .data import DatasetError


def _three_floats(text: str) -> tuple[float, float, float]:
    """`X,Y,YAW` as three non-negative floats (an argparse type)."""
    try:
        v = tuple(float(x) for x in text.split(","))
    except ValueError:
        v = ()
    if len(v) != 3 or not all(x >= 0.0 for x in v):
        raise argparse.ArgumentTypeError(f"{text!r}: expected three non-negative numbers X,Y,YAW, e.g. 0.01,0.01,0.1")
    return v  # type: ignore[return-value]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tether_train", description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("route", help="train the route policy (behaviour cloning) and export ONNX")
    r.add_argument("--data", required=True, type=Path, help="dataset written by `tether collect route`")
    r.add_argument("--out", required=True, type=Path, help="directory for the models and the report")
    r.add_argument("--config", default="cpu", choices=sorted(CONFIGS), help="hyper-parameters (default: cpu)")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--steps", type=int, help="override the config's number of steps")
    r.add_argument("--spatial", choices=SPATIAL,
                   help="override how image features are pooled (keypoints: averaged plus learned keypoints' coordinates)")
    r.add_argument("--keypoint-stage", type=int, choices=[1, 2, 3, 4],
                   help="with --spatial keypoints: the ResNet stage whose map they read (default 4, the last; 2: 16 x 16 at 128 px)")
    r.add_argument("--threads", type=int, default=2,
                   help="torch intra-op threads (default 2: the same command gives the same model only at the same count)")
    r.add_argument("--max-episodes", type=int, help="use only the first N episodes")
    r.add_argument("--no-augment", action="store_true", help="ablation: no RandAugment")
    r.add_argument("--augment-ops", choices=AUGMENT_OPS,
                   help="RandAugment's ops to draw from (default all, the paper; photometric: no shear, translation or rotation)")
    r.add_argument("--side-camera", action="store_true", help="ablation: the side camera instead of the wrist cameras")
    r.add_argument("--no-recovery", action="store_true", help="ablation: drop the recovery demonstrations")
    r.add_argument("--separate-encoders", action="store_true",
                   help="ablation: one encoder per wrist camera instead of one shared (the paper's 'no shared ResNet')")
    r.add_argument("--action-norm", choices=["stats", "fixed"],
                   help="per-dimension action scales from the dataset's stats.json (default) or its one fixed scale")
    r.add_argument("--nll-beta", type=float,
                   help="beta-NLL: weight each dimension's likelihood by its predicted variance^beta (default 0.5; 0: the paper's plain NLL)")
    r.add_argument("--mixture", type=int, metavar="K",
                   help="a mixture of K Gaussians in the head (default 1, the paper's); the policy acts on the most probable")
    r.add_argument("--cord-from", action="store_true",
                   help="the head also reads the way the cord comes into the clip (observation.cord_from, from the layout)")
    r.add_argument("--tcp-in-clip", action="store_true",
                   help="the head also reads the TCP in the clip's estimated frame (observation.tcp_in_clip)")
    r.add_argument("--tcp-in-clip-noise", type=_three_floats, metavar="X,Y,YAW",
                   help="with --tcp-in-clip: Gaussian noise (m, m, rad) on that input in training batches")
    r.add_argument("--presses", action="store_true",
                   help="the head also reads the presses made since the route call began (observation.presses)")
    r.add_argument("--checkpoint-every", type=int, default=500, metavar="N",
                   help="save the run's state to OUT/checkpoint.pt every N steps (default 500; 0: never)")
    r.add_argument("--resume", action="store_true",
                   help="continue from OUT/checkpoint.pt if there is one (same weights as an uninterrupted run)")
    r.add_argument("--stop-after", type=int, metavar="STEP",
                   help="end after this step, checkpointed and not exported (continue with --resume)")
    s = sub.add_parser("selector", help="train the high-level selector head on a frozen encoder and export ONNX")
    s.add_argument("--data", required=True, type=Path, help="OUT/selector written by `tether collect selector`")
    s.add_argument("--encoder", required=True, type=Path,
                   help="route model directory whose encoder (route_policy.pt, encoder.onnx) the head reads, frozen")
    s.add_argument("--out", required=True, type=Path, help="directory for the head and the report")
    s.add_argument("--config", default="cpu", choices=sorted(SELECTOR_CONFIGS), help="hyper-parameters (default: cpu)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--steps", type=int, help="override the config's number of steps")
    s.add_argument("--threads", type=int, default=2, help="torch intra-op threads (default 2)")
    s.add_argument("--no-history", action="store_true", help="ablation: no primitive history input (the paper's Table V)")
    s.add_argument("--outcomes", action="store_true",
                   help="also read how each primitive of the history ended (observation.history_outcome; not the paper's)")
    s.add_argument("--include-failed", action="store_true",
                   help="also train on the decisions of episodes not routed through every clip (`tether collect selector "
                        "--keep-failed`; the expert decided them seeing the truth)")
    s.add_argument("--own-encoder", metavar="CAMS",
                   help="comma-separated cameras whose features come from a small CNN trained with the head on their "
                        "pixels (exported as selector_encoder.onnx) instead of the frozen encoder (not the paper's)")
    s.add_argument("--no-augment", action="store_true", help="no RandAugment before the frozen encoder")
    s.add_argument("--augment-variants", type=int, metavar="K",
                   help="RandAugment variants per image encoded once (0: fresh at every step, the paper; cpu config: 8)")
    s.add_argument("--feature-cache", type=Path, metavar="DIR",
                   help="where encoded features are kept between runs (default $XDG_CACHE_HOME/tether/selector-features)")
    s.add_argument("--no-feature-cache", action="store_true", help="encode again and keep nothing")
    s.add_argument("--checkpoint-every", type=int, default=500, metavar="N", help="checkpoint every N steps (0: never)")
    s.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt if there is one")
    s.add_argument("--stop-after", type=int, metavar="STEP", help="end after this step, checkpointed and not exported")
    f = sub.add_parser("parity-fixture", help="export a random model plus inputs and PyTorch outputs (for the host's parity test)")
    f.add_argument("--out", required=True, type=Path)
    f.add_argument("--config", default="tiny", choices=sorted(CONFIGS))
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--separate-encoders", action="store_true", help="one encoder per camera")
    b = sub.add_parser("bench", help="encoder latency in PyTorch eager (the host's bench compares ort)")
    b.add_argument("--config", default="paper", choices=sorted(CONFIGS))
    b.add_argument("--threads", type=int, default=2)
    b.add_argument("--iters", type=int, default=50)
    b.add_argument("--batch", type=int, default=1)
    args = p.parse_args(argv)
    # Our progress only: the ONNX exporter logs every graph pass at INFO on the root logger.
    handler = logging.StreamHandler()
    handler.setFormatter(logging.Formatter("%(asctime)s %(message)s"))
    log = logging.getLogger("tether_train")
    log.addHandler(handler)
    log.setLevel(logging.INFO)
    logging.getLogger().setLevel(logging.WARNING)
    try:
        if args.cmd == "route":
            from .train_route import train_route

            cfg = CONFIGS[args.config].with_overrides(steps=args.steps, spatial=args.spatial,
                                                      keypoint_stage=args.keypoint_stage, augment_ops=args.augment_ops,
                                                      action_norm=args.action_norm, nll_beta=args.nll_beta,
                                                      mixture=args.mixture)
            if cfg.mixture < 1:
                p.error(f"--mixture {cfg.mixture}: a head needs at least one component")
            if args.keypoint_stage is not None and cfg.spatial != "keypoints":
                p.error("--keypoint-stage needs --spatial keypoints (it says which map the keypoints read)")
            if args.no_augment:
                cfg = cfg.with_overrides(augment=False)
            if args.side_camera:
                cfg = cfg.with_overrides(cameras=("side",))
            if args.no_recovery:
                cfg = cfg.with_overrides(recovery=False)
            if args.separate_encoders:
                cfg = cfg.with_overrides(shared_encoder=False)
            if args.cord_from:
                cfg = cfg.with_overrides(cord_from=True)
            if args.tcp_in_clip:
                cfg = cfg.with_overrides(tcp_in_clip=True)
            if args.tcp_in_clip_noise is not None:
                if not args.tcp_in_clip:
                    p.error("--tcp-in-clip-noise adds noise to the --tcp-in-clip input: give --tcp-in-clip too")
                cfg = cfg.with_overrides(tcp_in_clip_noise=args.tcp_in_clip_noise)
            if args.presses:
                cfg = cfg.with_overrides(presses=True)
            train_route(args.data, args.out, cfg, args.seed, threads=args.threads, max_episodes=args.max_episodes,
                        checkpoint_every=args.checkpoint_every or None, resume=args.resume, stop_after=args.stop_after)
        elif args.cmd == "selector":
            from .train_selector import train_selector

            from .train_selector import feature_cache_dir

            cfg = SELECTOR_CONFIGS[args.config].with_overrides(steps=args.steps, augment_variants=args.augment_variants)
            if args.no_history:
                cfg = cfg.with_overrides(history=False)
            if args.outcomes:
                if args.no_history:
                    p.error("--outcomes says how the history's primitives ended: it needs the history (drop --no-history)")
                cfg = cfg.with_overrides(outcomes=True)
            if args.no_augment:
                cfg = cfg.with_overrides(augment=False)
            if args.include_failed:
                cfg = cfg.with_overrides(include_failed=True)
            if args.own_encoder:
                # train_selector refuses a camera the head does not read, naming it.
                cfg = cfg.with_overrides(own_encoder=tuple(c.strip() for c in args.own_encoder.split(",") if c.strip()))
            train_selector(args.data, args.encoder, args.out, cfg, args.seed, threads=args.threads,
                           checkpoint_every=args.checkpoint_every or None, resume=args.resume,
                           stop_after=args.stop_after,
                           cache=None if args.no_feature_cache else (args.feature_cache or feature_cache_dir()))
        elif args.cmd == "parity-fixture":
            from .parity import write_fixture

            cfg = CONFIGS[args.config]
            if args.separate_encoders:
                cfg = cfg.with_overrides(shared_encoder=False)
            write_fixture(args.out, cfg, args.seed)
        elif args.cmd == "bench":
            from .parity import bench_encoder

            bench_encoder(CONFIGS[args.config], args.threads, args.iters, args.batch)
    except (DatasetError, CheckpointError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
