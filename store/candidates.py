"""``Candidates``: grasp candidates on one scene as a struct of arrays, and their stable ids.

The data type lives in ``store`` because the database persists it; ``model.sampling`` computes
it. Frames and units: see :mod:`store.camera` (camera frame, metres, pixels ``(u, v)``).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

_MASK64 = np.uint64(0xFFFFFFFFFFFFFFFF)


def _splitmix64(x: np.ndarray) -> np.ndarray:
    """Vectorised splitmix64 finaliser: (N,) uint64 -> (N,) uint64, a good 64-bit mixer."""
    with np.errstate(over="ignore"):
        x = (x + np.uint64(0x9E3779B97F4A7C15)) & _MASK64
        x = ((x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)) & _MASK64
        x = ((x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)) & _MASK64
        return x ^ (x >> np.uint64(31))


def candidate_ids(scene_id: str, contacts_uv: np.ndarray, quantum_px: float = 0.25) -> np.ndarray:
    """Stable ids from the scene and the contact pixels.

    scene_id: ``Scene.scene_id``; contacts_uv: (N, 2, 2) pixels (contact, uv).
    Returns (N,) int64. Contacts are quantised to ``quantum_px`` and put in a canonical order, so
    the same grasp sampled again (in any order, with contacts swapped) gets the same id.
    """
    c = np.asarray(contacts_uv, dtype=np.float64)
    if c.ndim != 3 or c.shape[1:] != (2, 2):
        raise ValueError(f"contacts_uv: expected (N, 2, 2), got {c.shape}")
    q = np.round(c / quantum_px).astype(np.int64).reshape(-1, 4)
    swap = (q[:, 2] < q[:, 0]) | ((q[:, 2] == q[:, 0]) & (q[:, 3] < q[:, 1]))
    q[swap] = q[swap][:, [2, 3, 0, 1]]
    seed = np.uint64(hash_str64(scene_id))
    h = np.full(len(q), seed, dtype=np.uint64)
    for k in range(4):  # four coordinates, not a loop over candidates
        h = _splitmix64(h ^ q[:, k].astype(np.uint64))
    return h.view(np.int64)


def hash_str64(text: str) -> int:
    """Deterministic 63-bit hash of a string (Python's ``hash`` is salted per process)."""
    return int.from_bytes(hashlib.blake2b(text.encode(), digest_size=8).digest(), "little") >> 1


def id_to_hex(ids: np.ndarray | int) -> list[str] | str:
    """Candidate id(s) as 16-digit hex strings (for JSON and UI, where 64-bit ints lose precision)."""
    if isinstance(ids, int | np.integer):
        return f"{int(ids) & 0xFFFFFFFFFFFFFFFF:016x}"
    big_endian = np.ascontiguousarray(np.asarray(ids, dtype=np.int64).reshape(-1), dtype=">i8")
    digits = big_endian.tobytes().hex().encode("ascii")
    return np.frombuffer(digits, dtype="S16").astype("U16").tolist()


def hex_to_id(text: str) -> int:
    """Inverse of :func:`id_to_hex` for one id: 16 hex digits -> signed int64."""
    value = int(text, 16)
    return value - (1 << 64) if value >= 1 << 63 else value


@dataclass(frozen=True, eq=False)
class Candidates:
    """N antipodal grasp candidates on one scene, in the scene's camera frame.

    ids: (N,) int64, :func:`candidate_ids` of ``scene_id`` and ``contacts_uv``.
    contacts_uv: (N, 2, 2) float32 pixels of contact 1 and contact 2.
    contacts_m: (N, 2, 3) float32 camera-frame metres of the two contacts.
    center_uv: (N, 2) float32 pixels of the grasp centre (projection of ``center_m``).
    center_m: (N, 3) float32 camera-frame metres, midpoint of the 3D contacts.
    angle_rad: (N,) float32 ψ, angle of the closing direction (contact 1 -> 2) in the image,
        from +u towards +v, wrapped to [-π/2, π/2).
    width_m: (N,) float32 3D distance between the contacts.
    width_px: (N,) float32 image distance between the contacts.
    finger_px: (N,) float32 the rectangle's jaw size d in pixels at the centre's depth.
    quality: (N,) float32 the sampler's own geometric quality in [0, 1] (friction-cone margin),
        used for suppression and ordering before a CNN has scored anything.
    scene_id: the scene these candidates belong to.
    sampler: JSON-able sampler parameters (gripper, thresholds, seed) kept with the candidates.
    """

    ids: np.ndarray
    contacts_uv: np.ndarray
    contacts_m: np.ndarray
    center_uv: np.ndarray
    center_m: np.ndarray
    angle_rad: np.ndarray
    width_m: np.ndarray
    width_px: np.ndarray
    finger_px: np.ndarray
    quality: np.ndarray
    scene_id: str
    sampler: dict[str, Any] = field(default_factory=dict)

    ARRAY_FIELDS: ClassVar[tuple[str, ...]] = (
        "ids",
        "contacts_uv",
        "contacts_m",
        "center_uv",
        "center_m",
        "angle_rad",
        "width_m",
        "width_px",
        "finger_px",
        "quality",
    )

    def __post_init__(self) -> None:
        n = len(self.ids)
        shapes = {
            "contacts_uv": (n, 2, 2),
            "contacts_m": (n, 2, 3),
            "center_uv": (n, 2),
            "center_m": (n, 3),
        }
        for name in self.ARRAY_FIELDS:
            a = getattr(self, name)
            want = shapes.get(name, (n,))
            if a.shape != want:
                raise ValueError(f"Candidates.{name}: expected shape {want}, got {a.shape}")

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def closing_m(self) -> np.ndarray:
        """(N, 3) float64 unit closing (stroke) direction, contact 1 -> contact 2, camera frame."""
        d = self.contacts_m[:, 1].astype(np.float64) - self.contacts_m[:, 0]
        return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)

    def subset(self, index: np.ndarray | slice) -> Candidates:
        """The candidates at ``index`` (boolean mask, integer indices or slice), same scene."""
        arrays = {name: getattr(self, name)[index] for name in self.ARRAY_FIELDS}
        return Candidates(**arrays, scene_id=self.scene_id, sampler=dict(self.sampler))

    def concat(self, other: Candidates) -> Candidates:
        """These candidates, then ``other``'s (same scene; this one's sampler record)."""
        if other.scene_id != self.scene_id:
            raise ValueError(f"concat: scenes differ: {self.scene_id!r} and {other.scene_id!r}")
        arrays = {name: np.concatenate([getattr(self, name), getattr(other, name)]) for name in self.ARRAY_FIELDS}
        return Candidates(**arrays, scene_id=self.scene_id, sampler=dict(self.sampler))

    def arrays(self) -> dict[str, np.ndarray]:
        """The array fields by name (for persistence and ``np.savez``)."""
        return {name: getattr(self, name) for name in self.ARRAY_FIELDS}

    @classmethod
    def empty(cls, scene_id: str, sampler: dict[str, Any] | None = None) -> Candidates:
        z = np.zeros
        return cls(
            ids=z(0, np.int64),
            contacts_uv=z((0, 2, 2), np.float32),
            contacts_m=z((0, 2, 3), np.float32),
            center_uv=z((0, 2), np.float32),
            center_m=z((0, 3), np.float32),
            angle_rad=z(0, np.float32),
            width_m=z(0, np.float32),
            width_px=z(0, np.float32),
            finger_px=z(0, np.float32),
            quality=z(0, np.float32),
            scene_id=scene_id,
            sampler=dict(sampler or {}),
        )

    @classmethod
    def concatenate(cls, parts: list[Candidates]) -> Candidates:
        """Candidates of one scene from several batches (all ``scene_id`` equal)."""
        if not parts:
            raise ValueError("concatenate: need at least one Candidates")
        arrays = {name: np.concatenate([getattr(p, name) for p in parts]) for name in cls.ARRAY_FIELDS}
        return cls(**arrays, scene_id=parts[0].scene_id, sampler=dict(parts[0].sampler))
