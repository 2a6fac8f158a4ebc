"""The selector head: loading decisions, learning from the history, export and its manifest."""

from __future__ import annotations

import tomllib

import numpy as np
import onnxruntime as ort
import pytest
import torch

from conftest import VOCABULARY, write_dataset, write_selector_dataset
from tether_train.config import SELECTOR_TINY
from tether_train.data import DatasetError
from tether_train.train_selector import SelectorHead, load_selector, train_selector


def test_loads_decisions_with_history_and_labels(tmp_path):
    d = load_selector(write_selector_dataset(tmp_path / "s", episodes=2, decisions=3), ("wrist45", "side"))
    assert len(d) == 12 and d.episodes == 2
    assert d.history.shape == (12, 6) and d.history.dtype == np.int64
    assert d.vocabulary == VOCABULARY
    assert d.relabelled.sum() == 6
    assert set(d.images) == {"wrist45", "side"}


def test_episodes_not_routed_are_left_out_unless_asked_for(tmp_path):
    root = write_selector_dataset(tmp_path / "s", episodes=3, decisions=2, failed=(1,))
    d = load_selector(root, ("wrist45",))
    assert d.episodes == 2 and set(d.episode.tolist()) == {0, 2}
    d = load_selector(root, ("wrist45",), include_failed=True)
    assert d.episodes == 3 and set(d.episode.tolist()) == {0, 1, 2} and len(d) == 12


def test_a_route_dataset_is_refused_naming_the_file(tmp_path):
    with pytest.raises(DatasetError, match="info.json.*not a selector dataset"):
        load_selector(write_dataset(tmp_path / "r"), ("wrist45",))


def test_the_head_learns_what_only_the_history_says_and_cannot_without_it(tmp_path, tiny_encoder):
    """The labels follow from the last primitive alone and the images are noise: with the
    history input the head learns the rule, without it (the paper's ablation) it cannot."""
    data = write_selector_dataset(tmp_path / "s", episodes=10, decisions=12)
    cfg = SELECTOR_TINY.with_overrides(steps=300, eval_every=100, batch=32, lr=3e-3, augment=False, val_fraction=0.3)
    with_h = train_selector(data, tiny_encoder, tmp_path / "h", cfg, seed=0, threads=1, command="test")
    without = train_selector(data, tiny_encoder, tmp_path / "n", cfg.with_overrides(history=False), seed=0,
                             threads=1, command="test")
    acc = with_h["history"]["val_decision_accuracy"][-1]
    acc_n = without["history"]["val_decision_accuracy"][-1]
    assert acc > 0.95, with_h["history"]["val_decision_accuracy"]
    assert acc_n < 0.8, without["history"]["val_decision_accuracy"]
    conf = np.asarray(with_h["history"]["confusion"][-1])
    assert conf.shape == (4, 4) and conf.sum() == with_h["val_rows"] // 2
    assert (tmp_path / "h" / "selector_report.png").is_file()


def test_the_head_reads_how_the_history_ended_and_cannot_without_it(tmp_path, tiny_encoder):
    """After a primitive that did not succeed the label repeats it, after one that did it is
    the next: with --outcomes the head learns that, with the history alone it cannot."""
    data = write_selector_dataset(tmp_path / "s", episodes=20, decisions=12, outcomes=True)
    # Wider than the history test's head: the rule joins two inputs, and 16 units memorise the
    # noise images first (0.81 held out with 10 episodes).
    cfg = SELECTOR_TINY.with_overrides(steps=300, eval_every=100, batch=32, lr=3e-3, augment=False, val_fraction=0.3,
                                       hidden=32)
    with_o = train_selector(data, tiny_encoder, tmp_path / "o", cfg.with_overrides(outcomes=True), seed=0, threads=1,
                            command="test")
    without = train_selector(data, tiny_encoder, tmp_path / "h", cfg, seed=0, threads=1, command="test")
    acc = with_o["history"]["val_decision_accuracy"][-1]
    acc_h = without["history"]["val_decision_accuracy"][-1]
    assert acc > 0.95, with_o["history"]["val_decision_accuracy"]
    assert acc_h < 0.8, without["history"]["val_decision_accuracy"]


def test_a_dataset_without_the_endings_is_refused_for_outcomes(tmp_path):
    with pytest.raises(DatasetError, match="info.json.*history_outcome.*collect it again"):
        load_selector(write_selector_dataset(tmp_path / "s", episodes=2, decisions=3), ("wrist45",), outcomes=True)


def test_the_exported_head_with_outcomes_gives_pytorchs_logits(tmp_path, tiny_encoder):
    data = write_selector_dataset(tmp_path / "s", episodes=3, decisions=4, outcomes=True)
    out = tmp_path / "m"
    cfg = SELECTOR_TINY.with_overrides(outcomes=True)
    train_selector(data, tiny_encoder, out, cfg, seed=1, threads=1, command="test")
    m = tomllib.loads((out / "selector_head.toml").read_text())
    names = [i["name"] for i in m["inputs"]]
    assert names == ["features_wrist45", "features_wrist225", "features_side", "history", "z", "history_outcome"]
    assert "outcome_tokens" in m["selector"]
    saved = torch.load(out / "selector_head.pt", weights_only=False)
    head = SelectorHead(m["inputs"][0]["shape"][1], 3, 4, cfg)
    head.load_state_dict(saved["state_dict"])
    head.eval()
    rng = np.random.default_rng(0)
    d = m["inputs"][0]["shape"][1]
    feats = [rng.standard_normal((4, d)).astype(np.float32) for _ in range(3)]
    hist = np.array([[0, 0, 0, 0, 1, 2]] * 4, dtype=np.float32)
    ended = np.array([[0, 0, 0, 0, 1, 1], [0, 0, 0, 0, 1, 2], [0, 0, 0, 0, 2, 1], [0, 0, 0, 0, 2, 2]], dtype=np.float32)
    z = np.full((4, 1), 0.05, dtype=np.float32)
    s = ort.InferenceSession(str(out / "selector_head.onnx"))
    got = s.run(None, dict(zip(names, feats + [hist, z, ended])))[0]
    with torch.no_grad():
        want = head([torch.from_numpy(f) for f in feats], torch.from_numpy(hist), torch.from_numpy(z),
                    torch.from_numpy(ended)).numpy()
    assert np.abs(got - want).max() < 1e-4
    # The same history with other endings gives other logits: the input is read.
    assert np.abs(got[0] - got[1]).max() > 1e-6


def test_the_exported_head_gives_pytorchs_logits(tmp_path, tiny_encoder):
    data = write_selector_dataset(tmp_path / "s", episodes=3, decisions=4)
    out = tmp_path / "m"
    train_selector(data, tiny_encoder, out, SELECTOR_TINY, seed=1, threads=1, command="test")
    m = tomllib.loads((out / "selector_head.toml").read_text())
    assert m["model"]["kind"] == "selector_head" and m["model"]["trained_with"] == "test"
    assert m["head"]["cameras"] == ["wrist45", "wrist225", "side"]
    assert m["selector"]["vocabulary"] == VOCABULARY and m["selector"]["history_length"] == 6
    assert len(m["selector"]["encoder_sha256"]) == 64
    names = [i["name"] for i in m["inputs"]]
    assert names == ["features_wrist45", "features_wrist225", "features_side", "history", "z"]
    saved = torch.load(out / "selector_head.pt", weights_only=False)
    head = SelectorHead(m["inputs"][0]["shape"][1], 3, 4, SELECTOR_TINY)
    head.load_state_dict(saved["state_dict"])
    head.eval()
    rng = np.random.default_rng(0)
    d = m["inputs"][0]["shape"][1]
    feats = [rng.standard_normal((5, d)).astype(np.float32) for _ in range(3)]
    hist = np.array([[0, 0, 0, 0, 0, 0], [0, 0, 0, 0, 1, 2], [1, 2, 2, 1, 2, 2], [2, 2, 3, 1, 2, 4], [0, 0, 0, 1, 1, 1]],
                    dtype=np.float32)
    z = rng.uniform(0, 0.1, (5, 1)).astype(np.float32)
    s = ort.InferenceSession(str(out / "selector_head.onnx"))
    got = s.run(None, dict(zip(names, feats + [hist, z])))[0]
    with torch.no_grad():
        want = head([torch.from_numpy(f) for f in feats], torch.from_numpy(hist), torch.from_numpy(z)).numpy()
    assert np.abs(got - want).max() < 1e-4
    # The directory is a whole models directory for the hierarchy: the encoder now encodes
    # every camera either head reads, the route head beside the selector's.
    enc = tomllib.loads((out / "encoder.toml").read_text())
    assert enc["image"]["cameras"] == ["wrist45", "wrist225", "side"]
    assert (out / "encoder.onnx").read_bytes() == (tiny_encoder / "encoder.onnx").read_bytes()
    assert (out / "route_head.toml").is_file()


def test_a_stopped_selector_run_resumes_to_the_uninterrupted_weights(tmp_path, tiny_encoder):
    data = write_selector_dataset(tmp_path / "s", episodes=3, decisions=4)
    cfg = SELECTOR_TINY.with_overrides(steps=6, augment=True, eval_every=2)
    whole = train_selector(data, tiny_encoder, tmp_path / "w", cfg, seed=2, threads=1, command="t")
    assert train_selector(data, tiny_encoder, tmp_path / "r", cfg, seed=2, threads=1, stop_after=3) == {"stopped_at": 3}
    resumed = train_selector(data, tiny_encoder, tmp_path / "r", cfg, seed=2, threads=1, command="t", resume=True)
    assert resumed["history"] == whole["history"]
    a = torch.load(tmp_path / "w" / "selector_head.pt", weights_only=False)["state_dict"]
    b = torch.load(tmp_path / "r" / "selector_head.pt", weights_only=False)["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_cached_augmented_features_give_the_same_head_as_encoding_them_again(tmp_path, tiny_encoder):
    """K RandAugment variants per image are encoded once and kept: a second run on the same
    data reads them and ends with the weights of the run that computed them."""
    data = write_selector_dataset(tmp_path / "s", episodes=3, decisions=4)
    cfg = SELECTOR_TINY.with_overrides(steps=6, augment=True, augment_variants=2)
    cache = tmp_path / "cache"
    train_selector(data, tiny_encoder, tmp_path / "a", cfg, seed=3, threads=1, command="test", cache=cache)
    files = list(cache.glob("*.npz"))
    assert len(files) == 1
    with np.load(files[0]) as f:
        v = f["variants_side"]
        assert v.shape[0] == 2 and not np.allclose(v[0], v[1]), "the variants are different augmentations"
        assert not np.allclose(v[0], f["clean_side"])
    train_selector(data, tiny_encoder, tmp_path / "b", cfg, seed=3, threads=1, command="test", cache=cache)
    uncached = tmp_path / "c"
    train_selector(data, tiny_encoder, uncached, cfg, seed=3, threads=1, command="test", cache=None)
    a, b, c = (torch.load(tmp_path / d / "selector_head.pt", weights_only=False)["state_dict"] for d in "abc")
    for k in a:
        assert torch.equal(a[k], b[k]) and torch.equal(a[k], c[k]), k
    # Another seed draws other variants: a cache entry of its own.
    train_selector(data, tiny_encoder, tmp_path / "d", cfg, seed=4, threads=1, command="test", cache=cache)
    assert len(list(cache.glob("*.npz"))) == 2


def test_an_own_encoder_is_trained_with_the_head_and_exported_beside_it(tmp_path, tiny_encoder):
    """`--own-encoder wrist225`: that camera's features come from a CNN trained with the head on
    its pixels, exported as `selector_encoder`; ONNX Runtime gives PyTorch's features and
    logits, the head's manifest names the encoder of each camera, and the frozen encoder keeps
    encoding what the route head reads."""
    from tether_train.train_selector import OwnEncoder

    data = write_selector_dataset(tmp_path / "s", episodes=3, decisions=4)
    out = tmp_path / "m"
    cfg = SELECTOR_TINY.with_overrides(own_encoder=("wrist225",), own_dim=8, steps=3)
    train_selector(data, tiny_encoder, out, cfg, seed=1, threads=1, command="test")
    m = tomllib.loads((out / "selector_head.toml").read_text())
    assert m["head"]["encoder"] == ["encoder", "selector_encoder", "encoder"]
    assert [i["shape"][1] for i in m["inputs"][:3]] == [m["inputs"][0]["shape"][1], 8, m["inputs"][0]["shape"][1]]
    own_toml = tomllib.loads((out / "selector_encoder.toml").read_text())
    assert own_toml["model"]["kind"] == "encoder" and own_toml["image"]["cameras"] == ["wrist225"]
    import hashlib
    assert m["selector"]["own_encoder"] == "selector_encoder"
    assert m["selector"]["own_encoder_sha256"] == hashlib.sha256((out / "selector_encoder.onnx").read_bytes()).hexdigest()
    # The route head still reads wrist225 from the frozen encoder.
    assert "wrist225" in tomllib.loads((out / "encoder.toml").read_text())["image"]["cameras"]
    saved = torch.load(out / "selector_head.pt", weights_only=False)
    own = OwnEncoder(8)
    own.load_state_dict(saved["own_encoder"])
    own.eval()
    rng = np.random.default_rng(0)
    h, w = own_toml["image"]["height"], own_toml["image"]["width"]
    pixels = rng.integers(0, 256, (3, 3, h, w)).astype(np.float32) / 255.0
    got = ort.InferenceSession(str(out / "selector_encoder.onnx")).run(None, {"image": pixels})[0]
    with torch.no_grad():
        want = own(torch.from_numpy(pixels)).numpy()
    assert got.shape == (3, 8) and np.abs(got - want).max() < 1e-4
    # The trained encoder is not the untrained one: it learned.
    assert any(not torch.equal(v, OwnEncoder(8).state_dict()[k]) for k, v in saved["own_encoder"].items()
               if v.dtype.is_floating_point)


def test_an_own_encoder_camera_the_head_does_not_read_is_refused(tmp_path, tiny_encoder):
    data = write_selector_dataset(tmp_path / "s", episodes=2, decisions=2)
    cfg = SELECTOR_TINY.with_overrides(own_encoder=("top",))
    with pytest.raises(DatasetError, match="--own-encoder top"):
        train_selector(data, tiny_encoder, tmp_path / "m", cfg, seed=1, threads=1, command="test")
