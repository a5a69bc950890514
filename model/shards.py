"""The shard files of a training dataset folder: the one writer and the one reader of the format.

A stage's crops lie in ``stage{N}/shard-00000.npz``, ``shard-00001.npz``, ... (numbered from 0,
read in name order and concatenated). Each shard is an ``.npz`` of equally long columns; the
reader needs (:data:`REQUIRED`)::

    crops      float16 (N, C, S, S), C = 1 (height) or 2 (height + validity), S x S pixels
    label      uint8 (N,) 1 = feasible, 0 = infeasible            (stage 1)
    target_uv  float32 (N, 2) crop pixel (col, row), sub-pixel     (stage 2; older: int16)
    scene      str (N,) scene id;  part  str (N,)

and any further columns a writer adds are kept in the file and ignored by training (``binpick
dataset`` and ``binpick export`` add provenance: reasons, candidate ids, operators, geometry;
their modules list them). Written by :class:`ShardWriter` (:mod:`sim.dataset`,
:mod:`annotator.export`), read by :func:`read_stage` (:func:`model.data.load_stage`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from store.errors import BinpickError
from store.write import atomic_file

#: the file names of a stage's shards, in reading order
SHARD_GLOB = "shard-*.npz"

#: the columns each stage's shards must hold
REQUIRED = {1: ("crops", "label", "scene", "part"), 2: ("crops", "target_uv", "scene", "part")}


class DatasetError(BinpickError):
    """A training dataset folder is missing, incomplete or inconsistent."""


def shard_path(folder: Path, index: int) -> Path:
    """``folder/shard-NNNNN.npz`` (5 digits, from 0)."""
    return folder / f"shard-{index:05d}.npz"


def shard_index(path: Path) -> int:
    """The number in a shard's file name (inverse of :func:`shard_path`)."""
    return int(path.stem.split("-")[1])


class ShardWriter:
    """Appends column dicts and writes ``shard-NNNNN.npz`` files of ``shard_size`` rows into ``folder``.

    Every dict passed to :meth:`add` has the same keys, each a column of the same length (the
    ``crops`` rows); empty dicts are passed over. Each shard is written atomically;
    ``compress``: zip-deflated (smaller, slower). ``written`` / ``total`` / ``positives`` (rows
    with ``label`` 1) count what went in, and a resumed writer may set them to go on numbering.
    """

    def __init__(self, folder: Path, shard_size: int, compress: bool = False) -> None:
        self.folder, self.shard_size, self.compress = folder, shard_size, compress
        self.pending: list[dict[str, np.ndarray]] = []
        self.rows = 0
        self.written = 0
        self.total = 0
        self.positives = 0
        self.files: list[tuple[Path, int]] = []
        """(path, rows) of each shard this writer wrote, in order."""
        folder.mkdir(parents=True, exist_ok=True)

    def add(self, columns: dict[str, np.ndarray]) -> None:
        n = len(columns["crops"])
        if n == 0:
            return
        self.pending.append(columns)
        if "label" in columns:
            self.positives += int(columns["label"].sum())
        self.rows += n
        self.total += n
        while self.rows >= self.shard_size:
            self._flush(self.shard_size)

    def close(self) -> list[tuple[Path, int]]:
        """Write what is left (a last, shorter shard) and return :attr:`files`."""
        while self.rows > 0:
            self._flush(min(self.rows, self.shard_size))
        return self.files

    def _flush(self, rows: int) -> None:
        merged = {k: np.concatenate([p[k] for p in self.pending]) for k in self.pending[0]}
        head = {k: v[:rows] for k, v in merged.items()}
        path = shard_path(self.folder, self.written)
        save = np.savez_compressed if self.compress else np.savez
        with atomic_file(path) as tmp, open(tmp, "wb") as fh:
            save(fh, **head)  # pyright: ignore[reportArgumentType]
        self.files.append((path, rows))
        self.written += 1
        self.rows -= rows
        self.pending = [{k: v[rows:] for k, v in merged.items()}] if self.rows else []


def read_stage(folder: Path | str, stage: int) -> dict[str, np.ndarray]:
    """The :data:`REQUIRED` columns of every shard of ``stage`` (1 or 2) of a dataset folder,
    concatenated in name order, each shard checked (:class:`DatasetError` names the file)."""
    folder = Path(folder)
    if stage not in (1, 2):
        raise DatasetError(f"stage must be 1 or 2, got {stage!r}")
    shards = sorted((folder / f"stage{stage}").glob(SHARD_GLOB))
    if not shards:
        raise DatasetError(f"{folder / f'stage{stage}'}: no {SHARD_GLOB} files")
    columns: dict[str, list[np.ndarray]] = {k: [] for k in REQUIRED[stage]}
    for shard in shards:
        try:
            with np.load(shard, allow_pickle=False) as z:
                missing = [k for k in columns if k not in z.files]
                if missing:
                    raise DatasetError(f"{shard}: missing array(s) {', '.join(missing)}")
                arrays = {k: z[k] for k in columns}
        except (OSError, ValueError) as error:
            raise DatasetError(f"{shard}: cannot read ({error})") from None
        _check_shard(shard, arrays, stage)
        for k, a in arrays.items():
            columns[k].append(a)
    sizes = {a.shape[1:] for a in columns["crops"]}
    if len(sizes) != 1:
        raise DatasetError(f"{folder}: shards of stage {stage} have different crop shapes {sorted(sizes)}")
    return {k: np.concatenate(v) for k, v in columns.items()}


def _check_shard(shard: Path, arrays: dict[str, np.ndarray], stage: int) -> None:
    crops = arrays["crops"]
    if crops.ndim != 4 or crops.shape[1] not in (1, 2) or crops.shape[2] != crops.shape[3]:
        raise DatasetError(f"{shard}: crops must be (N, 1 or 2, S, S), got {crops.shape}")
    n = len(crops)
    for k, a in arrays.items():
        if len(a) != n:
            raise DatasetError(f"{shard}: {k} has {len(a)} rows, crops has {n}")
    if stage == 1:
        label = arrays["label"]
        if label.ndim != 1 or not np.isin(label, (0, 1)).all():
            raise DatasetError(f"{shard}: label must be (N,) of 0/1")
    else:
        uv = arrays["target_uv"]
        s = crops.shape[-1]
        if uv.ndim != 2 or uv.shape[1] != 2:
            raise DatasetError(f"{shard}: target_uv must be (N, 2), got {uv.shape}")
        if n and (uv.min() < -0.5 or uv.max() >= s - 0.5):  # the nearest pixel lies in the crop
            raise DatasetError(f"{shard}: target_uv outside the {s}x{s} crop")
    if not np.isfinite(crops.astype(np.float32)).all():
        raise DatasetError(f"{shard}: crops contain NaN or infinity")
