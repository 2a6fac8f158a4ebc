"""The route policy: data loading, the loss, training on tiny data, export and its manifests."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import onnxruntime as ort
import pytest
import torch

from conftest import write_dataset
from tether_train.config import TINY
from tether_train.data import DatasetError, action_scale_from_stats, load_route
from tether_train.models import RoutePolicy, SpatialSoftmax, tanh_gaussian_log_prob
from tether_train.train_route import Batcher, train_route


def test_loads_training_steps_and_drops_recovery(tiny_dataset):
    d = load_route(tiny_dataset, ("wrist45", "wrist225"))
    # 4 episodes x 6 steps, minus the first two (failure-reaching) steps of the 2 recovery episodes.
    assert len(d) == 20
    assert d.images["wrist45"].shape == (20, 32, 32, 3) and d.images["wrist45"].dtype == np.uint8
    assert d.action.shape == (20, 4) and d.z.shape == (20, 1)
    assert d.action_scale == (0.08, 0.08, 0.08, 0.5)
    no_rec = load_route(tiny_dataset, ("wrist45", "wrist225"), recovery=False)
    assert len(no_rec) == 12 and not no_rec.recovery.any()


def test_missing_column_names_the_file(tmp_path):
    root = write_dataset(tmp_path / "ds", drop="action")
    with pytest.raises(DatasetError) as e:
        load_route(root, ("wrist45",))
    assert "file-000.parquet" in str(e.value) and "action" in str(e.value)


def test_missing_metadata_names_the_file(tmp_path):
    with pytest.raises(DatasetError) as e:
        load_route(tmp_path, ("wrist45",))
    assert "info.json" in str(e.value)


def test_tanh_gaussian_likelihood_peaks_at_the_mean():
    mean = torch.zeros(1, 4)
    log_std = torch.full((1, 4), -1.0)
    at_mean = tanh_gaussian_log_prob(mean, log_std, torch.zeros(1, 4))
    off = tanh_gaussian_log_prob(mean, log_std, torch.full((1, 4), 0.5))
    assert at_mean.item() > off.item()
    # Saturated actions stay finite (clipped to 0.99 before atanh).
    assert torch.isfinite(tanh_gaussian_log_prob(mean, log_std, torch.ones(1, 4))).all()


def test_beta_nll_keeps_the_gradient_of_a_dimension_with_a_large_predicted_variance():
    from tether_train.train_route import nll

    # One dimension fits well (small std), the other not yet (large std); both means equally wrong.
    mean = torch.tensor([[0.3, 0.3, 0.0, 0.0]], requires_grad=True)
    log_std = torch.tensor([[-2.0, 0.5, 0.0, 0.0]])
    a = torch.zeros(1, 4)

    def mean_grad(beta):
        mean.grad = None
        loss, plain = nll(lambda images, z: (mean, log_std), None, None, a, beta)
        loss.backward()
        return mean.grad[0, :2].abs(), loss, plain

    g0, loss0, plain0 = mean_grad(0.0)
    assert torch.equal(loss0, plain0), "beta 0 is the plain likelihood"
    # Plain NLL: the gradient on a mean falls as 1/variance (e^5, about 150 times, here).
    assert g0[0] / g0[1] > 100
    g1, loss1, plain1 = mean_grad(1.0)
    assert torch.allclose(g1[0], g1[1]), "beta 1: the same pull on both means, as squared error gives"
    assert torch.allclose(plain1, plain0), "the plain NLL is still reported"


def test_log_std_is_clipped():
    p = RoutePolicy(TINY)
    with torch.no_grad():
        p.head.mlp[-1].bias[4:] = 100.0
    _, log_std = p([torch.rand(1, 3, 32, 32)] * 2, torch.zeros(1, 1))
    assert float(log_std.max()) == TINY.log_std_max


def test_train_exports_models_that_onnxruntime_runs(tiny_dataset, tmp_path):
    out = tmp_path / "models"
    report = train_route(tiny_dataset, out, TINY.with_overrides(steps=4), seed=0, threads=1, command="test")
    for f in ["encoder.onnx", "encoder.toml", "route_head.onnx", "route_head.toml", "training_report.png", "training_report.json"]:
        assert (out / f).is_file(), f
    assert report["history"]["train_nll"], "loss recorded"
    head = tomllib.loads((out / "route_head.toml").read_text())
    assert head["head"]["cameras"] == ["wrist45", "wrist225"]
    # Per-dimension scales from stats.json by default, and the host reads them from here.
    assert head["head"]["action_scale"] == pytest.approx(report["action_scale"])
    assert head["head"]["action_scale"] == pytest.approx(list(action_scale_from_stats(tiny_dataset)))
    enc = tomllib.loads((out / "encoder.toml").read_text())
    assert enc["image"]["height"] == 32 and enc["model"]["config"] == "tiny"
    # The exported encoder takes a batch of any size.
    s = ort.InferenceSession(str(out / "encoder.onnx"))
    feats = s.run(None, {"image": np.random.rand(3, 3, 32, 32).astype(np.float32)})[0]
    assert feats.shape == (3, enc["outputs"][0]["shape"][1])
    assert json.loads((out / "training_report.json").read_text())["command"] == "test"


def test_per_dimension_action_scales_follow_each_dimensions_labels(tmp_path):
    root = write_dataset(tmp_path / "d")
    stats = json.loads((root / "meta" / "stats.json").read_text())
    stats["action"] = {"mean": [0.02, 0.0, -0.01, 0.0], "std": [0.01, 0.004, 0.02, 0.05],
                       "min": [-0.05, -0.03, -0.06, -0.1], "max": [0.06, 0.03, 0.05, 0.4], "count": [10]}
    (root / "meta" / "stats.json").write_text(json.dumps(stats))
    scale = action_scale_from_stats(root)
    # 3 root-mean-squares, capped at the largest label: vx and vz 3 x 0.0224 = 0.067, capped
    # at 0.06; vy 3 x 0.004; the yaw rate 3 x 0.05, under its largest label 0.4.
    assert scale == pytest.approx([0.06, 0.012, 0.06, 0.15])
    # The lateral labels now fill the range as the forward ones do.
    fixed = train_route(root, tmp_path / "fixed", TINY.with_overrides(steps=1, action_norm="fixed"), seed=0, threads=1)
    assert fixed["action_scale"] == [0.08, 0.08, 0.08, 0.5]


def test_missing_statistics_name_the_file(tmp_path):
    root = write_dataset(tmp_path / "d")
    (root / "meta" / "stats.json").unlink()
    with pytest.raises(DatasetError, match="stats.json"):
        train_route(root, tmp_path / "out", TINY.with_overrides(steps=1), seed=0, threads=1)


def test_the_same_command_and_data_give_the_same_weights(tiny_dataset, tmp_path):
    """Seeded batches and augmentation, deterministic kernels, a fixed thread count: two runs of
    one command are bit-identical (what the shipped model's manifest promises)."""
    cfg = TINY.with_overrides(steps=6, augment=True)
    weights = []
    for run in range(2):
        train_route(tiny_dataset, tmp_path / f"run{run}", cfg, seed=3, threads=1, command="test")
        weights.append(torch.load(tmp_path / f"run{run}" / "route_policy.pt")["state_dict"])
    assert weights[0].keys() == weights[1].keys()
    for k in weights[0]:
        assert torch.equal(weights[0][k], weights[1][k]), k
    # And a different seed gives a different model, so the comparison can fail.
    train_route(tiny_dataset, tmp_path / "other", cfg, seed=4, threads=1, command="test")
    other = torch.load(tmp_path / "other" / "route_policy.pt")["state_dict"]
    assert any(not torch.equal(weights[0][k], other[k]) for k in other)


def test_a_run_stopped_and_resumed_ends_with_the_weights_of_an_uninterrupted_one(tiny_dataset, tmp_path):
    """Stopped after any step (here after a checkpoint and between two), resumed with the same
    command: bit-identical weights and the same loss history as one uninterrupted run."""
    cfg = TINY.with_overrides(steps=6, augment=True, eval_every=2)
    whole = train_route(tiny_dataset, tmp_path / "whole", cfg, seed=3, threads=1, command="test")
    out = tmp_path / "resumed"
    assert train_route(tiny_dataset, out, cfg, seed=3, threads=1, checkpoint_every=2, stop_after=3) == {"stopped_at": 3}
    assert (out / "checkpoint.pt").is_file() and not (out / "route_policy.pt").exists()
    assert train_route(tiny_dataset, out, cfg, seed=3, threads=1, checkpoint_every=2, stop_after=5,
                       resume=True) == {"stopped_at": 5}
    resumed = train_route(tiny_dataset, out, cfg, seed=3, threads=1, command="test", checkpoint_every=2, resume=True)
    assert not (out / "checkpoint.pt").exists(), "a finished run removes its checkpoint"
    assert resumed["history"] == whole["history"]
    a = torch.load(tmp_path / "whole" / "route_policy.pt")["state_dict"]
    b = torch.load(out / "route_policy.pt")["state_dict"]
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_a_checkpoint_of_another_run_is_refused(tiny_dataset, tmp_path):
    from tether_train.checkpoint import CheckpointError

    cfg = TINY.with_overrides(steps=4, augment=False)
    out = tmp_path / "run"
    train_route(tiny_dataset, out, cfg, seed=3, threads=1, stop_after=2)
    with pytest.raises(CheckpointError, match="seed: 3 there, 4 now"):
        train_route(tiny_dataset, out, cfg, seed=4, threads=1, resume=True)
    with pytest.raises(CheckpointError, match="lr"):
        train_route(tiny_dataset, out, cfg.with_overrides(lr=0.5), seed=3, threads=1, resume=True)
    # Without --resume the checkpoint is ignored: a fresh run, which replaces it at the end.
    train_route(tiny_dataset, out, cfg, seed=4, threads=1)
    assert not (out / "checkpoint.pt").exists()


def test_the_manifest_command_leaves_out_the_checkpoint_options():
    from tether_train.train_route import weight_args

    argv = ["route", "--data", "d", "--resume", "--checkpoint-every", "100", "--stop-after=7", "--seed", "1"]
    assert weight_args(argv) == ["route", "--data", "d", "--seed", "1"]


def test_ablation_side_camera_uses_only_the_side_camera(tiny_dataset, tmp_path):
    out = tmp_path / "side"
    train_route(tiny_dataset, out, TINY.with_overrides(steps=2, cameras=("side",), augment=False), seed=0, threads=1)
    head = tomllib.loads((out / "route_head.toml").read_text())
    assert head["head"]["cameras"] == ["side"]
    assert [i["name"] for i in head["inputs"]] == ["features_side", "z"]


def test_training_is_seeded(tiny_dataset, tmp_path):
    cfg = TINY.with_overrides(steps=3, augment=False)
    a = train_route(tiny_dataset, tmp_path / "a", cfg, seed=7, threads=1)
    b = train_route(tiny_dataset, tmp_path / "b", cfg, seed=7, threads=1)
    assert a["history"]["train_nll"] == b["history"]["train_nll"]


def test_flattened_features_keep_the_grid_and_export(tiny_dataset, tmp_path):
    out = tmp_path / "flat"
    cfg = TINY.with_overrides(steps=2, spatial="flatten", augment=False)
    report = train_route(tiny_dataset, out, cfg, seed=0, threads=1)
    enc = tomllib.loads((out / "encoder.toml").read_text())
    # 32 x 32 images: a 1 x 1 grid after the 1/32 strides, so 8 * width; 64 x 64 would be 2 x 2.
    assert enc["outputs"][0]["shape"] == [-1, 8 * TINY.width]
    assert RoutePolicy(cfg, (64, 64)).encoder(torch.rand(1, 3, 64, 64)).shape == (1, 4 * 8 * TINY.width)
    s = ort.InferenceSession(str(out / "encoder.onnx"))
    assert s.run(None, {"image": np.random.rand(2, 3, 32, 32).astype(np.float32)})[0].shape == (2, 8 * TINY.width)
    # How much of each action dimension's variance the policy explains is reported.
    assert len(report["history"]["val_action_r2_per_dim"][-1]) == 4


def test_keypoints_are_where_the_feature_map_peaks():
    kp = SpatialSoftmax(1, 1, (4, 4))
    with torch.no_grad():
        kp.conv.weight.fill_(50.0)
        kp.conv.bias.zero_()
    x = torch.zeros(1, 1, 4, 4)
    x[0, 0, 3, 0] = 1.0  # bottom row, left column
    assert torch.allclose(kp(x), torch.tensor([[-1.0, 1.0]]), atol=1e-3)
    x = torch.zeros(1, 1, 4, 4)
    x[0, 0, 1, 2] = x[0, 0, 1, 3] = 1.0  # between two cells: between their coordinates
    assert torch.allclose(kp(x), torch.tensor([[2.0 / 3.0, -1.0 / 3.0]]), atol=1e-3)


def test_keypoint_features_append_coordinates_and_export(tiny_dataset, tmp_path):
    out = tmp_path / "keypoints"
    cfg = TINY.with_overrides(steps=2, spatial="keypoints", keypoints=5, augment=False)
    train_route(tiny_dataset, out, cfg, seed=0, threads=1)
    enc = tomllib.loads((out / "encoder.toml").read_text())
    assert enc["outputs"][0]["shape"] == [-1, 8 * TINY.width + 2 * 5]
    s = ort.InferenceSession(str(out / "encoder.onnx"))
    feats = s.run(None, {"image": np.random.rand(2, 3, 32, 32).astype(np.float32)})[0]
    assert feats.shape == (2, 8 * TINY.width + 10)
    # The coordinates are a softmax's expectation over the grid: inside [-1, 1].
    assert np.all(np.abs(feats[:, 8 * TINY.width:]) <= 1.0 + 1e-6)


def test_keypoints_of_an_earlier_stage_read_its_finer_map_and_export(tiny_dataset, tmp_path):
    # Stage 2 of a 32 x 32 image is 4 x 4 (1/8), where the last map is 1 x 1: one position,
    # so last-stage keypoints cannot say where anything is.
    cfg = TINY.with_overrides(steps=2, spatial="keypoints", keypoints=3, keypoint_stage=2, augment=False)
    enc = RoutePolicy(cfg, (32, 32)).encoder
    assert enc.keypoints.pos.shape == (16, 2)
    assert RoutePolicy(cfg.with_overrides(keypoint_stage=4), (32, 32)).encoder.keypoints.pos.shape == (1, 2)
    out = tmp_path / "stage2"
    train_route(tiny_dataset, out, cfg, seed=0, threads=1)
    s = ort.InferenceSession(str(out / "encoder.onnx"))
    x = np.random.rand(2, 3, 32, 32).astype(np.float32)
    feats = s.run(None, {"image": x})[0]
    assert feats.shape == (2, 8 * TINY.width + 6)
    assert np.all(np.abs(feats[:, 8 * TINY.width:]) <= 1.0 + 1e-6)
    with pytest.raises(ValueError, match="stage"):
        RoutePolicy(cfg.with_overrides(keypoint_stage=5))


def test_keypoints_need_at_least_one():
    with pytest.raises(ValueError, match="keypoint"):
        RoutePolicy(TINY.with_overrides(spatial="keypoints", keypoints=0))


def test_unknown_spatial_aggregation_is_refused():
    with pytest.raises(ValueError, match="spatial"):
        RoutePolicy(TINY.with_overrides(spatial="max"))


def test_ablation_separate_encoders_exports_one_encoder_per_camera(tiny_dataset, tmp_path):
    """The paper's "no shared ResNet": each wrist camera through its own encoder, each exported
    with a manifest naming its camera, and the head naming the encoder of each feature input."""
    out = tmp_path / "separate"
    cfg = TINY.with_overrides(steps=2, shared_encoder=False, augment=False)
    report = train_route(tiny_dataset, out, cfg, seed=0, threads=1, command="test")
    assert not (out / "encoder.onnx").exists()
    head = tomllib.loads((out / "route_head.toml").read_text())
    assert head["head"]["encoder"] == ["encoder_wrist45", "encoder_wrist225"]
    assert head["head"]["cameras"] == ["wrist45", "wrist225"]
    policy = RoutePolicy(cfg, (32, 32))
    policy.load_state_dict(torch.load(out / "route_policy.pt")["state_dict"])
    policy.eval()
    x = torch.rand(2, 3, 32, 32)
    outputs = []
    for cam, enc in policy.camera_encoders():
        m = tomllib.loads((out / f"encoder_{cam}.toml").read_text())
        assert m["model"]["name"] == f"encoder_{cam}" and m["image"]["cameras"] == [cam]
        got = ort.InferenceSession(str(out / f"encoder_{cam}.onnx")).run(None, {"image": x.numpy()})[0]
        with torch.no_grad():
            want = enc(x).numpy()
        assert np.abs(got - want).max() < 1e-4, cam
        outputs.append(got)
    # Two encoders, not one under two names.
    assert np.abs(outputs[0] - outputs[1]).max() > 1e-3
    assert set(report["files"]) >= {"encoder_wrist45.onnx", "encoder_wrist225.toml", "route_head.onnx"}


def test_a_mixture_head_commits_to_one_side_where_one_gaussian_averages_the_two():
    """Labels that go either way from the same input (the hook's press, to one side or the
    other): one Gaussian's mean learns their average, which neither demonstration does; a
    mixture's most probable component acts as one of them."""
    from tether_train.models import RouteHead
    from tether_train.train_route import nll

    torch.manual_seed(0)
    feats = [torch.randn(1, 8).expand(256, 8)]  # the same view for every label
    z = torch.zeros(256, 1)
    a = torch.zeros(256, 4)
    a[:, 1] = torch.where(torch.arange(256) % 2 == 0, 0.6, -0.6)  # the lateral speed
    aims = {}
    for k in (1, 2):
        torch.manual_seed(1)
        head = RouteHead(8, 1, 4, 32, -5.0, 2.0, mixture=k)

        class Policy(torch.nn.Module):
            def __init__(self):
                super().__init__()
                self.head = head

            def forward(self, images, z):
                return self.head(images, z)

            def components(self, images, z):
                return self.head.components(images, z)

        policy = Policy()
        opt = torch.optim.Adam(head.parameters(), lr=3e-3)
        for _ in range(400):
            loss, _ = nll(policy, feats, z, a, beta=0.5)
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            aims[k] = torch.tanh(head(feats, z)[0][:, 1])
    assert aims[1].abs().max() < 0.2, "one Gaussian: the average of the two sides"
    assert (aims[2].abs() - 0.6).abs().max() < 0.1, "the mixture: one side, as a demonstration"


def test_a_mixture_of_identical_components_has_the_likelihood_of_one_whatever_its_weights():
    from tether_train.train_route import mixture_nll, nll

    torch.manual_seed(0)
    mean, log_std, a = torch.randn(5, 4), torch.randn(5, 4) * 0.3, torch.rand(5, 4) * 1.6 - 0.8
    _, one = nll(lambda images, z: (mean, log_std), None, None, a)
    two = torch.stack([mean, mean], dim=1), torch.stack([log_std, log_std], dim=1)
    _, mixed = mixture_nll(*two, torch.randn(5, 2, 4), a)
    assert torch.allclose(one, mixed, atol=1e-5)
    # Its beta-NLL form pulls each component's mean as `nll` pulls the one (half each).
    m2 = two[0].clone().requires_grad_(True)
    loss, _ = mixture_nll(m2, two[1], torch.zeros(5, 2, 4), a, beta=0.5)
    loss.backward()
    m1 = mean.clone().requires_grad_(True)
    nll(lambda images, z: (m1, log_std), None, None, a, 0.5)[0].backward()
    assert torch.allclose(m2.grad[:, 0] * 2, m1.grad, atol=1e-5)


def test_a_mixture_head_exports_its_most_probable_component(tiny_dataset, tmp_path):
    out = tmp_path / "mixture"
    cfg = TINY.with_overrides(steps=2, mixture=3, augment=False)
    report = train_route(tiny_dataset, out, cfg, seed=0, threads=1, command="test")
    assert report["config"]["mixture"] == 3
    head = tomllib.loads((out / "route_head.toml").read_text())
    # The host's contract is unchanged: one mean and one log-std of 4 each.
    assert [o["name"] for o in head["outputs"]] == ["mean", "log_std"]
    policy = RoutePolicy(cfg, (32, 32))
    policy.load_state_dict(torch.load(out / "route_policy.pt")["state_dict"])
    policy.eval()
    d = policy.encoder.out_dim
    feats = [np.random.rand(6, d).astype(np.float32) for _ in cfg.cameras]
    z = (np.random.rand(6, 1) * 0.1).astype(np.float32)
    s = ort.InferenceSession(str(out / "route_head.onnx"))
    got_mean, got_log_std = s.run(None, {"features_wrist45": feats[0], "features_wrist225": feats[1], "z": z})
    with torch.no_grad():
        mean, log_std, logits = policy.head.components([torch.from_numpy(f) for f in feats], torch.from_numpy(z))
    # Per dimension, the component of the largest weight.
    pick = logits.argmax(dim=1, keepdim=True)
    assert np.abs(got_mean - mean.gather(1, pick)[:, 0].numpy()).max() < 1e-4
    assert np.abs(got_log_std - log_std.gather(1, pick)[:, 0].numpy()).max() < 1e-4


def _low_input_head(tmp_path, tcp_in_clip: bool, presses: bool = False):
    """A tiny head trained with `cord_from` (and `tcp_in_clip`, `presses`), its manifest's
    inputs, and a function running its ONNX export on the low-dimensional inputs after z (in
    the graph's order), checked against PyTorch within 1e-4."""
    data = write_dataset(tmp_path / "ds", cord_from=True, tcp_in_clip=tcp_in_clip, presses=presses)
    d = load_route(data, ("wrist45",), cord_from=True, tcp_in_clip=tcp_in_clip, presses=presses)
    assert d.cord_from.shape == (len(d), 2)
    assert (d.tcp_in_clip.shape == (len(d), 3)) if tcp_in_clip else d.tcp_in_clip is None
    assert (d.presses.shape == (len(d), 1)) if presses else d.presses is None
    out = tmp_path / "head"
    cfg = TINY.with_overrides(steps=2, augment=False, cord_from=True, tcp_in_clip=tcp_in_clip, presses=presses)
    train_route(data, out, cfg, seed=0, threads=1, command="test")
    head = tomllib.loads((out / "route_head.toml").read_text())
    policy = RoutePolicy(cfg, (32, 32))
    policy.load_state_dict(torch.load(out / "route_policy.pt")["state_dict"])
    policy.eval()
    rng = np.random.default_rng(1)
    feats = {f"features_{c}": rng.random((6, policy.encoder.out_dim), dtype=np.float32) for c in cfg.cameras}
    z = (rng.random((6, 1)) * 0.1).astype(np.float32)
    s = ort.InferenceSession(str(out / "route_head.onnx"))

    def run(**low):
        got = s.run(None, {**feats, "z": z, **low})
        with torch.no_grad():
            want = policy.head([torch.from_numpy(f) for f in feats.values()],
                               torch.from_numpy(np.hstack([z] + list(low.values()))))
        for g, w in zip(got, want):
            assert np.abs(g - w.numpy()).max() < 1e-4
        return got[0]

    return [(i["name"], i["shape"]) for i in head["inputs"]], run


def test_a_head_that_reads_the_cords_direction_exports_it_as_an_input_of_its_own(tmp_path):
    inputs, run = _low_input_head(tmp_path, tcp_in_clip=False)
    assert inputs[-2:] == [("z", [-1, 1]), ("cord_from", [-1, 2])]
    left = np.tile(np.float32([[-0.6, 0.8]]), (6, 1))
    right = np.tile(np.float32([[-0.6, -0.8]]), (6, 1))
    # The input reaches the output: the cord from the other side changes the action.
    assert np.abs(run(cord_from=left) - run(cord_from=right)).max() > 1e-4


def test_a_head_that_reads_the_tcp_in_the_clips_frame_exports_it_after_the_cords_direction(tmp_path):
    inputs, run = _low_input_head(tmp_path, tcp_in_clip=True)
    assert inputs[-3:] == [("z", [-1, 1]), ("cord_from", [-1, 2]), ("tcp_in_clip", [-1, 3])]
    cord = np.tile(np.float32([[-0.6, 0.8]]), (6, 1))
    left = np.tile(np.float32([[0.03, 0.01, 0.0]]), (6, 1))
    right = np.tile(np.float32([[0.03, -0.01, 0.0]]), (6, 1))
    # The input reaches the output: a TCP on the other side of the slot changes the action.
    assert np.abs(run(cord_from=cord, tcp_in_clip=left) - run(cord_from=cord, tcp_in_clip=right)).max() > 1e-4


def test_a_head_that_reads_the_presses_exports_them_last(tmp_path):
    inputs, run = _low_input_head(tmp_path, tcp_in_clip=True, presses=True)
    assert inputs[-4:] == [("z", [-1, 1]), ("cord_from", [-1, 2]), ("tcp_in_clip", [-1, 3]), ("presses", [-1, 1])]
    cord = np.tile(np.float32([[-0.6, 0.8]]), (6, 1))
    pose = np.tile(np.float32([[0.03, 0.01, 0.0]]), (6, 1))
    first, retry = np.zeros((6, 1), np.float32), np.full((6, 1), 2.0, np.float32)
    # The input reaches the output: a retry is told from a first try.
    assert np.abs(run(cord_from=cord, tcp_in_clip=pose, presses=first)
                  - run(cord_from=cord, tcp_in_clip=pose, presses=retry)).max() > 1e-4


def test_the_presses_are_refused_on_a_dataset_that_lacks_them(tiny_dataset):
    with pytest.raises(DatasetError) as e:
        load_route(tiny_dataset, ("wrist45",), presses=True)
    assert "info.json" in str(e.value) and "observation.presses" in str(e.value) and "collect it again" in str(e.value)


def test_the_tcp_in_the_clips_frame_is_refused_on_a_dataset_that_lacks_it(tiny_dataset):
    with pytest.raises(DatasetError) as e:
        load_route(tiny_dataset, ("wrist45",), tcp_in_clip=True)
    assert "info.json" in str(e.value) and "observation.tcp_in_clip" in str(e.value) and "collect it again" in str(e.value)


def test_the_cords_direction_is_refused_on_a_dataset_that_lacks_it(tiny_dataset):
    with pytest.raises(DatasetError) as e:
        load_route(tiny_dataset, ("wrist45",), cord_from=True)
    assert "info.json" in str(e.value) and "observation.cord_from" in str(e.value) and "collect it again" in str(e.value)


def test_a_mixture_needs_a_component(tiny_dataset, tmp_path, capsys):
    from tether_train.__main__ import main

    with pytest.raises(SystemExit):
        main(["route", "--data", str(tiny_dataset), "--out", str(tmp_path / "m"), "--mixture", "0"])
    assert "--mixture 0" in capsys.readouterr().err
    with pytest.raises(ValueError, match="component"):
        RoutePolicy(TINY.with_overrides(mixture=0))


def test_noise_on_the_tcp_in_the_clips_frame_moves_only_that_input_and_only_in_training(tmp_path):
    data = write_dataset(tmp_path / "ds", cord_from=True, tcp_in_clip=True, presses=True)
    d = load_route(data, ("wrist45",), cord_from=True, tcp_in_clip=True, presses=True)
    cfg = TINY.with_overrides(augment=False, cameras=("wrist45",), cord_from=True, tcp_in_clip=True,
                              tcp_in_clip_noise=(0.01, 0.02, 0.1), presses=True)
    rows = np.arange(len(d))
    b = Batcher(d, rows, cfg, np.random.default_rng(0), (1.0, 1.0, 1.0, 1.0))
    exact = b.low[rows]
    _, val, _ = b.batch(rows, augment=False)
    _, noisy, _ = b.batch(rows, augment=True)
    assert np.array_equal(val.numpy(), exact)
    # z, the cord's direction and the presses untouched; the pose moved by about the asked
    # spread per column.
    assert np.array_equal(noisy.numpy()[:, :3], exact[:, :3])
    assert np.array_equal(noisy.numpy()[:, 6:], exact[:, 6:])
    spread = (noisy.numpy()[:, 3:6] - exact[:, 3:6]).std(axis=0)
    assert np.allclose(spread, [0.01, 0.02, 0.1], rtol=0.5), spread
    assert np.array_equal(b.low[rows], exact), "the dataset's own poses are not changed"


def test_pose_noise_without_the_pose_input_is_refused():
    from tether_train.__main__ import main

    with pytest.raises(SystemExit) as e:
        main(["route", "--data", "x", "--out", "y", "--tcp-in-clip-noise", "0.01,0.01,0.1"])
    assert e.value.code == 2
    with pytest.raises(SystemExit):
        main(["route", "--data", "x", "--out", "y", "--tcp-in-clip", "--tcp-in-clip-noise", "0.01,-1,0.1"])
