"""Scoring crops with a network while (and after) it trains: batched prediction, the validation
metrics of a stage (:mod:`model.metrics`), and the batch-norm recalibration before each evaluation."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from model.approach import PEAK
from model.data import CropSet
from model.metrics import approach_metrics, quality_metrics
from model.net import GraspNet


@torch.inference_mode()
def predict_batched(
    net: GraspNet, crops: np.ndarray, stage: int, device: torch.device, batch_size: int = 256
) -> np.ndarray:
    """(N, C, S, S) crops -> stage 1: (N,) probabilities; stage 2: (N, S, S) heatmap logits (float32)."""
    net.eval()
    outputs = []
    for start in range(0, len(crops), batch_size):
        x = torch.from_numpy(np.ascontiguousarray(crops[start : start + batch_size], dtype=np.float32)).to(device)
        y = torch.sigmoid(net.quality(x)) if stage == 1 else net.heatmap(x)
        outputs.append(y.float().cpu().numpy())
    if not outputs:
        s = crops.shape[-1]
        return np.zeros((0,) if stage == 1 else (0, s, s), np.float32)
    return np.concatenate(outputs)


def evaluate(
    net: GraspNet,
    data: CropSet,
    stage: int,
    device: torch.device,
    metres_per_px: float | None,
    length_m: float | None,
    decode: str = PEAK,
) -> dict[str, Any]:
    """Validation metrics of one stage on ``data`` (:mod:`model.metrics`); ``{"count": 0}`` when empty.

    metres_per_px / length_m: the crop's pixel size and the approach arrow's length in metres, for
    stage 2's angle metric (None: peak errors in pixels only); decode: how stage 2's maps are read
    (:data:`model.approach.DECODES`), as the trained model will read them.
    """
    if len(data) == 0:
        return {"count": 0}
    if stage == 1:
        assert data.label is not None
        return quality_metrics(predict_batched(net, data.crops, 1, device), data.label)
    assert data.target_uv is not None
    logits = predict_batched(net, data.crops, 2, device)
    return approach_metrics(logits, data.target_uv, metres_per_px, length_m, decode)


@torch.no_grad()
def recalibrate_batchnorm(
    net: GraspNet,
    crops: np.ndarray,
    device: torch.device,
    seed: int = 0,
    max_crops: int = 4096,
    batch_size: int = 256,
    extractor: torch.nn.Module | None = None,
) -> None:
    """Set every batch-norm layer's running statistics to the plain average over (a sample of) ``crops``.

    crops: (N, C, S, S); at most ``max_crops`` of them, drawn with ``seed``. The exponential running
    averages lag behind weights that change quickly (Adam, few steps), and the global max pool of
    the quality head magnifies any shift; averaging the statistics of the final weights over the
    training crops ("precise BN") removes the gap between train and eval mode. extractor: the one
    to recalibrate (default ``net.extractor``; stage 2 passes the pose decoder's own). Leaves
    ``net`` in eval mode (untouched when it has no batch-norm layer or there are no crops).
    """
    module: torch.nn.Module = net.extractor if extractor is None else extractor
    layers = [m for m in module.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    if not layers or len(crops) == 0:
        return
    rng = np.random.default_rng(seed)
    pick = np.sort(rng.permutation(len(crops))[:max_crops])
    saved = [(m, m.momentum) for m in layers]
    for m in layers:
        m.reset_running_stats()
        m.momentum = None  # cumulative average over the batches below
    module.train()
    for start in range(0, len(pick), batch_size):
        x = torch.from_numpy(np.ascontiguousarray(crops[pick[start : start + batch_size]], dtype=np.float32))
        module(x.to(device))
    for m, momentum in saved:
        m.momentum = momentum
    net.eval()
