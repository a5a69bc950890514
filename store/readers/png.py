"""16-bit depth PNG + a sidecar with intrinsics (and usually the depth scale).

The PNG holds uint16 counts, 0 where missing; depth in metres = counts * ``depth_scale_m``
(``ReadOptions.depth_scale_m`` first, then the sidecar's ``depth_scale_m``/``depth_scale_mm``;
there is no default: 1 mm per count is common, ROBI uses 1/32 mm). The camera comes from
``ReadOptions.camera`` or the sidecar (JSON or YAML, see :mod:`store.readers.sidecar`).
A ``<stem>_left.png`` / ``<stem>_intensity.png`` of the same size becomes the intensity image.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from store.errors import SceneFormatError
from store.readers import common, sidecar
from store.readers.options import ReadOptions
from store.scene import Scene, SceneSource

FORMAT = "depth-png"
_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_COLOUR_TYPES = {0: "grey", 2: "RGB", 3: "palette", 4: "grey+alpha", 6: "RGBA"}


def png_header(raw: bytes) -> tuple[int, int, int, int] | None:
    """(width, height, bit depth, colour type) from the IHDR chunk, or ``None`` if not a PNG."""
    if len(raw) < 33 or raw[:8] != _SIGNATURE or raw[12:16] != b"IHDR":
        return None
    width, height, bit_depth, colour = struct.unpack(">IIBB", raw[16:26])
    return width, height, bit_depth, colour


def is_depth_png(path: Path) -> bool:
    """True for a 16-bit single-channel PNG (8-bit PNGs are images, not depth)."""
    if not common.is_regular_file(path):
        return True  # reported when read, never opened here (a FIFO would block)
    try:
        with open(path, "rb") as fh:
            header = png_header(fh.read(33))
    except OSError:
        return False
    return header is None or (header[2] == 16 and header[3] == 0)  # not a PNG at all: reported when read


def read(path: Path, options: ReadOptions) -> list[Scene]:
    raw = common.read_bytes(path)
    header = png_header(raw)
    if header is None:
        raise SceneFormatError(f"{path}: not a PNG file")
    width, height, bit_depth, colour = header
    if bit_depth != 16 or colour != 0:
        raise SceneFormatError(
            f"{path}: expected a 16-bit single-channel depth PNG, got {bit_depth}-bit "
            f"{_COLOUR_TYPES.get(colour, f'colour type {colour}')}"
        )
    common.check_pixels(path, width * height)
    common.check_png_chunks(raw, str(path))
    counts, said = common.decode_image(raw)
    if counts is None or counts.shape != (height, width) or counts.dtype != np.uint16:
        raise SceneFormatError(f"{path}: PNG is truncated or corrupt{common.because(said)}")
    side = sidecar.find(path)
    intrinsics = sidecar.Intrinsics.of(options.camera) if options.camera else (side.intrinsics if side else None)
    if intrinsics is None:
        raise SceneFormatError(
            f"{path}: a depth PNG needs intrinsics: a sidecar such as {path.stem}.json / {path.stem}.yaml, "
            "or --fx --fy --cx --cy (or --pixel-size-m)"
        )
    scale = options.depth_scale_m or (side.depth_scale_m if side else None)
    if scale is None:
        raise SceneFormatError(f"{path}: no depth scale; give --depth-scale-m or depth_scale_m in the sidecar")
    intensity, intensity_raw = common.registered_image(path, counts.shape)
    parts = [raw] + ([side.raw] if side else []) + ([intensity_raw] if intensity_raw else [])
    source = SceneSource(path, FORMAT, common.sha256_bytes(*parts))
    depth = common.to_metres(counts, scale)
    depth[counts == 0] = 0
    T = side.T_world_camera if side else None
    return [common.scene_from_depth(depth, intrinsics.camera(width, height), source, T, intensity, path)]
