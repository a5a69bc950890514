"""Checkpoints: a folder with ``model.safetensors`` (weights, loaded without executing code) and
``model.json`` (everything needed to use and reproduce the weights).

``model.json``::

    {"format": "binpick-grasp-cnn", "version": 1,
     "net": NetConfig dict, "crop": CropConfig dict, "gripper": Gripper dict,
     "approach": ApproachConfig dict,        # what the pose decoder's dot means (versioned; absent
                                             # in older checkpoints = version 1, "perspective")
     "stages": [1, 2],                       # training stages the weights have been through
     "data": {...}, "training": {...},       # data description and resolved training configs
     "metrics": {"stage1": {...}, "stage2": {...}}, "created": ISO time, "binpick": version}

Loading with expectations (a network shape, a crop configuration, a gripper) that differ from
the file raises one :class:`ConfigError` naming every field that differs.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from model.net import GraspNet, NetConfig
from store.errors import ConfigError, NotFoundError
from store.jsonio import json_safe, read_json
from store.write import atomic_paths

FORMAT = "binpick-grasp-cnn"
VERSION = 1
WEIGHTS = "model.safetensors"
META = "model.json"
#: the approach representation of checkpoints without an ``approach`` field (model.approach.PERSPECTIVE)
LEGACY_APPROACH: dict[str, Any] = {
    "version": 1,
    "representation": "perspective",
    "px_per_m": None,
    "max_tilt_deg": None,
}


@dataclass
class Checkpoint:
    """A network with the configuration it was built and trained with.

    crop, gripper and approach are the ``to_dict()`` forms of :class:`model.crops.CropConfig`,
    :class:`model.gripper.Gripper` and :class:`model.approach.ApproachConfig` (kept as dicts so
    this module needs none of them); a checkpoint written before ``approach`` was stored reads as
    :data:`LEGACY_APPROACH`, as it was trained.
    """

    net: GraspNet
    crop: dict[str, Any]
    gripper: dict[str, Any]
    approach: dict[str, Any] = field(default_factory=lambda: dict(LEGACY_APPROACH))
    stages: list[int] = field(default_factory=list)
    data: dict[str, Any] = field(default_factory=dict)
    training: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)
    created: str = ""
    path: Path | None = None

    @property
    def net_config(self) -> NetConfig:
        return self.net.config

    def meta(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "version": VERSION,
            "binpick": _package_version(),
            "created": self.created or time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "net": self.net_config.to_dict(),
            "crop": self.crop,
            "gripper": self.gripper,
            "approach": self.approach,
            "stages": sorted(set(self.stages)),
            "data": self.data,
            "training": self.training,
            "metrics": self.metrics,
        }


def save_checkpoint(checkpoint: Checkpoint, folder: Path | str) -> Path:
    """Write ``folder/model.safetensors`` and ``folder/model.json`` atomically (:func:`store.write.atomic_paths`)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in checkpoint.net.state_dict().items()}
    meta = checkpoint.meta()
    with atomic_paths([folder / WEIGHTS, folder / META]) as (tmp_weights, tmp_meta):
        save_file(state, str(tmp_weights), metadata={"format": FORMAT, "version": str(VERSION)})
        tmp_meta.write_text(json.dumps(json_safe(meta, finite=False), indent=2, sort_keys=False) + "\n")
    checkpoint.path = folder
    checkpoint.created = meta["created"]
    return folder


def model_version(folder: Path | str) -> str:
    """``<folder name>-<12 hex of the sha256 over the folder's files>``: names the exact weights."""
    digest = hashlib.sha256()
    for path in sorted(p for p in Path(folder).iterdir() if p.is_file()):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return f"{Path(folder).name}-{digest.hexdigest()[:12]}"


def read_meta(folder: Path | str) -> dict[str, Any]:
    """The parsed ``model.json`` of a checkpoint folder (or of the folder holding a given ``model.json``)."""
    folder = _folder(folder)
    path = folder / META
    meta = read_json(path, "checkpoint description", ConfigError, missing=f"{folder}: not a checkpoint (no {META})")
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ConfigError(f"{path}: not a {FORMAT} checkpoint description")
    if meta.get("version") != VERSION:
        raise ConfigError(f"{path}: checkpoint version {meta.get('version')!r}, this binpick reads version {VERSION}")
    for key in ("net", "crop", "gripper"):
        if not isinstance(meta.get(key), dict):
            raise ConfigError(f"{path}: field {key!r} missing or not an object")
    return meta


def _check_crop(crop: dict[str, Any], where: Path) -> dict[str, Any]:
    """The stored crop configuration, complete: fields stored before they existed take their
    version-1 defaults (one-channel height, no area filter), so an old checkpoint reads as trained."""
    from model.crops import CropConfig

    try:
        return CropConfig.from_dict(crop).to_dict()
    except ConfigError as error:
        raise ConfigError(f"{where}: {error}") from None
    except TypeError as error:  # a field CropConfig does not take
        raise ConfigError(f"{where}: crop: {error}") from None


def _check_channels(net: NetConfig, crop: dict[str, Any], where: Path) -> None:
    from model.crops import CropConfig

    channels = CropConfig.from_dict(crop).channels
    if net.in_channels != channels:
        raise ConfigError(
            f"{where}: net.in_channels is {net.in_channels} but crop encoding {crop.get('encoding')!r} gives "
            f"{channels} channel(s)"
        )


def load_checkpoint(
    folder: Path | str,
    expect_net: NetConfig | None = None,
    expect_crop: Any = None,
    expect_gripper: Any = None,
) -> Checkpoint:
    """Read a checkpoint; the network is in eval mode on the CPU.

    expect_crop / expect_gripper: a ``CropConfig`` / ``Gripper`` or their ``to_dict()``.
    Raises :class:`ConfigError` when the files are missing or corrupt, when the weights do not fit
    the stored network configuration, or when an ``expect_*`` differs from what is stored (the
    message names each differing field: ``net.widths: checkpoint [8, 16, 32, 64], expected ...``).
    """
    folder = _folder(folder)
    meta = read_meta(folder)
    net_config = NetConfig.from_dict(meta["net"], origin=f"{folder / META}: net")
    meta["crop"] = _check_crop(meta["crop"], folder / META)  # before the network is built: sizes checked first
    _check_channels(net_config, meta["crop"], folder / META)
    differences = []
    if expect_net is not None:
        differences += _differences("net", net_config.to_dict(), expect_net.to_dict())
    if expect_crop is not None:
        expected_crop = _plain(expect_crop)
        if isinstance(expected_crop, dict):
            expected_crop = _check_crop(expected_crop, Path("expected configuration"))
        differences += _differences("crop", meta["crop"], expected_crop)
    if expect_gripper is not None:
        differences += _differences("gripper", meta["gripper"], _plain(expect_gripper))
    if differences:
        raise ConfigError(f"{folder}: checkpoint does not match the configuration: " + "; ".join(differences))
    net = GraspNet(net_config)
    try:
        state = load_file(str(folder / WEIGHTS))
    except FileNotFoundError:
        raise NotFoundError(f"{folder}: checkpoint has no {WEIGHTS}") from None
    except (SafetensorError, OSError) as error:
        raise ConfigError(f"{folder / WEIGHTS}: cannot read weights ({error})") from None
    _check_state(folder, net, state)
    net.load_state_dict(state, strict=True)
    net.eval()
    return Checkpoint(
        net=net,
        crop=meta["crop"],
        gripper=meta["gripper"],
        approach=dict(meta.get("approach") or LEGACY_APPROACH),
        stages=list(meta.get("stages", [])),
        data=meta.get("data", {}),
        training=meta.get("training", {}),
        metrics=meta.get("metrics", {}),
        created=meta.get("created", ""),
        path=folder,
    )


def _check_state(folder: Path, net: GraspNet, state: dict[str, torch.Tensor]) -> None:
    expected = net.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    wrong = [
        f"{k} {tuple(state[k].shape)} (network wants {tuple(expected[k].shape)})"
        for k in expected
        if k in state and state[k].shape != expected[k].shape
    ]
    problems = []
    if missing:
        problems.append(f"missing tensors {', '.join(missing[:3])}{' ...' if len(missing) > 3 else ''}")
    if unexpected:
        problems.append(f"unexpected tensors {', '.join(unexpected[:3])}{' ...' if len(unexpected) > 3 else ''}")
    if wrong:
        problems.append(f"wrong shapes {', '.join(wrong[:3])}{' ...' if len(wrong) > 3 else ''}")
    if problems:
        raise ConfigError(f"{folder / WEIGHTS}: weights do not fit the network in {META}: " + "; ".join(problems))


def _differences(prefix: str, stored: dict[str, Any], expected: dict[str, Any]) -> list[str]:
    out = []
    for key in sorted(set(stored) | set(expected)):
        a, b = stored.get(key, "<absent>"), expected.get(key, "<absent>")
        if _plain(a) != _plain(b):
            out.append(f"{prefix}.{key}: checkpoint {a!r}, expected {b!r}")
    return out


def _plain(value: Any) -> Any:
    """As stored in JSON, so tuples/lists compare as they are stored."""
    return json_safe(value, finite=False)


def _folder(path: Path | str) -> Path:
    path = Path(path)
    return path.parent if path.name in (META, WEIGHTS) else path


def _package_version() -> str:
    try:
        return importlib_metadata.version("binpick")
    except importlib_metadata.PackageNotFoundError:
        return "unknown"
