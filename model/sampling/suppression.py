"""Step 4 of :mod:`model.sampling`: non-maximum suppression of near-duplicate candidates in
centre and angle, through a grid (no all-pairs matrix)."""

from __future__ import annotations

import numpy as np


def suppress_duplicates(
    center_uv: np.ndarray, angle_rad: np.ndarray, score: np.ndarray, radius_px: float, angle_tol_rad: float
) -> np.ndarray:
    """Indices of the candidates that survive non-maximum suppression in centre and angle.

    A candidate is dropped when a better one (higher ``score``; ties: lower index) lies within
    ``radius_px`` and ``angle_tol_rad`` (angles of undirected lines, period π). First the best per
    grid cell of (radius x radius x angle) is kept, then each of those is compared with the
    best of the 27 neighbouring cells. Returns sorted int64 indices.
    """
    n = len(center_uv)
    if n == 0:
        return np.zeros(0, np.int64)
    n_bins = max(1, int(np.pi // angle_tol_rad))
    bin_width = np.pi / n_bins
    cu = np.floor(center_uv[:, 0] / radius_px).astype(np.int64)
    cv = np.floor(center_uv[:, 1] / radius_px).astype(np.int64)
    ca = np.floor((angle_rad + np.pi / 2) / bin_width).astype(np.int64) % n_bins
    cu -= cu.min() - 1
    cv -= cv.min() - 1
    span_u = int(cu.max()) + 2
    key = (cv * span_u + cu) * n_bins + ca
    # best per cell: order by key, then score descending, then index
    order = np.lexsort((np.arange(n), -score, key))
    first = np.ones(n, bool)
    first[1:] = key[order][1:] != key[order][:-1]
    best = order[first]  # one per occupied cell, sorted by key
    best_key = key[best]
    keep = np.ones(len(best), bool)
    for du in (-1, 0, 1):  # 27 neighbour cells: constant work per candidate, vectorised
        for dv in (-1, 0, 1):
            for da in (-1, 0, 1):
                if du == dv == da == 0:
                    continue
                nb_key = ((cv[best] + dv) * span_u + cu[best] + du) * n_bins + (ca[best] + da) % n_bins
                pos = np.searchsorted(best_key, nb_key)
                pos_ok = pos < len(best_key)
                pos = np.where(pos_ok, pos, 0)
                present = pos_ok & (best_key[pos] == nb_key)
                other = best[pos]
                near = np.linalg.norm(center_uv[other] - center_uv[best], axis=1) < radius_px
                dang = np.abs((angle_rad[other] - angle_rad[best] + np.pi / 2) % np.pi - np.pi / 2)
                better = (score[other] > score[best]) | ((score[other] == score[best]) & (other < best))
                keep &= ~(present & near & (dang < angle_tol_rad) & better)
    return np.sort(best[keep])
