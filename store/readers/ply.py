"""PLY (ascii or binary): the ``vertex`` element's x y z (and red green blue) -> Scene.

Header parsed here and checked against the file size before allocating; open3d's tensor reader
decodes the vertices. Units: ``ReadOptions.depth_scale_m`` if given (metres per file unit), else
a header comment ``units metres|mm``, else from the magnitudes (median |z| above 20 means mm).
A PLY is unorganized: it is projected through ``ReadOptions.camera`` or the camera in the
sidecar ``<stem>.json`` (what :func:`store.write.write_ply` writes).
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from store.errors import SceneFormatError
from store.readers import cloud, common
from store.readers.options import ReadOptions
from store.scene import Scene

FORMAT = "ply"
_MAX_HEADER = 64 * 1024
_TYPE_BYTES = {
    "char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2, "uint16": 2,
    "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8,
}  # fmt: skip


@dataclass(frozen=True)
class PlyHeader:
    format: str
    vertices: int
    vertex_bytes: int | None  # None when the vertex element has list properties
    vertex_first: bool
    properties: list[str]
    unit_m: float | None
    data_offset: int
    #: rows of every element together (ASCII: at least this many lines) and the fewest bytes they
    #: take in binary (a list property counts its length field only)
    rows: int = 0
    min_body_bytes: int = 0


def parse_header(raw: bytes, path: Path) -> PlyHeader:
    if not raw.startswith(b"ply"):
        raise SceneFormatError(f"{path}: not a PLY file (no 'ply' magic)")
    end = raw.find(b"end_header", 0, _MAX_HEADER)
    if end < 0:
        raise SceneFormatError(f"{path}: PLY header has no end_header")
    newline = raw.find(b"\n", end)
    offset = len(raw) if newline < 0 else newline + 1
    lines = raw[:end].decode("ascii", errors="replace").splitlines()
    fmt, unit = None, None
    elements: list[tuple[str, int, list[str], int | None]] = []
    min_row_bytes: list[int] = []
    for line in lines[1:]:
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "format" and len(parts) >= 2:
            fmt = parts[1]
        elif (parts[0] == "comment" and len(parts) >= 3 and parts[-2] == "units") or "units" in parts[:3]:
            words = " ".join(parts).lower()
            unit = (
                0.001
                if " mm" in words or "millimet" in words
                else 1.0
                if "metre" in words or "meter" in words
                else unit
            )
        elif parts[0] == "element" and len(parts) == 3:
            try:
                elements.append((parts[1], int(parts[2]), [], 0))
                min_row_bytes.append(0)
            except ValueError:
                raise SceneFormatError(f"{path}: PLY element count {parts[2]!r} is not an integer") from None
        elif parts[0] == "property" and elements:
            name, count, props, size = elements[-1]
            props.append(parts[-1])
            size = None if parts[1] == "list" or size is None else size + _TYPE_BYTES.get(parts[1], 0)
            elements[-1] = (name, count, props, size)
            min_row_bytes[-1] += _TYPE_BYTES.get(parts[2] if parts[1] == "list" and len(parts) > 2 else parts[1], 0)
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise SceneFormatError(f"{path}: unknown PLY format {fmt!r}")
    vertex = [i for i, e in enumerate(elements) if e[0] == "vertex"]
    if not vertex:
        raise SceneFormatError(f"{path}: PLY has no vertex element")
    _, count, props, size = elements[vertex[0]]
    if count < 0 or not {"x", "y", "z"} <= set(props):
        raise SceneFormatError(f"{path}: PLY vertex element needs x y z and a non-negative count")
    if any(e[1] < 0 for e in elements):
        raise SceneFormatError(f"{path}: PLY element counts must be non-negative")
    common.check_pixels(path, count, "points")
    rows = sum(e[1] for e in elements)
    min_body = sum(e[1] * b for e, b in zip(elements, min_row_bytes, strict=True))
    header = PlyHeader(fmt, count, size, vertex[0] == 0, props, unit, offset, rows, min_body)
    _check_body(raw, header, path)
    return header


def _check_body(raw: bytes, header: PlyHeader, path: Path) -> None:
    """Refuse a body shorter than the header promises (open3d would pad it with zeros)."""
    body = len(raw) - header.data_offset
    if header.format == "ascii":
        holds = common.count_text_lines(raw[header.data_offset :])
        if header.vertex_first and holds < header.vertices:
            raise SceneFormatError(f"{path}: header promises {header.vertices:,} points, the file holds {holds:,}")
        if holds < header.rows:
            raise SceneFormatError(
                f"{path}: header promises {header.rows:,} rows over its elements, the file holds {holds:,} lines"
            )
        return
    if header.vertex_bytes and header.vertex_first and body // header.vertex_bytes < header.vertices:
        holds = body // header.vertex_bytes
        raise SceneFormatError(f"{path}: header promises {header.vertices:,} points, the file holds {holds:,}")
    if body < header.min_body_bytes:
        raise SceneFormatError(
            f"{path}: header promises at least {header.min_body_bytes:,} bytes of elements, the file holds {body:,}"
        )


def read(path: Path, options: ReadOptions) -> list[Scene]:
    raw = common.read_bytes(path)
    header = parse_header(raw, path)
    if header.format == "ascii" and header.vertex_first and header.vertex_bytes is not None:
        positions, colours = _ascii_vertices(raw, header, path)
    else:
        positions, colours = _open3d_vertices(path, header)
    unit = options.depth_scale_m or header.unit_m or cloud.unit_from_magnitude(positions)
    points = positions.astype(np.float32) if unit == 1.0 else common.to_metres(positions, unit)
    source, side = cloud.source_and_sidecar(path, FORMAT, raw)
    return [cloud.unorganized(points, colours, path, options, source, side)]


def _ascii_vertices(raw: bytes, header: PlyHeader, path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """x y z (and red green blue) of an ASCII vertex element that comes first, parsed by numpy.

    open3d's ASCII reader reports a malformed number on stderr and carries on with zeros; this
    refuses the file instead.
    """
    try:
        table = np.loadtxt(
            io.BytesIO(raw[header.data_offset :]), dtype=np.float64, max_rows=header.vertices, ndmin=2, comments=None
        )
    except ValueError as error:
        raise SceneFormatError(f"{path}: PLY vertex data is malformed ({str(error).split(';')[0]})") from None
    if table.shape != (header.vertices, len(header.properties)) and header.vertices > 0:
        raise SceneFormatError(
            f"{path}: PLY vertex data has {table.shape[0]:,} rows of {table.shape[1]} values, the header "
            f"promises {header.vertices:,} of {len(header.properties)}"
        )
    column = {name: i for i, name in enumerate(header.properties)}
    positions = table[:, [column["x"], column["y"], column["z"]]] if header.vertices else np.zeros((0, 3))
    colours = None
    if {"red", "green", "blue"} <= set(column) and header.vertices:
        rgb = table[:, [column["red"], column["green"], column["blue"]]]
        colours = np.clip(np.rint(rgb), 0, 255).astype(np.uint8)
    return positions, colours


def _open3d_vertices(path: Path, header: PlyHeader) -> tuple[np.ndarray, np.ndarray | None]:
    """x y z (and colours) decoded by open3d's tensor reader (binary PLY, or ASCII with lists)."""
    decoded = common.read_open3d_points(path, header.vertices, f"the header's {header.vertices:,}")
    positions = decoded.positions.numpy()
    colours = None
    if "colors" in decoded:
        c = decoded.colors.numpy()
        colours = (np.clip(c, 0, 1) * 255).round().astype(np.uint8) if c.dtype.kind == "f" else c.astype(np.uint8)
    return positions, colours
