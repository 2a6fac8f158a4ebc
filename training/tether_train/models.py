"""The networks: a ResNet18-GroupNorm image encoder and the route head (tanh-Gaussian)."""

from __future__ import annotations

import math

import torch
from torch import nn
import torch.nn.functional as F

from .config import SPATIAL


class BasicBlock(nn.Module):
    """ResNet's two-convolution residual block, with GroupNorm."""

    def __init__(self, cin: int, cout: int, stride: int, groups: int):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.norm1 = nn.GroupNorm(min(groups, cout), cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.norm2 = nn.GroupNorm(min(groups, cout), cout)
        self.down = None
        if stride != 1 or cin != cout:
            self.down = nn.Sequential(
                nn.Conv2d(cin, cout, 1, stride, bias=False), nn.GroupNorm(min(groups, cout), cout)
            )

    def forward(self, x):
        y = F.relu(self.norm1(self.conv1(x)))
        y = self.norm2(self.conv2(y))
        return F.relu(y + (x if self.down is None else self.down(x)))


class SpatialSoftmax(nn.Module):
    """Learned keypoints of a feature map: each of `k` maps (a 1x1 convolution of it) as a
    softmax over positions, and that softmax's expected (x, y) in [-1, 1]; output 2k wide."""

    def __init__(self, channels: int, k: int, grid: tuple[int, int]):
        super().__init__()
        # The convolution's scale is the softmax's temperature, so it is learned with it.
        self.conv = nn.Conv2d(channels, k, 1)
        h, w = grid
        ys, xs = torch.meshgrid(torch.linspace(-1.0, 1.0, h), torch.linspace(-1.0, 1.0, w), indexing="ij")
        self.register_buffer("pos", torch.stack([xs.flatten(), ys.flatten()], dim=1), persistent=False)

    def forward(self, x):
        p = torch.softmax(self.conv(x).flatten(2), dim=-1)  # n, k, h*w
        return (p @ self.pos).flatten(1)  # n, 2k: x0, y0, x1, y1, ...


class Encoder(nn.Module):
    """ResNet18 (2-2-2-2 blocks) with GroupNorm, no pretrained weights; images in [0, 1],
    NCHW; output: the last feature map (8 * width channels) averaged over space, flattened, or
    averaged with the coordinates of learned keypoints appended."""

    def __init__(self, width: int = 64, groups: int = 32, spatial: str = "average",
                 image_size: tuple[int, int] = (128, 128), keypoints: int = 32, keypoint_stage: int = 4):
        super().__init__()
        if spatial not in SPATIAL:
            raise ValueError(f"spatial aggregation {spatial!r}: expected one of {SPATIAL}")
        if spatial == "keypoints" and keypoints < 1:
            raise ValueError(f"spatial aggregation 'keypoints' needs at least one keypoint, got {keypoints}")
        if keypoint_stage not in (1, 2, 3, 4):
            raise ValueError(f"keypoint stage {keypoint_stage}: expected 1-4 (the ResNet stage whose map they read)")
        self.spatial = spatial
        w = width
        self.stem = nn.Sequential(
            nn.Conv2d(3, w, 7, 2, 3, bias=False),
            nn.GroupNorm(min(groups, w), w),
            nn.ReLU(),
            nn.MaxPool2d(3, 2, 1),
        )
        layers = []
        cin = w
        for i, cout in enumerate([w, 2 * w, 4 * w, 8 * w]):
            stride = 1 if i == 0 else 2
            layers += [BasicBlock(cin, cout, stride, groups), BasicBlock(cout, cout, 1, groups)]
            cin = cout
        self.layers = nn.Sequential(*layers)
        self.out_dim = 8 * w
        # The last map's grid follows from the strides (1/32 of the image, rounded up).
        grid = (math.ceil(image_size[0] / 32), math.ceil(image_size[1] / 32))
        if spatial == "flatten":
            # Where things are in the image survives flattening, not averaging: the lateral
            # aim needs it.
            self.out_dim *= grid[0] * grid[1]
        elif spatial == "keypoints":
            # Averaging keeps what is seen (the selector reads these features too); the
            # keypoints add where, finer than the grid's cells (a softmax's expectation), read
            # from the last map or an earlier, finer one (stage s: 1/2^(s+1) of the image).
            scale = 2 ** (keypoint_stage + 1)
            kgrid = (math.ceil(image_size[0] / scale), math.ceil(image_size[1] / scale))
            self.keypoints = SpatialSoftmax(w * 2 ** (keypoint_stage - 1), keypoints, kgrid)
            self.out_dim += 2 * keypoints
        # The block after which the keypoints' map is ready (each stage is two blocks).
        self.keypoint_block = 2 * keypoint_stage - 1

    def forward(self, image):
        x = self.stem(image)
        if self.spatial == "keypoints":
            for i, block in enumerate(self.layers):
                x = block(x)
                if i == self.keypoint_block:
                    points = self.keypoints(x)
            return torch.cat([x.mean(dim=(2, 3)), points], dim=1)
        x = self.layers(x)
        if self.spatial == "flatten":
            return x.flatten(1)
        return x.mean(dim=(2, 3))


class RouteHead(nn.Module):
    """Features of each camera and z -> mean and log-std of a Gaussian whose tanh is the
    normalised 4-D twist. With `mixture` K > 1 each dimension is a mixture of K such
    Gaussians, and the Gaussian it gives (forward, the exported graph) is, per dimension, the
    component of the largest weight. With `cord_from` the z input has two more columns, the
    way the cord comes in (RouteConfig.cord_from), and with `tcp_in_clip` three more after
    them, the TCP in the clip's estimated frame (RouteConfig.tcp_in_clip), and with `presses`
    one more last, the presses since the call began (RouteConfig.presses): each through its
    own layer."""

    def __init__(self, feat_dim: int, n_cameras: int, z_dim: int, hidden: int,
                 log_std_min: float, log_std_max: float, mixture: int = 1, cord_from: bool = False,
                 tcp_in_clip: bool = False, presses: bool = False):
        super().__init__()
        if mixture < 1:
            raise ValueError(f"mixture {mixture}: a head needs at least one component")
        self.mixture = mixture
        self.z = nn.Linear(1, z_dim)
        # K = 1 keeps the paper's 8 outputs (and its initial weights); K > 1: K means,
        # log-stds and logits for each of the 4 dimensions.
        self.mlp = nn.Sequential(
            nn.Linear(feat_dim * n_cameras + z_dim * (1 + int(cord_from) + int(tcp_in_clip) + int(presses)),
                      hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, 8 if mixture == 1 else 12 * mixture),
        )
        self.log_std_min = log_std_min
        self.log_std_max = log_std_max
        # Made last and only when used, so a head without it draws the same initial weights.
        self.cord = nn.Linear(2, z_dim) if cord_from else None
        self.pose = nn.Linear(3, z_dim) if tcp_in_clip else None
        self.presses = nn.Linear(1, z_dim) if presses else None
        # Metres and radians to about unit size (a TCP a few cm from the clip, within 45 deg).
        self.register_buffer("pose_scale", torch.tensor([20.0, 20.0, 2.0]), persistent=False)

    def components(self, features: list[torch.Tensor], z: torch.Tensor):
        """Every component: means, log-stds and mixing logits, each (batch, K, 4)."""
        low = [self.z(z[:, :1])]
        at = 1
        if self.cord is not None:
            low.append(self.cord(z[:, at:at + 2]))
            at += 2
        if self.pose is not None:
            low.append(self.pose(z[:, at:at + 3] * self.pose_scale))
            at += 3
        if self.presses is not None:
            low.append(self.presses(z[:, at:at + 1]))
        h = torch.cat(list(features) + low, dim=-1)
        out = self.mlp(h)
        k = self.mixture
        if k == 1:
            mean, log_std = out[:, None, :4], out[:, None, 4:]
            logits = torch.zeros_like(mean)
        else:
            mean, log_std, logits = out.reshape(-1, 3, k, 4).unbind(dim=1)
        return mean, torch.clamp(log_std, self.log_std_min, self.log_std_max), logits

    def forward(self, features: list[torch.Tensor], z: torch.Tensor):
        return self.pick(*self.components(features, z))

    def pick(self, mean, log_std, logits):
        """The Gaussian the policy acts on, from `components`: per dimension the most probable
        component (one side of a choice the demonstrations make both ways; a mean averaging
        them aims at neither)."""
        if self.mixture == 1:
            return mean[:, 0], log_std[:, 0]
        top = logits.argmax(dim=1, keepdim=True)
        return mean.gather(1, top)[:, 0], log_std.gather(1, top)[:, 0]


class RoutePolicy(nn.Module):
    """The encoder shared by every camera (or one encoder per camera), and the head."""

    def __init__(self, cfg, image_size: tuple[int, int] = (128, 128)):
        super().__init__()
        self.cameras = list(cfg.cameras)
        self.shared = cfg.shared_encoder
        if self.shared:
            self.encoder = Encoder(cfg.width, cfg.groups, cfg.spatial, image_size, cfg.keypoints, cfg.keypoint_stage)
            out_dim = self.encoder.out_dim
        else:
            # Created only for this ablation, so that the shared policy draws its initial
            # weights exactly as before and old runs reproduce bit for bit.
            self.encoders = nn.ModuleList(
                Encoder(cfg.width, cfg.groups, cfg.spatial, image_size, cfg.keypoints, cfg.keypoint_stage) for _ in self.cameras)
            out_dim = self.encoders[0].out_dim
        self.head = RouteHead(out_dim, len(self.cameras), cfg.z_dim, cfg.hidden,
                              cfg.log_std_min, cfg.log_std_max, cfg.mixture, cfg.cord_from, cfg.tcp_in_clip,
                              cfg.presses)

    def camera_encoders(self) -> list[tuple[str, "Encoder"]]:
        """The encoder of each camera, in camera order (the same module for all when shared)."""
        if self.shared:
            return [(c, self.encoder) for c in self.cameras]
        return list(zip(self.cameras, self.encoders))

    def features(self, images: list[torch.Tensor]) -> list[torch.Tensor]:
        """One feature batch per camera."""
        if self.shared:
            # One encoder call for all cameras (one batch), as the host does.
            n = images[0].shape[0]
            return list(self.encoder(torch.cat(images, dim=0)).split(n, dim=0))
        return [enc(x) for enc, x in zip(self.encoders, images)]

    def forward(self, images: list[torch.Tensor], z: torch.Tensor):
        return self.head(self.features(images), z)

    def components(self, images: list[torch.Tensor], z: torch.Tensor):
        """The head's mixture components (RouteHead.components)."""
        return self.head.components(self.features(images), z)


ACTION_EPS = 0.99  # normalised actions are clipped to +-0.99 so that atanh stays finite


def tanh_gaussian_log_prob_per_dim(mean, log_std, action):
    """Log-density of each dimension of `action` (in (-1, 1)) under tanh(Normal(mean,
    exp(log_std))): the dimensions are independent, so the joint one is their sum."""
    a = torch.clamp(action, -ACTION_EPS, ACTION_EPS)
    pre = torch.atanh(a)
    std = torch.exp(log_std)
    log_normal = -0.5 * ((pre - mean) / std) ** 2 - log_std - 0.5 * math.log(2 * math.pi)
    return log_normal - torch.log1p(-a * a)


def tanh_gaussian_log_prob(mean, log_std, action):
    """Log-density of `action` (in (-1, 1)) under tanh(Normal(mean, exp(log_std)))."""
    return tanh_gaussian_log_prob_per_dim(mean, log_std, action).sum(dim=-1)


def mixture_log_prob(mean, log_std, logits, action):
    """Log-density of `action` under the head's mixture: each dimension a mixture of
    tanh-Gaussians (means, log-stds and logits (batch, K, 4)), the dimensions independent."""
    per_dim = tanh_gaussian_log_prob_per_dim(mean, log_std, action[:, None, :])
    return torch.logsumexp(torch.log_softmax(logits, dim=1) + per_dim, dim=1).sum(dim=-1)
