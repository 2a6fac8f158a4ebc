"""Training configurations: `paper` (the paper's appendix table) and `cpu` (two cores, < 1 h)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass


# How the encoder may pool its last feature map (RouteConfig.spatial).
SPATIAL = ("average", "flatten", "keypoints")

# Which of RandAugment's ops a run draws from (RouteConfig.augment_ops).
AUGMENT_OPS = ("all", "photometric")


@dataclass(frozen=True)
class RouteConfig:
    """Everything that decides a route-policy training run."""

    name: str
    # Encoder: ResNet18 layout (2-2-2-2 basic blocks) with GroupNorm; `width` is the stem's
    # channels (64 in ResNet18), so features are 8 * width wide.
    width: int
    groups: int
    # How the last feature map becomes a vector (one of SPATIAL): "average" (the paper's and
    # the authors' default), "flatten" (the authors' code's other option: keeps where things
    # are) or "keypoints" (averaged, plus the coordinates of learned keypoints).
    spatial: str = "average"
    # Learned keypoints (spatial softmax) appended to the averaged features with spatial =
    # "keypoints" (robomimic's and Diffusion Policy's ResNet pooling; 32 is their default).
    keypoints: int = 32
    # Which ResNet stage's map the keypoints read (1-4; 4: the last, 1/32 of the image: 4 x 4 at
    # 128 px). An earlier, finer map (2: 16 x 16) localises what the aim needs: where the cord
    # crosses the slot, a few pixels in the wrist views (docs/experiments.md, "Where the
    # learned route aims").
    keypoint_stage: int = 4
    z_dim: int = 128  # z through a linear layer to 128 (issue #4; the authors' code uses 64)
    hidden: int = 256
    # Optimiser: Adam with decoupled weight decay, cosine decay to zero.
    lr: float = 3e-4
    weight_decay: float = 0.05
    betas: tuple[float, float] = (0.9, 0.99)
    batch: int = 512
    steps: int = 20_000
    log_std_min: float = -20.0
    log_std_max: float = 2.0
    augment: bool = True
    randaugment_ops: int = 2
    randaugment_magnitude: int = 9
    # RandAugment's ops drawn from: "all" (the paper) or "photometric" (no shear, translation
    # or rotation: the image positions that tell where things are survive).
    augment_ops: str = "all"
    cameras: tuple[str, ...] = ("wrist45", "wrist225")
    # One encoder for every camera (the paper's shared ResNet) or one per camera (its "no
    # shared ResNet" ablation).
    shared_encoder: bool = True
    recovery: bool = True
    # How actions are normalised to the policy's (-1, 1): "stats", per dimension from the
    # dataset's statistics (data.action_scale_from_stats), or "fixed", the one constant scale
    # the dataset records (0.08 m/s for every speed; before issue #6).
    action_norm: str = "stats"
    # beta-NLL (Seitzer et al., 2022): each dimension's log-likelihood weighted by its
    # predicted variance to the power beta (not differentiated), so a dimension the features do
    # not yet explain, whose variance grows, keeps its share of the gradient. 0: the plain NLL
    # of the paper, with which lateral steering was not learned from randomised images (one
    # 1600-step run each: lateral R^2 0.00 with plain NLL, 0.57 with beta 0.5; ARCHITECTURE.md).
    nll_beta: float = 0.5
    # Components of the head's Gaussian mixture (1: the paper's one Gaussian). Where the
    # demonstrations go either way from what the cameras show (the hook presses to the side
    # away from the cord's crossing), one Gaussian's mean averages the two; a mixture keeps
    # both and the policy acts on the most probable one.
    mixture: int = 1
    # The head also reads the way the cord comes into the clip (`observation.cord_from`: the
    # unit vector toward the clip routed before, in the gripper frame), from the task's clip
    # layout. Where the cord crosses a later clip's slot decides the hook's side, and the
    # wrist images tell it little better than chance (docs/experiments.md, sessions 27-33).
    cord_from: bool = False
    # The head also reads the TCP in the clip's estimated frame (`observation.tcp_in_clip`: x, y
    # along and across the slot, yaw relative to it), from the host's clip estimate. A blind
    # teacher pressing at the true pose routes 53 of 100 three-clip trials where the learned
    # route from the images alone routes 23 (docs/experiments.md, session 37).
    tcp_in_clip: bool = False
    # Gaussian noise (m along, m across, rad) added to each training sample's `tcp_in_clip`,
    # validation untouched. With the exact pose the head fits its labels from where the arm is
    # rather than from the images, and routes less (docs/experiments.md, session 38): the
    # copycat failure of cloning with a pose input, which noise on that input is meant to break.
    tcp_in_clip_noise: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # The head also reads the presses made since the route call began (`observation.presses`,
    # at most 3; the route plugin counts them by the same rule). The teacher retries closer to
    # the clip; from the images alone a retry looks like the first try and the learned route
    # presses again where it pressed before (docs/experiments.md, session 38).
    presses: bool = False
    eval_every: int = 200

    def with_overrides(self, **kw) -> "RouteConfig":
        """A copy with the given fields changed (None values ignored)."""
        return dataclasses.replace(self, **{k: v for k, v in kw.items() if v is not None})


# The paper's appendix: Adam, lr 3e-4, weight decay 0.05, betas 0.9/0.99, batch 512, cosine
# decay; ResNet18 with GroupNorm(32). Steps (not in the paper) from the authors' code: 20k.
PAPER = RouteConfig(name="paper", width=64, groups=32)

# Two cores, under an hour: the same architecture at a quarter of the width (features 128-d,
# about 1/16 of the multiply-adds), smaller batches, fewer steps, a higher learning rate.
CPU = RouteConfig(name="cpu", width=16, groups=8, lr=1e-3, batch=64, steps=6000, weight_decay=0.05)

# Seconds, for tests: tiny everything.
TINY = RouteConfig(name="tiny", width=4, groups=2, hidden=16, z_dim=8, lr=1e-3, batch=8, steps=4, eval_every=2)

CONFIGS = {c.name: c for c in (PAPER, CPU, TINY)}


@dataclass(frozen=True)
class SelectorConfig:
    """Everything that decides a selector-head training run (the paper's high-level policy)."""

    name: str
    # Head (DESIGN section 5, from the authors' code): image features -> Dense 256 + ReLU;
    # history tokens -> embedding (5 tokens x 4 dims) -> flatten -> Dense 256 + ReLU; z through
    # a linear layer; concatenated -> Dense 256 + ReLU -> 4 logits.
    hidden: int = 256
    embed_dim: int = 4
    z_dim: int = 64
    history: bool = True
    # Not the paper's: how each primitive of the history ended (1 succeeded, 2 not, 0 padding),
    # embedded beside its token. The paper's selector saw the clip from the side camera; ours
    # cannot resolve a cord in the clip from it (docs/experiments.md, session 35).
    outcomes: bool = False
    # Optimiser: the paper's table (Adam with weight decay, cosine decay to zero).
    lr: float = 3e-4
    weight_decay: float = 0.05
    betas: tuple[float, float] = (0.9, 0.99)
    batch: int = 128
    steps: int = 30_000
    augment: bool = True
    randaugment_ops: int = 2
    randaugment_magnitude: int = 9
    # 0: every training image through a fresh RandAugment at every step (the paper). K > 0:
    # K RandAugment variants of every image, encoded once before training; each step draws one
    # per image and camera. The encoder is frozen, so this is the same head on a fixed sample
    # of K augmentations, and a step costs no encoder pass (1/4 of the work of a step at the
    # cpu config's batch is RandAugment in Python, the rest the three encodes).
    augment_variants: int = 0
    cameras: tuple[str, ...] = ("wrist45", "wrist225", "side")
    val_fraction: float = 0.1
    eval_every: int = 200
    # Not the paper's: also the decisions of episodes the expert did not route through every
    # clip (a `--keep-failed` collection), where most routes that said "in" were not.
    include_failed: bool = False
    # Not the paper's: cameras whose features come from a small CNN trained with the head on
    # their pixels (exported as the `selector_encoder`), not from the frozen route encoder.
    # The frozen features of wrist225 tell a cord in the clip from one beside it with a linear
    # AUC of 0.85, a CNN trained on its pixels 0.997 (docs/experiments.md, session 44).
    own_encoder: tuple[str, ...] = ()
    own_dim: int = 64

    def with_overrides(self, **kw) -> "SelectorConfig":
        """A copy with the given fields changed (None values ignored)."""
        return dataclasses.replace(self, **{k: v for k, v in kw.items() if v is not None})


# The paper's table; 30k steps from the authors' code.
SELECTOR_PAPER = SelectorConfig(name="paper")
# Two cores, well under an hour: the paper's optimiser on features of 8 cached RandAugment
# variants per image (`augment_variants`), so only the encodes cost time. 2000 steps, not the
# paper's 30k: on 8 fixed variants the head overfits (validation loss 0.20 at step 200, 0.24 at
# 2000, 0.50 at 30k on data/hl_s; one run each, docs/experiments.md, session 42).
SELECTOR_CPU = SelectorConfig(name="cpu", augment_variants=8, steps=2000)
SELECTOR_TINY = SelectorConfig(name="tiny", hidden=16, z_dim=4, batch=8, steps=4, eval_every=2)

SELECTOR_CONFIGS = {c.name: c for c in (SELECTOR_PAPER, SELECTOR_CPU, SELECTOR_TINY)}
