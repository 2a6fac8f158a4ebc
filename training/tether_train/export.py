"""ONNX export of trained models, each with the TOML manifest the Rust host checks."""

from __future__ import annotations

from pathlib import Path

import tomli_w
import torch
from torch import nn


def write_manifest(path: Path, model: dict, inputs: list, outputs: list, tables: dict) -> None:
    """Writes a manifest: [model], [[inputs]], [[outputs]] and extra tables ([image], [head])."""
    doc = {
        "model": model,
        "inputs": [{"name": n, "shape": list(s)} for n, s in inputs],
        "outputs": [{"name": n, "shape": list(s)} for n, s in outputs],
        **tables,
    }
    header = "# Written by tether_train; read by the tether host (inference/src/manifest.rs).\n"
    tmp = path.with_suffix(".toml.tmp")
    tmp.write_text(header + tomli_w.dumps(doc))
    tmp.replace(path)


class _HeadGraph(nn.Module):
    """The head with one named argument per camera, then z (and `cord_from`, `tcp_in_clip`,
    `presses` where the head reads them: graph inputs of their own, so the host and plugins see what they
    are), for export."""

    def __init__(self, head, n_cameras: int):
        super().__init__()
        self.head = head
        self.n = n_cameras

    def forward(self, *args):
        low = torch.cat(args[self.n:], dim=-1) if len(args) > self.n + 1 else args[self.n]
        return self.head(list(args[: self.n]), low)


def _export(module: nn.Module, args: tuple, path: Path, input_names, output_names, varargs: bool = False) -> None:
    batch = torch.export.Dim("batch", min=1, max=4096)
    tmp = path.with_suffix(".onnx.tmp")
    torch.onnx.export(
        module,
        args,
        str(tmp),
        input_names=list(input_names),
        output_names=list(output_names),
        # A `*args` forward takes its shapes as one nested tuple.
        dynamic_shapes=(tuple({0: batch} for _ in args),) if varargs else tuple({0: batch} for _ in args),
        dynamo=True,
        external_data=False,
        verbose=False,
    )
    tmp.replace(path)


def export_route(policy, cfg, out: Path, image_size: tuple[int, int], action_scale, dataset: str,
                 command: str, version: int = 1) -> list[Path]:
    """Exports the encoder (`encoder.onnx`, or `encoder_<camera>.onnx` for each camera when the
    policy has one encoder per camera) and `route_head.onnx`, with their manifests, into `out`."""
    out.mkdir(parents=True, exist_ok=True)
    policy = policy.eval().cpu()
    h, w = image_size
    cams = list(cfg.cameras)
    provenance = {"version": version, "dataset": dataset, "trained_with": command, "config": cfg.name}
    if policy.shared:
        encoders = [("encoder", policy.encoder, cams)]
    else:
        encoders = [(f"encoder_{c}", enc, [c]) for c, enc in policy.camera_encoders()]
    d = encoders[0][1].out_dim
    files = []
    with torch.no_grad():
        for name, enc, enc_cams in encoders:
            _export(enc, (torch.rand(2, 3, h, w),), out / f"{name}.onnx", ["image"], ["features"])
            write_manifest(
                out / f"{name}.toml",
                {"name": name, "kind": "encoder", "file": f"{name}.onnx", **provenance},
                [("image", [-1, 3, h, w])],
                [("features", [-1, d])],
                {"image": {"cameras": enc_cams, "height": h, "width": w, "scale": 1.0 / 255.0,
                           "mean": [0.0, 0.0, 0.0], "std": [1.0, 1.0, 1.0]}},
            )
            files += [out / f"{name}.onnx", out / f"{name}.toml"]
        feats = tuple(torch.randn(2, d) for _ in cams)
        low = [("z", torch.rand(2, 1) * 0.1)]
        if cfg.cord_from:
            low.append(("cord_from", nn.functional.normalize(torch.randn(2, 2), dim=-1)))
        if cfg.tcp_in_clip:
            low.append(("tcp_in_clip", torch.randn(2, 3) * torch.tensor([0.03, 0.01, 0.2])))
        if cfg.presses:
            low.append(("presses", torch.tensor([[0.0], [2.0]])))
        _export(_HeadGraph(policy.head, len(cams)).eval(), feats + tuple(t for _, t in low),
                out / "route_head.onnx", [f"features_{c}" for c in cams] + [n for n, _ in low], ["mean", "log_std"],
                varargs=True)
    # The head names the encoder of its features: one name, or one per camera.
    encoder_ref = "encoder" if policy.shared else [name for name, _, _ in encoders]
    write_manifest(
        out / "route_head.toml",
        {"name": "route_head", "kind": "route_head", "file": "route_head.onnx", **provenance},
        [(f"features_{c}", [-1, d]) for c in cams] + [(n, [-1, t.shape[1]]) for n, t in low],
        [("mean", [-1, 4]), ("log_std", [-1, 4])],
        {"head": {"encoder": encoder_ref, "cameras": cams, "action_scale": [float(s) for s in action_scale]}},
    )
    return files + [out / "route_head.onnx", out / "route_head.toml"]
