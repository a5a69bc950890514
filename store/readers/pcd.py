"""PCD (PCL, ROS): ``DATA ascii``, ``binary`` and ``binary_compressed``; organized or not; metres.

The header is parsed here (open3d does not report WIDTH/HEIGHT) and checked against the file
size before anything is allocated; open3d's tensor reader then decodes the points with NaN rows
kept in place. An organized cloud (``HEIGHT`` > 1, ``WIDTH * HEIGHT == POINTS``) keeps its grid
and NaN holes; an unorganized one is projected through the camera the user gives.
``VIEWPOINT`` is not applied: clouds from PCL and ROS stereo drivers are in the camera frame.
"""

from __future__ import annotations

import io
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from store.errors import SceneFormatError
from store.readers import cloud, common
from store.readers.options import ReadOptions
from store.scene import Scene

FORMAT = "pcd"
_MAX_HEADER = 64 * 1024


@dataclass(frozen=True)
class PcdHeader:
    fields: list[str]
    sizes: list[int]
    counts: list[int]
    width: int
    height: int
    points: int
    data: str
    data_offset: int

    @property
    def point_bytes(self) -> int:
        return sum(s * c for s, c in zip(self.sizes, self.counts, strict=True))

    @property
    def organized(self) -> bool:
        return self.height > 1 and self.width * self.height == self.points


def parse_header(raw: bytes, path: Path) -> PcdHeader:
    """Parse and check a PCD header (raises :class:`SceneFormatError` naming the problem)."""
    values: dict[str, list[str]] = {}
    offset = 0
    while "DATA" not in values:
        end = raw.find(b"\n", offset)
        if end < 0 or end > _MAX_HEADER:
            raise SceneFormatError(f"{path}: PCD header has no DATA line")
        line = raw[offset:end].decode("ascii", errors="replace").strip()
        offset = end + 1
        if not line or line.startswith("#"):
            continue
        key, *rest = line.split()
        values[key.upper()] = rest
    try:
        fields = values["FIELDS"]
        sizes = [int(v) for v in values["SIZE"]]
        counts = [int(v) for v in values.get("COUNT", ["1"] * len(fields))]
        width = int(values["WIDTH"][0])
        height = int(values["HEIGHT"][0])
        points = int(values["POINTS"][0]) if "POINTS" in values else width * height
        data = values["DATA"][0].lower()
    except (KeyError, IndexError, ValueError) as error:
        raise SceneFormatError(f"{path}: PCD header is missing or has a bad {error} entry") from None
    if not (len(sizes) == len(counts) == len(fields)) or not {"x", "y", "z"} <= set(fields):
        raise SceneFormatError(f"{path}: PCD header needs fields x y z with one SIZE and COUNT each")
    if min(width, height, points) < 0:
        raise SceneFormatError(f"{path}: PCD header has negative WIDTH, HEIGHT or POINTS")
    if height > 1 and width * height != points:  # an organized grid that is not the points (0 x 0: unorganized)
        raise SceneFormatError(
            f"{path}: PCD header's WIDTH x HEIGHT ({width:,} x {height:,}) is not its POINTS ({points:,})"
        )
    if data not in ("ascii", "binary", "binary_compressed"):
        raise SceneFormatError(f"{path}: unknown PCD DATA kind {data!r}")
    header = PcdHeader(fields, sizes, counts, width, height, points, data, offset)
    common.check_pixels(path, points, "points")
    _check_body(raw, header, path)
    return header


def _check_body(raw: bytes, header: PcdHeader, path: Path) -> None:
    body = len(raw) - header.data_offset
    if header.data == "binary":
        holds = body // max(header.point_bytes, 1)
    elif header.data == "binary_compressed":
        if body < 8:
            raise SceneFormatError(f"{path}: header promises {header.points:,} points, the compressed data is missing")
        compressed, uncompressed = struct.unpack("<II", raw[header.data_offset : header.data_offset + 8])
        if uncompressed != header.points * header.point_bytes or compressed > body - 8:
            holds = min(uncompressed, compressed) // max(header.point_bytes, 1) if compressed <= body - 8 else 0
            raise SceneFormatError(
                f"{path}: header promises {header.points:,} points, the compressed data holds "
                f"{'fewer' if holds < header.points else 'a different number'} ({compressed:,} of {body - 8:,} bytes present)"
            )
        return
    else:
        holds = common.count_text_lines(raw[header.data_offset :])
    if holds < header.points:
        raise SceneFormatError(f"{path}: header promises {header.points:,} points, the file holds {holds:,}")
    if header.data == "ascii":
        _check_ascii_numbers(raw, header, path)


def _check_ascii_numbers(raw: bytes, header: PcdHeader, path: Path) -> None:
    """Every ASCII point line holds ``sum(COUNT)`` numbers (open3d would read a malformed one as 0, silently)."""
    columns = sum(header.counts)
    try:
        table = np.loadtxt(
            io.BytesIO(raw[header.data_offset :]), dtype=np.float64, max_rows=header.points, ndmin=2, comments=None
        )
    except ValueError as error:
        raise SceneFormatError(f"{path}: PCD point data is malformed ({str(error).split(';')[0]})") from None
    if header.points and table.shape[1] != columns:
        raise SceneFormatError(f"{path}: PCD point lines hold {table.shape[1]} values, the header promises {columns}")


def read(path: Path, options: ReadOptions) -> list[Scene]:
    raw = common.read_bytes(path)
    header = parse_header(raw, path)
    decoded = common.read_open3d_points(path, header.points, f"POINTS {header.points:,}")
    points = decoded.positions.numpy().astype(np.float32, copy=False)
    colours = decoded.colors.numpy().astype(np.uint8) if "colors" in decoded else None
    unit = options.depth_scale_m or 1.0
    if unit != 1.0:
        points = common.to_metres(points, unit)
    source, side = cloud.source_and_sidecar(path, FORMAT, raw)
    if header.organized:
        grid = points.reshape(header.height, header.width, 3)
        image = colours.reshape(header.height, header.width, 3) if colours is not None else None
        return [cloud.organized(grid, image, path, options, source, side)]
    return [cloud.unorganized(points, colours, path, options, source, side)]
