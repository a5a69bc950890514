"""The grasp CNN: one feature extractor, a grasp-quality head and a grasp-pose (approach) decoder.

Input: crops (N, C, S, S) float32, the normalised depth (C = 1) or depth and validity (C = 2) of
:mod:`model.crops`, the grasp rectangle centred and horizontal. Outputs are *logits*; apply a sigmoid for probabilities.

- feature extractor: a stem convolution, then 4 stages x 2 residual blocks, strides 1, 2, 2, 2
  (resolutions S, S/2, S/4, S/8), widths ``NetConfig.widths``.
- quality head: global max pooling of stage 4, dense 512, dense 256, dense 1 (the logit of
  "this grasp is feasible").
- pose decoder: 3 stages of (transposed convolution x2 up, concatenation with the extractor
  stage of the same size (stages 3, 2, 1, U-Net style), 2 residual blocks), then a 1x1
  convolution to one logit per pixel: (N, S, S), whose peak is the crop pixel of the approach
  vector's tip (METHOD.md).
- pose features (``NetConfig.pose_features``): "shared", the paper's: the decoder reads the
  quality path's extractor, frozen after stage 1; or "own": the decoder reads a second extractor
  of the same shape, started from stage 1's weights and trained with it in stage 2 (the quality
  path's features alone did not let the decoder beat the analytic direction). The quality path,
  which scores every candidate, is the same either way; only the top K pay for the second one.

ReLU inside, batch normalisation after every convolution of the residual blocks.
"""

from __future__ import annotations

import os

# Before torch starts its OpenMP pool: threads that sleep instead of spinning when they wait. On a
# small shared CPU the spinning default made convolutions 2-4x slower under load (measured).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import copy
import math
from dataclasses import asdict, dataclass, replace
from typing import Any

import torch
from torch import nn

from store.errors import ConfigError, check_fields

#: caps on a network's shape, checked before anything is allocated: a checkpoint description
#: asking for more is refused (the default net is 48 px, widths 8..64, dense 512 / 256).
MAX_CROP_SIZE = 512
MAX_WIDTH = 1024
MAX_DENSE = 8192
#: where the pose decoder's features come from (:class:`NetConfig`)
POSE_FEATURES = ("shared", "own")


def _integer_in(value: Any, low: int, high: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and low <= value <= high


@dataclass(frozen=True)
class NetConfig:
    """Shape of the network; stored with every checkpoint.

    crop_size: S, side of the square input crop and of the heatmap, pixels; a multiple of 8
        (three stride-2 stages and three x2 up-samplings must come back to S).
    widths: channels of the 4 extractor stages (the decoder mirrors stages 3, 2, 1).
    dense: units of the quality head's two dense layers (the paper: 512, 256).
    in_channels: input channels, the crop encoding's (:attr:`model.crops.CropConfig.channels`);
        1 for every checkpoint stored without the field.
    pose_features: "shared" (every checkpoint stored without the field) or "own" (see the module).
    """

    crop_size: int = 48
    widths: tuple[int, int, int, int] = (8, 16, 32, 64)
    dense: tuple[int, int] = (512, 256)
    in_channels: int = 1
    pose_features: str = "shared"

    def __post_init__(self) -> None:
        if not _integer_in(self.crop_size, 16, MAX_CROP_SIZE) or self.crop_size % 8:
            raise ConfigError(
                f"NetConfig.crop_size must be a multiple of 8 in 16..{MAX_CROP_SIZE}, got {self.crop_size!r}"
            )
        widths = tuple(self.widths)
        if len(widths) != 4 or not all(_integer_in(w, 1, MAX_WIDTH) for w in widths):
            raise ConfigError(f"NetConfig.widths must be 4 integers in 1..{MAX_WIDTH}, got {self.widths!r}")
        dense = tuple(self.dense)
        if len(dense) != 2 or not all(_integer_in(d, 1, MAX_DENSE) for d in dense):
            raise ConfigError(f"NetConfig.dense must be 2 integers in 1..{MAX_DENSE}, got {self.dense!r}")
        if not _integer_in(self.in_channels, 1, 8):
            raise ConfigError(f"NetConfig.in_channels must be an integer in 1..8, got {self.in_channels!r}")
        if self.pose_features not in POSE_FEATURES:
            raise ConfigError(f"NetConfig.pose_features must be 'shared' or 'own', got {self.pose_features!r}")
        object.__setattr__(self, "widths", widths)
        object.__setattr__(self, "dense", dense)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["widths"] = list(self.widths)
        d["dense"] = list(self.dense)
        if self.pose_features == "shared":
            del d["pose_features"]  # checkpoints written before the field read the same
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any], origin: str = "NetConfig") -> NetConfig:
        check_fields(data, cls, origin)
        values = dict(data)
        for key in ("widths", "dense"):
            if key in values:
                if not isinstance(values[key], list | tuple):
                    raise ConfigError(f"{origin}: {key} must be a list of integers, got {values[key]!r}")
                values[key] = tuple(values[key])
        try:
            return cls(**values)
        except ConfigError as error:
            raise ConfigError(f"{origin}: {error}") from None


class ResidualBlock(nn.Module):
    """conv3x3-BN-ReLU-conv3x3-BN plus a shortcut (1x1 conv + BN when the shape changes), then ReLU.

    (N, c_in, H, W) -> (N, c_out, H / stride, W / stride).
    """

    def __init__(self, c_in: int, c_out: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(c_out)
        self.relu = nn.ReLU(inplace=True)
        self.shortcut: nn.Module = nn.Identity()
        if stride != 1 or c_in != c_out:
            self.shortcut = nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride=stride, bias=False), nn.BatchNorm2d(c_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return self.relu(y + self.shortcut(x))


def _stage(c_in: int, c_out: int, stride: int) -> nn.Sequential:
    return nn.Sequential(ResidualBlock(c_in, c_out, stride), ResidualBlock(c_out, c_out))


class FeatureExtractor(nn.Module):
    """(N, C, S, S) -> the 4 stage outputs [(N, w1, S, S), (N, w2, S/2, S/2), (N, w3, S/4, S/4), (N, w4, S/8, S/8)]."""

    def __init__(self, widths: tuple[int, int, int, int], in_channels: int = 1) -> None:
        super().__init__()
        w1, w2, w3, w4 = widths
        stem = nn.Conv2d(in_channels, w1, 3, padding=1, bias=False)
        self.stem = nn.Sequential(stem, nn.BatchNorm2d(w1), nn.ReLU(inplace=True))
        self.stages = nn.ModuleList([_stage(w1, w1, 1), _stage(w1, w2, 2), _stage(w2, w3, 2), _stage(w3, w4, 2)])

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        outputs = []
        y = self.stem(x)
        for stage in self.stages:
            y = stage(y)
            outputs.append(y)
        return outputs


class QualityHead(nn.Module):
    """Stage-4 features (N, w4, h, w) -> (N,) feasibility logits: global max pool, dense, dense, dense 1."""

    def __init__(self, c_in: int, dense: tuple[int, int]) -> None:
        super().__init__()
        self.mlp = nn.Sequential(
            nn.Linear(c_in, dense[0]),
            nn.ReLU(inplace=True),
            nn.Linear(dense[0], dense[1]),
            nn.ReLU(inplace=True),
            nn.Linear(dense[1], 1),
        )

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        pooled = torch.amax(features, dim=(2, 3))
        return self.mlp(pooled).squeeze(1)


class UpStage(nn.Module):
    """x2 transposed convolution, concatenation with the skip, 2 residual blocks."""

    def __init__(self, c_in: int, c_skip: int, c_out: int) -> None:
        super().__init__()
        self.up = nn.ConvTranspose2d(c_in, c_out, 2, stride=2)
        self.blocks = nn.Sequential(ResidualBlock(c_out + c_skip, c_out), ResidualBlock(c_out, c_out))

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        return self.blocks(torch.cat([self.up(x), skip], dim=1))


class PoseDecoder(nn.Module):
    """The 4 extractor outputs -> (N, S, S) per-pixel logits of the approach dot."""

    def __init__(self, widths: tuple[int, int, int, int]) -> None:
        super().__init__()
        w1, w2, w3, w4 = widths
        self.ups = nn.ModuleList([UpStage(w4, w3, w3), UpStage(w3, w2, w2), UpStage(w2, w1, w1)])
        self.out = nn.Conv2d(w1, 1, 1)

    def forward(self, features: list[torch.Tensor]) -> torch.Tensor:
        y = features[3]
        for up, skip in zip(self.ups, (features[2], features[1], features[0]), strict=True):
            y = up(y, skip)
        return self.out(y).squeeze(1)

    def init_prior(self, num_pixels: int) -> None:
        """Last bias so every pixel starts at probability 1 / num_pixels (METHOD.md, stage 2)."""
        prior = 1.0 / num_pixels
        assert self.out.bias is not None
        nn.init.constant_(self.out.bias, -math.log((1.0 - prior) / prior))
        nn.init.normal_(self.out.weight, std=1e-3)


class GraspNet(nn.Module):
    """The whole network. ``forward`` gives both outputs; ``quality`` and ``heatmap`` one each."""

    def __init__(self, config: NetConfig) -> None:
        super().__init__()
        self.config = config
        self.extractor = FeatureExtractor(config.widths, config.in_channels)
        self.quality_head = QualityHead(config.widths[3], config.dense)
        self.pose_extractor: FeatureExtractor | None = None
        if config.pose_features == "own":
            self.pose_extractor = FeatureExtractor(config.widths, config.in_channels)
        self.pose_decoder = PoseDecoder(config.widths)
        self.pose_decoder.init_prior(config.crop_size**2)

    @property
    def pose_features(self) -> FeatureExtractor:
        """The extractor the pose decoder reads (its own, or the quality path's)."""
        return self.pose_extractor if self.pose_extractor is not None else self.extractor

    def own_pose_features(self) -> None:
        """Give the pose decoder its own extractor, a copy of the current one (in place; already
        own: nothing changes)."""
        if self.pose_extractor is not None:
            return
        device = next(self.extractor.parameters()).device
        self.pose_extractor = copy.deepcopy(self.extractor).to(device)
        self.config = replace(self.config, pose_features="own")

    def check_input(self, crops: torch.Tensor) -> None:
        s, c = self.config.crop_size, self.config.in_channels
        if crops.ndim != 4 or crops.shape[1:] != (c, s, s):
            raise ValueError(f"crops: expected (N, {c}, {s}, {s}), got {tuple(crops.shape)}")

    def quality(self, crops: torch.Tensor) -> torch.Tensor:
        """(N, C, S, S) -> (N,) feasibility logits (the extractor and the quality head only)."""
        return self.quality_head(self.extractor(crops)[3])

    def heatmap(self, crops: torch.Tensor) -> torch.Tensor:
        """(N, C, S, S) -> (N, S, S) approach-dot logits."""
        return self.pose_decoder(self.pose_features(crops))

    def forward(self, crops: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(N, C, S, S) -> (quality logits (N,), heatmap logits (N, S, S))."""
        features = self.extractor(crops)
        pose = features if self.pose_extractor is None else self.pose_extractor(crops)
        return self.quality_head(features[3]), self.pose_decoder(pose)


def build_net(config: NetConfig, seed: int | None = None) -> GraspNet:
    """A freshly initialised network; with ``seed`` the initial weights are reproducible."""
    if seed is None:
        return GraspNet(config)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return GraspNet(config)


def count_flops(config: NetConfig, part: str = "quality") -> int:
    """Multiply-adds x 2 for one crop through ``part`` ("quality": extractor + head; "heatmap": extractor + decoder).

    Counts convolutions, transposed convolutions and dense layers (the dominant terms).
    """
    net = GraspNet(config)
    total = 0

    def conv_hook(module: nn.Module, inputs: tuple[torch.Tensor, ...], output: torch.Tensor) -> None:
        nonlocal total
        if isinstance(module, nn.Conv2d | nn.ConvTranspose2d):
            k = module.kernel_size[0] * module.kernel_size[1]
            out_pixels = output.shape[2] * output.shape[3]
            if isinstance(module, nn.ConvTranspose2d):
                out_pixels = inputs[0].shape[2] * inputs[0].shape[3]
            total += 2 * k * module.in_channels * module.out_channels * out_pixels // module.groups
        elif isinstance(module, nn.Linear):
            total += 2 * module.in_features * module.out_features

    handles = [
        m.register_forward_hook(conv_hook)
        for m in net.modules()
        if isinstance(m, nn.Conv2d | nn.ConvTranspose2d | nn.Linear)
    ]
    net.eval()
    with torch.no_grad():
        x = torch.zeros(1, config.in_channels, config.crop_size, config.crop_size)
        if part == "quality":
            net.quality(x)
        elif part == "heatmap":
            net.heatmap(x)
        else:
            raise ValueError(f"part: expected 'quality' or 'heatmap', got {part!r}")
    for h in handles:
        h.remove()
    return total


def fuse_for_inference(net: GraspNet) -> GraspNet:
    """An eval-only copy with every batch norm folded into the convolution before it.

    Same outputs up to float rounding, fewer passes over memory (a measured speed-up on the CPU).
    The copy must not be trained.
    """
    from torch.nn.utils.fusion import fuse_conv_bn_eval

    fused = copy.deepcopy(net).eval()
    for module in fused.modules():
        if isinstance(module, ResidualBlock):
            module.conv1 = fuse_conv_bn_eval(module.conv1, module.bn1)  # type: ignore[assignment]
            module.conv2 = fuse_conv_bn_eval(module.conv2, module.bn2)  # type: ignore[assignment]
            module.bn1 = nn.Identity()  # type: ignore[assignment]
            module.bn2 = nn.Identity()  # type: ignore[assignment]
            if isinstance(module.shortcut, nn.Sequential):
                module.shortcut = fuse_conv_bn_eval(module.shortcut[0], module.shortcut[1])  # type: ignore[arg-type]
    for extractor in {id(e): e for e in (fused.extractor, fused.pose_features)}.values():
        stem = extractor.stem
        extractor.stem = nn.Sequential(fuse_conv_bn_eval(stem[0], stem[1]), stem[2])  # type: ignore[arg-type]
    return fused
