"""Helpers shared by the readers: unit conversion that round-trips, hashing, size guards."""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import stat
import struct
import tempfile
import zlib
from collections.abc import Iterable, Iterator
from pathlib import Path

import cv2
import numpy as np

from store.camera import Camera, pixel_grid
from store.errors import SceneFormatError, SceneNotFoundError
from store.open3d_import import open3d
from store.scene import Scene, SceneSource

#: the most pixels (or points) a reader allocates for one scene: 64 Mpx, far above any real sensor.
MAX_PIXELS = 64 * 1024 * 1024
#: the largest file a reader opens (symlinks followed): a 1280x1024 Ensenso point map is 16 MB.
MAX_FILE_BYTES = 512 * 1024 * 1024


def check_regular_file(path: Path, limit: int = MAX_FILE_BYTES) -> int:
    """Size in bytes of the regular file at ``path`` (symlinks followed), checked before anything is read.

    Refuses FIFOs, devices and sockets (reading them would block or never end) and files over
    :data:`MAX_FILE_BYTES` (a symlink to a huge or sparse file counts at its target's size).
    """
    try:
        info = path.stat()
    except FileNotFoundError:
        raise SceneFormatError(f"{path}: no such file") from None
    except OSError as error:
        raise SceneFormatError(f"{path}: cannot read ({error.strerror or error})") from None
    if stat.S_ISDIR(info.st_mode):
        raise SceneFormatError(f"{path}: is a folder, expected a file")
    if not stat.S_ISREG(info.st_mode):
        kind = "FIFO" if stat.S_ISFIFO(info.st_mode) else "socket" if stat.S_ISSOCK(info.st_mode) else "device"
        raise SceneFormatError(f"{path}: is a {kind}, not a regular file (binpick reads only files)")
    if info.st_size > limit:
        raise SceneFormatError(f"{path}: {info.st_size:,} bytes, more than the {limit:,} binpick reads from one file")
    return info.st_size


def is_regular_file(path: Path) -> bool:
    """True for a regular file (symlinks followed); False for folders, FIFOs, devices, missing paths."""
    try:
        return stat.S_ISREG(path.stat().st_mode)
    except OSError:
        return False


@contextlib.contextmanager
def native_stderr() -> Iterator[list[str]]:
    """Capture what native libraries (libpng, libtiff, RPly, OpenCV) write to file descriptor 2.

    Yields a list that holds, after the block, the captured text as stripped non-empty lines, so a
    reader can fold it into its one-line error instead of letting it reach the terminal.
    """
    lines: list[str] = []
    try:
        saved = os.dup(2)
    except OSError:  # no stderr to capture (closed descriptor)
        yield lines
        return
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            text = sink.read(64 * 1024).decode("utf-8", "replace")
            lines += [line.strip() for line in text.splitlines() if line.strip()]


def check_pixels(path: Path, count: int, what: str = "pixels") -> None:
    """Refuse before allocating when a header promises more than :data:`MAX_PIXELS`."""
    if count > MAX_PIXELS:
        raise SceneFormatError(f"{path}: header claims {count:,} {what}, more than the {MAX_PIXELS:,} binpick reads")


def decode_image(raw: bytes) -> tuple[np.ndarray | None, str]:
    """``cv2.imdecode`` of an encoded image (unchanged depth and channels) with libpng's / libtiff's
    complaints caught: (image or None, what the library said, as one line, "" when silent)."""
    with native_stderr() as said:
        image = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_UNCHANGED)
    return image, "; ".join(said)


def because(said: str) -> str:
    """`` (what a native library said)`` for an error message, or nothing when it said nothing."""
    return f" ({said})" if said else ""


def sha256_bytes(*blobs: bytes) -> str:
    digest = hashlib.sha256()
    for blob in blobs:
        digest.update(blob)
    return digest.hexdigest()


def read_bytes(path: Path, limit: int = MAX_FILE_BYTES) -> bytes:
    """The whole file at ``path`` (a regular file within :data:`MAX_FILE_BYTES`), or a one-line error."""
    check_regular_file(path, limit)
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise SceneNotFoundError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise SceneFormatError(f"{path}: is a folder, expected a file") from None
    except OSError as error:
        raise SceneFormatError(f"{path}: cannot read ({error.strerror})") from None


def to_metres(values: np.ndarray, unit_m: float) -> np.ndarray:
    """float array in file units -> float32 metres, rounded once from the exact quotient or product.

    When ``1 / unit_m`` is an integer (mm, 1/32 mm, ...) this is one correctly rounded float32
    division (fast); otherwise float64 arithmetic rounded once to float32.
    """
    divisor = 1.0 / unit_m
    with np.errstate(invalid="ignore", over="ignore"):  # NaN / inf in a file stay NaN / inf, silently
        if divisor == round(divisor) and divisor <= 2**24:
            out = np.asarray(values, dtype=np.float32) / np.float32(round(divisor))
            return out.astype(np.float32, copy=False)
        return (np.asarray(values, dtype=np.float64) * unit_m).astype(np.float32)


def from_metres(values_m: np.ndarray, unit_m: float) -> np.ndarray:
    """float32 metres -> float32 file units that :func:`to_metres` maps back to the same bits.

    Starts from the nearest float32 and tries neighbours up to 2 ulps away; where no float32 in
    file units reads back exactly (a few values, where file units are coarser), keeps the nearest.
    """
    target = np.asarray(values_m, dtype=np.float32)
    base = (target.astype(np.float64) / unit_m).astype(np.float32)
    best = base.copy()
    done = (to_metres(base, unit_m) == target) | ~np.isfinite(target)
    for steps in (1, -1, 2, -2):
        candidate = base
        direction = np.float32(np.inf if steps > 0 else -np.inf)
        for _ in range(abs(steps)):
            candidate = np.nextafter(candidate, direction)
        hit = ~done & (to_metres(candidate, unit_m) == target)
        best[hit] = candidate[hit]
        done |= hit
    return best


def scene_from_points(
    points_m: np.ndarray, camera: Camera, source: SceneSource, T_world_camera: np.ndarray | None,
    intensity: np.ndarray | None, path: Path,
) -> Scene:  # fmt: skip
    """Organized camera-frame point map (H, W, 3) float32 metres -> Scene (depth = z).

    ``points_m`` is taken over (NaN is written into it where a pixel is invalid).
    """
    x, y, z = points_m[..., 0], points_m[..., 1], points_m[..., 2]
    valid = np.isfinite(x) & np.isfinite(y) & np.isfinite(z) & (z > 0)
    if not valid.any():
        raise SceneFormatError(f"{path}: point map has no valid pixel (all NaN or z <= 0)")
    points = points_m if points_m.dtype == np.float32 else points_m.astype(np.float32)
    stale = ~valid & ~(np.isnan(x) & np.isnan(y) & np.isnan(z))
    if stale.any():
        points[stale] = np.nan
    depth = np.where(valid, points[..., 2], np.float32(0)).astype(np.float32, copy=False)
    return Scene(depth, valid, camera, source, _pose(T_world_camera), intensity, points)


def scene_from_depth(
    depth_m: np.ndarray, camera: Camera, source: SceneSource, T_world_camera: np.ndarray | None,
    intensity: np.ndarray | None, path: Path,
) -> Scene:  # fmt: skip
    """Depth (H, W) float32 metres (NaN / <= 0 = missing) -> Scene."""
    valid = np.isfinite(depth_m) & (depth_m > 0)
    if not valid.any():
        raise SceneFormatError(f"{path}: depth image has no valid pixel (all zero, NaN or negative)")
    depth = np.where(valid, depth_m, np.float32(0)).astype(np.float32)
    return Scene(depth, valid, camera, source, _pose(T_world_camera), intensity, None)


def _pose(T: np.ndarray | None) -> np.ndarray:
    return np.eye(4) if T is None else np.asarray(T, dtype=np.float64).copy()


def fit_pinhole(points_m: np.ndarray, path: Path) -> tuple[float, float, float, float, float]:
    """Least-squares (fx, fy, cx, cy) of an organized camera-frame point map, and the RMS in px.

    Solves u = fx * x / z + cx and v = fy * y / z + cy over the valid pixels.
    """
    h, w, _ = points_m.shape
    valid = np.isfinite(points_m).all(axis=-1) & (points_m[..., 2] > 0)
    if not valid.any():
        raise SceneFormatError(f"{path}: point map has no valid pixel (all NaN)")
    if valid.sum() < 10:
        raise SceneFormatError(f"{path}: point map has too few valid pixels to recover intrinsics")
    uv = pixel_grid(w, h)[valid]
    p = points_m[valid].astype(np.float64)
    fits = []
    residuals = []
    for axis in (0, 1):
        a = np.stack([p[:, axis] / p[:, 2], np.ones(len(p))], axis=1)
        coef, *_ = np.linalg.lstsq(a, uv[:, axis], rcond=None)
        fits.append(coef)
        residuals.append(a @ coef - uv[:, axis])
    rms = float(np.sqrt(np.mean(np.concatenate(residuals) ** 2)))
    (fx, cx), (fy, cy) = fits
    return float(fx), float(fy), float(cx), float(cy), rms


def check_png_chunks(raw: bytes, where: str) -> None:
    """Refuse a truncated or corrupt PNG before decoding it (libpng would print to stderr).

    Walks the chunks (a few dozen, not pixels), checking each fits the file and its CRC, up to IEND.
    """
    view = memoryview(raw)
    offset = 8  # the signature
    while True:
        if offset + 12 > len(raw):
            raise SceneFormatError(f"{where}: PNG is truncated ({len(raw):,} bytes, no IEND chunk)")
        length, kind = struct.unpack(">I4s", view[offset : offset + 8])
        end = offset + 12 + length
        name = kind.decode("latin-1")
        if end > len(raw):
            raise SceneFormatError(f"{where}: PNG is truncated (chunk {name!r} cut short at {len(raw):,} bytes)")
        (crc,) = struct.unpack(">I", view[end - 4 : end])
        if zlib.crc32(view[offset + 4 : end - 4]) != crc:
            raise SceneFormatError(f"{where}: PNG is corrupt (CRC mismatch in chunk {name!r} at byte {offset:,})")
        if kind == b"IEND":
            return
        offset = end


def count_text_lines(body: bytes) -> int:
    """Lines of ``body`` holding anything but whitespace (vectorised: no Python loop over lines)."""
    data = np.frombuffer(body, dtype=np.uint8)
    line = np.cumsum(data == 10, dtype=np.int32)[~np.isin(data, (9, 10, 11, 12, 13, 32))]
    return int(line.size and 1 + np.count_nonzero(np.diff(line)))


_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_OPEN3D_PREFIX = re.compile(r"^\[Open3D \w+\]\s*(\(.*?\)\s*)?\S+:\d+:\s*")


def _open3d_message(error: Exception) -> str:
    """open3d's error text on one line: colour codes, the C++ signature and source location dropped."""
    text = " ".join(_ANSI.sub("", str(error)).split())
    return _OPEN3D_PREFIX.sub("", text) or type(error).__name__


def read_open3d_points(path: Path, points: int, promised: str):
    """The point attributes (``positions``, maybe ``colors``) of a PCD/PLY file decoded by open3d's
    tensor reader, NaN/inf rows kept; raises unless it decoded ``points`` positions (``promised``
    names that count in the error, e.g. ``"POINTS 1,000"``)."""
    o3d = open3d()
    try:
        with native_stderr() as said, o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
            pc = o3d.t.io.read_point_cloud(str(path), remove_nan_points=False, remove_infinite_points=False)
    except RuntimeError as error:
        raise SceneFormatError(f"{path}: open3d cannot read it ({_open3d_message(error)})") from None
    if "positions" not in pc.point or len(pc.point.positions) != points:
        raise SceneFormatError(
            f"{path}: open3d decoded a different number of points than {promised}{because('; '.join(said))}"
        )
    return pc.point


def first_existing(paths: Iterable[Path]) -> Path | None:
    return next((p for p in paths if p.is_file()), None)


def registered_image(path: Path, shape: tuple[int, ...]) -> tuple[np.ndarray | None, bytes | None]:
    """The registered 8-bit left image beside a TIFF, as (H, W) grey or (H, W, 3) RGB."""
    found = first_existing([path.with_name(f"{path.stem}{s}.png") for s in ("_left", "_intensity")])
    if found is None:
        return None, None
    raw = read_bytes(found)
    if raw[:8] != b"\x89PNG\r\n\x1a\n":
        raise SceneFormatError(f"{found}: not a PNG file (beside {path.name})")
    check_png_chunks(raw, str(found))
    image, said = decode_image(raw)
    if image is None or image.dtype != np.uint8 or image.shape[:2] != tuple(shape):
        raise SceneFormatError(
            f"{found}: expected an 8-bit image of {shape[1]}x{shape[0]} beside {path.name}{because(said)}"
        )
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGRA2RGB if image.shape[2] == 4 else cv2.COLOR_BGR2RGB)
    return image, raw
