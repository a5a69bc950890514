"""Small scenes and candidates made in memory for the database tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from store.camera import PinholeCamera
from store.candidates import Candidates, candidate_ids
from store.scene import Scene, SceneSource, sha256_arrays


def make_scene(seed: int = 0, path: Path | None = None, size: tuple[int, int] = (8, 6)) -> Scene:
    """A tiny flat scene whose content hash depends on ``seed`` (and on ``path``'s bytes if given)."""
    w, h = size
    depth = np.full((h, w), 0.5 + 0.01 * seed, dtype=np.float32)
    content_hash = sha256_arrays(depth)
    if path is not None:
        from store.scene import sha256_file

        content_hash = sha256_file(path)
    camera = PinholeCamera(width=w, height=h, fx=100.0, fy=100.0, cx=w / 2, cy=h / 2)
    source = SceneSource(
        path=path or Path(f"/nonexistent/scene{seed}.zip"), format="synthetic", content_hash=content_hash
    )
    return Scene(depth=depth, valid=np.ones((h, w), bool), camera=camera, source=source)


def make_candidates(scene_id: str, n: int, seed: int = 0, sampler: dict | None = None) -> Candidates:
    """``n`` random candidates with distinct stable ids on ``scene_id``."""
    rng = np.random.default_rng(seed)
    uv = rng.uniform(0, 1000, size=(n, 2, 2)).astype(np.float32)
    ids = candidate_ids(scene_id, uv)
    assert len(np.unique(ids)) == n
    m = rng.normal(size=(n, 2, 3)).astype(np.float32)
    return Candidates(
        ids=ids,
        contacts_uv=uv,
        contacts_m=m,
        center_uv=uv.mean(axis=1),
        center_m=m.mean(axis=1),
        angle_rad=rng.uniform(-np.pi / 2, np.pi / 2, n).astype(np.float32),
        width_m=rng.uniform(0.01, 0.08, n).astype(np.float32),
        width_px=rng.uniform(5, 80, n).astype(np.float32),
        finger_px=rng.uniform(5, 20, n).astype(np.float32),
        quality=rng.uniform(0, 1, n).astype(np.float32),
        scene_id=scene_id,
        sampler=sampler if sampler is not None else {"seed": seed, "friction": 0.4},
    )


def seeded(store, n_scenes: int = 2, per_scene: int = 20) -> list[Candidates]:
    """Add ``n_scenes`` scenes with ``per_scene`` candidates each to ``store``; returns the candidates."""
    out = []
    for k in range(n_scenes):
        scene_id = store.add_scene(make_scene(k))
        candidates = make_candidates(scene_id, per_scene, seed=k)
        store.add_candidates(candidates)
        out.append(candidates)
    return out
