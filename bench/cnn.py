"""CNN benchmarks for ``binpick bench`` (section ``cnn``): ``run(quick) -> dict``.

Keys:

- ``score_crops_per_s``: crops scored per second by the quality path (extractor + quality head,
  the inference copy of :class:`model.inference.GraspModel`), batches of 64, median of repeats.
- ``heatmap_crops_per_s``: the same for the pose decoder path.
- ``flop_fraction``: the scoring path's achieved FLOP rate (counted FLOPs per crop x crops/s)
  over this machine's measured float32 matrix-multiply rate (``matmul_gflops``, a 2048² x 2048²
  torch matmul, median).
- ``pipeline_200_ms``: a sample scene -> ranked 6-DoF grasps (sampling, crops, scores of 200
  candidates, pose decoder and lift for the top 10), median.
- ``train_crops_per_s``: stage-1 training steps (default recipe: batch 64, AdamW), crops per second.

The network is the committed default model when there is one, else a fresh network of the
default :class:`model.net.NetConfig`; ``cnn_model`` says which. ``cnn_compare`` holds the same keys
for the earlier default models kept beside it (``models/v2/``: the same quality path with the
decoder on the shared, frozen features; ``models/v1/``: the one-channel model), measured in the same
run, so old and new are compared on the same machine and load.
"""

from __future__ import annotations

import os

# Before torch starts its OpenMP pool: threads that sleep instead of spinning when they wait. On a
# small shared CPU the spinning default made convolutions 2-4x slower under load (measured).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from pathlib import Path
from typing import Any

import numpy as np
import torch

from bench.timing import median_s
from model.net import NetConfig, build_net, count_flops

ROOT = Path(__file__).resolve().parent.parent


def median_time(fn, repeats: int) -> float:
    """Median seconds of ``repeats`` calls of ``fn`` after one warm-up call."""
    return median_s(fn, repeats, warmup=True)


def matmul_gflops(n: int = 2048, repeats: int = 5) -> float:
    """Measured float32 GFLOP/s of an (n x n) @ (n x n) torch matmul on the CPU."""
    a = torch.randn(n, n)
    b = torch.randn(n, n)
    seconds = median_time(lambda: a @ b, repeats)
    return 2.0 * n**3 / seconds / 1e9


#: earlier default models kept for comparison: (name, folder)
EARLIER_MODELS = (("v2", ROOT / "models" / "v2"), ("v1", ROOT / "models" / "v1"))


def _model():
    from model.checkpoint import Checkpoint
    from model.crops import CropConfig
    from model.inference import DEFAULT_MODEL, GraspModel, load_model

    if (DEFAULT_MODEL / "model.json").exists():
        return load_model(DEFAULT_MODEL, device="cpu"), "default"
    config = NetConfig()
    crop = CropConfig(size_px=config.crop_size, extent=0.09)
    net = build_net(config, seed=0).eval()
    ckpt = Checkpoint(net=net, crop=crop.to_dict(), gripper={})
    return GraspModel(checkpoint=ckpt, crop=crop, device=torch.device("cpu")), "untrained NetConfig()"


def _pipeline_ms(model, repeats: int) -> tuple[float | None, str]:
    """Median ms of scene -> ranked grasps over 200 candidates on the first sample scene."""
    try:
        from model.gripper import Gripper
        from model.grippers import default_gripper_file
        from model.inference import predict_scene
        from model.sampling import SamplerConfig, sample_candidates
        from store.read import find_scenes, read_scene
    except ImportError as error:
        return None, f"missing: {error}"
    scenes = find_scenes(ROOT / "sample_scenes")
    if not scenes:
        return None, "no sample scenes"
    gripper = Gripper.load(default_gripper_file())
    scene = read_scene(scenes[0])

    def full():
        candidates = _cap(sample_candidates(scene, gripper, SamplerConfig()), 200)
        return predict_scene(scene, model, gripper, top_k=10, candidates=candidates)

    n = len(full().candidates)
    seconds = median_time(full, repeats)
    return seconds * 1000.0, f"{scenes[0].name}, {n} candidates"


def _cap(candidates, n: int):
    return candidates.subset(np.arange(n)) if len(candidates) > n else candidates


def _train_crops_per_s(config: NetConfig, steps: int) -> float:
    from model.loss import FocalLossConfig, quality_loss

    net = build_net(config, seed=0).train()
    opt = torch.optim.AdamW(list(net.extractor.parameters()) + list(net.quality_head.parameters()), lr=1e-3)
    s = config.crop_size
    x = torch.randn(64, config.in_channels, s, s)
    y = (torch.rand(64) > 0.5).float()
    focal = FocalLossConfig()

    def step():
        loss = quality_loss(net.quality(x), y, focal)
        opt.zero_grad()
        loss.backward()
        opt.step()

    seconds = median_time(step, steps)
    return 64.0 / seconds


def measure(model, quick: bool) -> dict[str, Any]:
    """The speed keys of one loaded model (see the module docstring)."""
    repeats = 3 if quick else 10
    config = model.net.config
    s = config.crop_size
    shape = (256 if quick else 1024, config.in_channels, s, s)
    crops = np.random.default_rng(0).uniform(-1, 1, size=shape).astype(np.float32)
    score_s = median_time(lambda: model.score_crops(crops), repeats)
    heat_s = median_time(lambda: model.heatmaps(crops[:256]), max(2, repeats // 2))
    score_rate = len(crops) / score_s
    pipeline_ms, pipeline_what = _pipeline_ms(model, 3 if quick else 7)
    return {
        "cnn_net": config.to_dict(),
        "cnn_crop": model.crop.to_dict(),
        "score_crops_per_s": round(score_rate, 1),
        "heatmap_crops_per_s": round(256 / heat_s, 1),
        "score_mflop_per_crop": round(count_flops(config, "quality") / 1e6, 2),
        "pipeline_200_ms": None if pipeline_ms is None else round(pipeline_ms, 1),
        "pipeline_200_scene": pipeline_what,
        "train_crops_per_s": round(_train_crops_per_s(config, 3 if quick else 10), 1),
    }


def run(quick: bool = False) -> dict[str, Any]:
    from model.device import set_threads
    from model.inference import load_model

    threads = set_threads(None)
    model, which = _model()
    out = {"cnn_model": which, "cnn_threads": threads, **measure(model, quick)}
    gflops = matmul_gflops(repeats=3 if quick else 7)
    out["matmul_gflops"] = round(gflops, 1)
    out["flop_fraction"] = round(out["score_mflop_per_crop"] * 1e6 * out["score_crops_per_s"] / (gflops * 1e9), 4)
    out["cnn_compare"] = {
        name: measure(load_model(folder, device="cpu"), quick)
        for name, folder in EARLIER_MODELS
        if (folder / "model.json").is_file()
    }
    return out
