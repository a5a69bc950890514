"""Losses: focal loss (Lin et al.) on logits for the quality head and the per-pixel approach map,
and a spatial-softmax cross-entropy for the approach map against a sub-pixel target.

FL(p_t) = -alpha_t (1 - p_t)^gamma log(p_t), with p_t = p for positives and 1 - p for negatives,
alpha_t = alpha for positives and 1 - alpha for negatives. Computed from logits with
``binary_cross_entropy_with_logits`` so it is stable for the very negative logits of stage 2.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from store.errors import ConfigError


@dataclass(frozen=True)
class FocalLossConfig:
    """alpha: weight of the positive class in [0, 1]; gamma >= 0: focusing exponent; scale > 0: factor on the mean."""

    alpha: float = 0.75
    gamma: float = 2.0
    scale: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.alpha <= 1.0:
            raise ConfigError(f"focal loss alpha must be in [0, 1], got {self.alpha!r}")
        if self.gamma < 0:
            raise ConfigError(f"focal loss gamma must be >= 0, got {self.gamma!r}")
        if self.scale <= 0:
            raise ConfigError(f"focal loss scale must be > 0, got {self.scale!r}")


def focal_loss(logits: torch.Tensor, targets: torch.Tensor, alpha: float = 0.75, gamma: float = 2.0) -> torch.Tensor:
    """Element-wise focal loss; logits and targets (0/1 floats) of the same shape -> that shape."""
    targets = targets.to(logits.dtype)
    ce = F.binary_cross_entropy_with_logits(logits, targets, reduction="none")
    p = torch.sigmoid(logits)
    p_t = p * targets + (1.0 - p) * (1.0 - targets)
    alpha_t = alpha * targets + (1.0 - alpha) * (1.0 - targets)
    return alpha_t * (1.0 - p_t).pow(gamma) * ce


def quality_loss(logits: torch.Tensor, labels: torch.Tensor, config: FocalLossConfig) -> torch.Tensor:
    """Stage 1: (N,) logits, (N,) labels (1 feasible) -> scalar mean focal loss x scale."""
    return config.scale * focal_loss(logits, labels, config.alpha, config.gamma).mean()


def one_hot_maps(target_uv: torch.Tensor, size: int) -> torch.Tensor:
    """(N, 2) crop pixels (col, row), sub-pixel -> (N, size, size) float maps with a 1 at each nearest pixel."""
    n = target_uv.shape[0]
    maps = torch.zeros(n, size, size, dtype=torch.float32, device=target_uv.device)
    col = torch.round(target_uv[:, 0].double()).long().clamp(0, size - 1)
    row = torch.round(target_uv[:, 1].double()).long().clamp(0, size - 1)
    maps[torch.arange(n, device=target_uv.device), row, col] = 1.0
    return maps


def heatmap_loss(
    logits: torch.Tensor, target_uv: torch.Tensor, config: FocalLossConfig, sigma_px: float = 0.0
) -> torch.Tensor:
    """Stage 2: (N, S, S) logits and (N, 2) positive pixels (col, row) -> scalar.

    The mean over all pixels of the focal loss against the one-positive-pixel maps, times
    ``config.scale`` (1000 in the paper: the unscaled mean is too small to train on).

    sigma_px > 0: the negatives next to the positive are penalised less, by ``(1 - g)^4`` with
    ``g`` a Gaussian of that sigma about the positive pixel (the penalty-reduced focal loss of
    keypoint heatmaps, CenterNet). The target stays one positive pixel; a peak one pixel off is
    no longer punished as hard as one across the crop, which trains much faster on few crops.
    """
    size = logits.shape[-1]
    targets = one_hot_maps(target_uv, size)
    loss = focal_loss(logits, targets, config.alpha, config.gamma)
    if sigma_px > 0:
        axis = torch.arange(size, device=logits.device, dtype=torch.float32)
        du = axis[None, None, :] - target_uv[:, 0, None, None].float()
        dv = axis[None, :, None] - target_uv[:, 1, None, None].float()
        g = torch.exp(-(du**2 + dv**2) / (2.0 * sigma_px**2))
        loss = loss * torch.where(targets > 0, torch.ones_like(g), (1.0 - g) ** 4)
    return config.scale * loss.mean()


def target_distributions(target_uv: torch.Tensor, size: int, sigma_px: float) -> torch.Tensor:
    """(N, 2) sub-pixel crop pixels (col, row) -> (N, S, S) float32 maps that each sum to 1.

    sigma_px > 0: a Gaussian of that sigma about the target sampled at the pixel centres;
    sigma_px = 0: the bilinear split of the target over its (up to) 4 nearest pixels. Either way
    the map's mean is the target itself (away from the crop's edge): no rounding to a pixel, so a
    dot at the centre of an even-sized crop (23.5 for 48 px) is not pulled half a pixel aside.
    """
    axis = torch.arange(size, dtype=torch.float32, device=target_uv.device)
    du = axis[None, :] - target_uv[:, 0:1].float()  # (N, S) over columns
    dv = axis[None, :] - target_uv[:, 1:2].float()  # (N, S) over rows
    if sigma_px > 0:
        wu, wv = torch.exp(-(du**2) / (2.0 * sigma_px**2)), torch.exp(-(dv**2) / (2.0 * sigma_px**2))
    else:
        wu, wv = (1.0 - du.abs()).clamp(min=0.0), (1.0 - dv.abs()).clamp(min=0.0)
    maps = wv[:, :, None] * wu[:, None, :]
    return maps / maps.sum(dim=(1, 2), keepdim=True).clamp(min=1e-12)


def heatmap_softmax_loss(logits: torch.Tensor, target_uv: torch.Tensor, sigma_px: float = 1.0) -> torch.Tensor:
    """Stage 2: (N, S, S) logits and (N, 2) sub-pixel targets (col, row) -> scalar.

    The cross-entropy between the spatial softmax of each map (one distribution over the S x S
    pixels: where the dot is) and :func:`target_distributions`, averaged over the batch. Unlike
    the per-pixel focal loss, the map is a calibrated distribution over the dot's place, so its
    per-axis median (:func:`model.approach.heatmap_medians`) is the estimate with the smallest
    expected error, also where the labels split between two sides of the analytic direction.
    """
    n, size = logits.shape[0], logits.shape[-1]
    targets = target_distributions(target_uv, size, sigma_px).reshape(n, -1)
    log_p = F.log_softmax(logits.reshape(n, -1).float(), dim=1)
    return -(targets * log_p).sum(dim=1).mean()
