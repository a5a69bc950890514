"""The files of an Ensenso file camera (``.zip`` / ``.enscam`` archive or folder): which stereo
captures it holds, their bytes (with size limits) and their grey images.

A capture is ``<base>_left.png`` + ``<base>_right.png`` + ``<base>_calib.json``; flex-view
captures (``<base>_NN_left.png``) use their first image pair. Captures are ordered by base name.
"""

from __future__ import annotations

import re
import zipfile
import zlib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

import cv2
import numpy as np

from store.errors import SceneFormatError
from store.readers import common
from store.readers.png import png_header

#: largest archive member binpick inflates (a raw 1280x1024 PNG is about 0.6 MB)
MAX_MEMBER_BYTES = 256 * 1024 * 1024
#: the most bytes read out of one archive in all (members add up: a real N35 capture holds 1.3 MB)
MAX_ARCHIVE_BYTES = 256 * 1024 * 1024
_CALIB = re.compile(r"^(?P<base>.+)_calib\.json$")


@dataclass(frozen=True)
class CaptureFiles:
    """Member names (archive) or file names (folder) of one capture."""

    base: str
    left: str
    right: str
    calib: str


def captures_in(names: Iterable[str]) -> list[CaptureFiles]:
    """The stereo captures among file names (paths inside an archive or folder), by base name."""
    names = set(names)
    found = []
    for name in sorted(names):
        match = _CALIB.match(PurePosixPath(name).name)
        if not match:
            continue
        stem = name[: -len("_calib.json")]
        for left, right in ((f"{stem}_left.png", f"{stem}_right.png"), (f"{stem}_00_left.png", f"{stem}_00_right.png")):
            if left in names and right in names:
                found.append(CaptureFiles(match["base"], left, right, name))
                break
    return found


def is_file_camera_folder(path: Path) -> bool:
    """True when ``path`` is a folder holding at least one stereo capture (not searched deeper)."""
    try:
        return path.is_dir() and bool(captures_in(p.name for p in path.iterdir() if p.is_file()))
    except OSError:
        return False


def capture_names(path: Path) -> list[str]:
    """Base names of the stereo captures of a file camera, in the order :func:`read` returns them."""
    members = Members(path)
    try:
        return [c.base for c in captures_in(members.names)]
    finally:
        if members.archive is not None:
            members.archive.close()


class Members:
    """Uniform byte access to the files of a zip/.enscam archive or a folder."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.archive: zipfile.ZipFile | None = None
        self.read_total = 0  # bytes read out of the archive so far (see MAX_ARCHIVE_BYTES)
        if path.is_dir():
            self.names = [p.name for p in path.iterdir() if p.is_file()]
            return
        try:
            self.archive = zipfile.ZipFile(path)
            infos = self.archive.infolist()
        except FileNotFoundError:
            raise SceneFormatError(f"{path}: no such file") from None
        except (zipfile.BadZipFile, OSError, EOFError) as error:
            raise SceneFormatError(f"{path}: not a readable zip archive ({error})") from None
        self.sizes = {info.filename: info.file_size for info in infos}
        self.names = [info.filename for info in infos if not info.is_dir()]

    def read(self, name: str, limit: int = MAX_MEMBER_BYTES) -> bytes:
        """The bytes of member ``name``, refused (before reading) above ``limit`` bytes."""
        if self.archive is None:
            return common.read_bytes(self.path / name, limit)
        if self.sizes[name] > limit:
            raise SceneFormatError(f"{self.path}: member {name} claims {self.sizes[name]:,} bytes, too large")
        self.read_total += self.sizes[name]
        if self.read_total > MAX_ARCHIVE_BYTES:
            raise SceneFormatError(
                f"{self.path}: its members add up to more than the {MAX_ARCHIVE_BYTES:,} bytes binpick reads"
                f" from one archive (at {name})"
            )
        try:
            return self.archive.read(name)
        except RuntimeError as error:  # zipfile's "File ... is encrypted, password required for extraction"
            raise SceneFormatError(f"{self.path}: member {name} cannot be read ({error})") from None
        except (zipfile.BadZipFile, zlib.error, OSError, EOFError, ValueError, NotImplementedError) as error:
            raise SceneFormatError(f"{self.path}: member {name} is truncated or corrupt ({error})") from None


def decode_grey(raw: bytes, name: str, path: Path, size: tuple[int, int]) -> np.ndarray:
    header = png_header(raw)
    if header is None:
        raise SceneFormatError(f"{path}: {name} is not a PNG file")
    if (header[0], header[1]) != size:
        raise SceneFormatError(f"{path}: {name} is {header[0]}x{header[1]}, the camera JSON says {size[0]}x{size[1]}")
    common.check_png_chunks(raw, f"{path}: {name}")
    decoded, said = common.decode_image(raw)
    if decoded is None:
        raise SceneFormatError(f"{path}: {name} is not a readable PNG{common.because(said)}")
    image = np.asarray(decoded)
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
    if image.dtype == np.uint16:
        image = (image // 256).astype(np.uint8)
    if image.dtype != np.uint8:
        raise SceneFormatError(f"{path}: {name} must be an 8-bit grey image, got {image.dtype}")
    if (image.shape[1], image.shape[0]) != size:
        raise SceneFormatError(
            f"{path}: {name} is {image.shape[1]}x{image.shape[0]}, the camera JSON says {size[0]}x{size[1]}"
        )
    return image
