"""Fixtures for the host's ort-vs-PyTorch parity test, and the PyTorch side of the encoder bench."""

from __future__ import annotations

import json
import time
from pathlib import Path

import torch

from .export import export_route
from .models import RoutePolicy


def write_fixture(out: Path, cfg, seed: int, size: int = 128) -> None:
    """A randomly initialised policy exported to ONNX, with seeded inputs and PyTorch's outputs
    in `fixture.json`."""
    torch.manual_seed(seed)
    policy = RoutePolicy(cfg, (size, size)).eval()
    export_route(policy, cfg, out, (size, size), (0.05, 0.05, 0.05, 0.5), "random (parity fixture)", "parity-fixture")
    g = torch.Generator().manual_seed(seed + 1)
    # Integer pixel values, as the host gets them from a camera, then the manifest's 1/255.
    pixels = torch.randint(0, 256, (len(cfg.cameras), size, size, 3), generator=g, dtype=torch.uint8)
    z = torch.tensor([[0.0423]])
    with torch.no_grad():
        images = [pixels[i : i + 1].permute(0, 3, 1, 2).float() / 255.0 for i in range(len(cfg.cameras))]
        per_camera = policy.features(images)
        feats = torch.cat(per_camera)
        mean, log_std = policy.head(per_camera, z)
    fixture = {
        "cameras": list(cfg.cameras),
        "size": size,
        "pixels": pixels.flatten().tolist(),
        "z": float(z),
        "features": feats.flatten().tolist(),
        "mean": mean.flatten().tolist(),
        "log_std": log_std.flatten().tolist(),
    }
    (out / "fixture.json").write_text(json.dumps(fixture))


def bench_encoder(cfg, threads: int, iters: int, batch: int, size: int = 128) -> None:
    """Median latency of the encoder in PyTorch eager, printed as one JSON line."""
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    enc = RoutePolicy(cfg, (size, size)).encoder.eval()
    x = torch.rand(batch, 3, size, size)
    times = []
    with torch.inference_mode():
        for _ in range(5):
            enc(x)
        for _ in range(iters):
            t = time.perf_counter()
            enc(x)
            times.append(time.perf_counter() - t)
    times.sort()
    print(json.dumps({"config": cfg.name, "threads": threads, "batch": batch, "median_ms": 1e3 * times[len(times) // 2]}))
