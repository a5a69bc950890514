"""Regenerate ``tiny_net.npz``: outputs of a tiny GraspNet with fixed seeds.

Run from the repository root: ``.venv/bin/python tests/model/golden/make_golden.py``. Only do so
when a change to the network is intended; the golden test then checks that nothing else moved.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from model.net import NetConfig, build_net

TINY = NetConfig(crop_size=16, widths=(2, 4, 4, 8), dense=(8, 4))
SEED = 1234
OUT = Path(__file__).with_name("tiny_net.npz")


def golden_inputs() -> np.ndarray:
    """(3, 1, 16, 16) float32 crops in [-1, 1]."""
    rng = np.random.default_rng(SEED)
    return np.clip(rng.normal(0.0, 0.5, size=(3, 1, TINY.crop_size, TINY.crop_size)), -1, 1).astype(np.float32)


def golden_outputs(crops: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    net = build_net(TINY, seed=SEED).eval()
    with torch.no_grad():
        quality, heatmap = net(torch.from_numpy(crops))
    return quality.numpy(), heatmap.numpy()


def main() -> None:
    crops = golden_inputs()
    quality, heatmap = golden_outputs(crops)
    np.savez_compressed(OUT, crops=crops, quality=quality, heatmap=heatmap)
    print(f"wrote {OUT}: quality {quality.round(5).tolist()}")


if __name__ == "__main__":
    main()
