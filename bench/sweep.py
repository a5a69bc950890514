"""A small measured sweep of the network's speed against its accuracy: crop size x channel widths,
and crop extent x encoding over several datasets made from the same scenes.

``python -m bench.sweep --data DATASET [DATASET ...] [--epochs E] [--max-minutes M] [--out sweep.json] [--only I ...]``

Every configuration trains stage 1 with the default recipe for the same number of epochs (and at
most ``--max-minutes``) on a dataset's crops resampled to its crop size
(:func:`model.data.resize_crops`), the same split by scene for all; then its validation AP /
ROC-AUC and its scoring speed (the fused inference copy, batches of 64, this machine) are
recorded. With one dataset the rows are :data:`CONFIGS` (sizes x widths); with several (e.g. the
same scenes cut at other extents or encodings by ``binpick dataset --crop-extent-m / --encoding``)
each dataset is trained at its own size with the default widths, and its crop configuration
(extent, encoding, area filter) is in its row. Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from bench.cnn import median_time
from model.checkpoint import Checkpoint
from model.crops import CropConfig
from model.data import load_stage, resize_crops
from model.device import set_threads
from model.inference import GraspModel
from model.net import NetConfig, build_net, count_flops
from model.train import train_stage
from model.train_config import named_config

CONFIGS: list[tuple[int, tuple[int, int, int, int]]] = [
    (32, (8, 16, 32, 64)),
    (48, (4, 8, 16, 32)),
    (48, (8, 16, 32, 64)),
    (48, (16, 32, 64, 128)),
]
#: timed only: crops larger than the dataset's would be up-sampled, with no more detail to learn from
SPEED_ONLY: list[tuple[int, tuple[int, int, int, int]]] = [(64, (8, 16, 32, 64)), (64, (16, 32, 64, 128))]


def scoring_speed(net, crop_size: int, repeats: int = 5, crop: CropConfig | None = None) -> float:
    """Crops per second of the inference path (median of ``repeats`` passes over 512 crops)."""
    import torch

    crop = crop or CropConfig(size_px=crop_size, extent=0.12)
    model = GraspModel(
        checkpoint=Checkpoint(net=net, crop=crop.to_dict(), gripper={}), crop=crop, device=torch.device("cpu")
    )
    shape = (512, crop.channels, crop_size, crop_size)
    crops = np.random.default_rng(0).uniform(-1, 1, shape).astype(np.float32)
    return 512 / median_time(lambda: model.score_crops(crops), repeats)


def _speed_row(config: NetConfig, net, crop: CropConfig | None = None) -> dict:
    """The columns every configuration has: its size, FLOPs, parameters and scoring speed."""
    row = {
        "crop_size": config.crop_size,
        "widths": list(config.widths),
        "mflop_per_crop": round(count_flops(config) / 1e6, 1),
        "params_k": round(sum(p.numel() for p in net.parameters()) / 1e3, 1),
        "score_crops_per_s": round(scoring_speed(net, config.crop_size, crop=crop), 1),
    }
    if crop is not None:
        row.update(extent=crop.extent, encoding=crop.encoding, antialias=crop.antialias)
    return row


def _trained_row(net, config: NetConfig, crop: CropConfig | None, data, epochs: int, max_minutes) -> dict:
    """Train stage 1 on ``data`` and return its speed and validation columns."""
    result = train_stage(
        net, data, named_config("default", 1, epochs=epochs, max_minutes=max_minutes, patience=None), progress=False
    )
    net.eval()
    return {
        **_speed_row(config, net, crop),
        "train_s": round(result.seconds, 1),
        "epochs": result.epochs_done,
        "val_ap": round(result.metrics["average_precision"], 4),
        "val_roc_auc": round(result.metrics["roc_auc"], 4),
        "val_accuracy": round(result.metrics["accuracy_at_0_5"], 4),
    }


def sweep_datasets(folders: list[Path], epochs: int, max_minutes: float | None) -> list[dict]:
    """One row per dataset: the default widths at the dataset's own crop configuration."""
    from model.data import read_meta

    rows = []
    for folder in folders:
        crop = CropConfig.from_dict(read_meta(folder).crop)
        data = load_stage(folder, 1)
        config = NetConfig(crop_size=crop.size_px, in_channels=crop.channels)
        row = {"data": str(folder), **_trained_row(build_net(config, seed=0), config, crop, data, epochs, max_minutes)}
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--data", type=Path, nargs="+", required=True)
    parser.add_argument("--epochs", type=int, default=4)
    parser.add_argument("--max-minutes", type=float, default=None)
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--only", type=int, nargs="*", default=None, help="indices into CONFIGS to train")
    args = parser.parse_args()
    set_threads(None)
    if len(args.data) > 1:
        rows = sweep_datasets(args.data, args.epochs, args.max_minutes)
        for r in rows:
            r["data_name"] = Path(r["data"]).name
        _finish(rows, DATASET_COLUMNS, args.out)
        return
    base = load_stage(args.data[0], 1)
    rows = []
    chosen = [CONFIGS[i] for i in args.only] if args.only is not None else CONFIGS
    for size, widths in chosen:
        data = resize_crops(base, size)
        config = NetConfig(crop_size=size, widths=widths, in_channels=base.channels)
        row = _trained_row(build_net(config, seed=0), config, None, data, args.epochs, args.max_minutes)
        rows.append(row)
        print(json.dumps(row), flush=True)
    for size, widths in SPEED_ONLY:
        config = NetConfig(crop_size=size, widths=widths)
        net = build_net(config, seed=0).eval()
        rows.append(
            {
                **_speed_row(config, net),
                "train_s": None,
                "epochs": 0,
                "val_ap": None,
                "val_roc_auc": None,
                "val_accuracy": None,
            }
        )
        print(json.dumps(rows[-1]), flush=True)
    _finish(rows, CONFIG_COLUMNS, args.out)


#: (header, row key) of the printed tables
CONFIG_COLUMNS = [("crop", "crop_size"), ("widths", "widths"), ("MFLOP/crop", "mflop_per_crop"),
                  ("params (k)", "params_k"), ("score crops/s", "score_crops_per_s"), ("train s", "train_s"),
                  ("epochs", "epochs"), ("val AP", "val_ap"), ("val ROC-AUC", "val_roc_auc")]  # fmt: skip
DATASET_COLUMNS = [("data", "data_name"), ("crop", "crop_size"), ("extent (m)", "extent"), ("encoding", "encoding"),
                   ("area filter", "antialias"), ("score crops/s", "score_crops_per_s"), ("train s", "train_s"),
                   ("val AP", "val_ap"), ("val ROC-AUC", "val_roc_auc")]  # fmt: skip


def _finish(rows: list[dict], columns: list[tuple[str, str]], out: Path | None) -> None:
    """Print ``rows`` as a Markdown table of ``columns`` and write them to ``out`` as JSON."""
    print("| " + " | ".join(h for h, _ in columns) + " |")
    print("|" + "---|" * len(columns))
    for r in rows:
        print("| " + " | ".join(str(r.get(k)) for _, k in columns) + " |")
    if out:
        out.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
