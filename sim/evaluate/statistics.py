"""Rates and their 95 % intervals from a bootstrap over heaps: the attempts within one heap are
correlated (the same parts, states that follow from each other), so heaps are resampled, not
attempts; the lead's interval resamples both arms on the same heaps (paired)."""

from __future__ import annotations

import numpy as np


def rate(n: int, k: int) -> float | None:
    """``k / n`` to 4 decimals; None when ``n`` is 0."""
    return round(k / n, 4) if n else None


def bootstrap_ci(
    successes: np.ndarray, attempts: np.ndarray, resamples: int = 2000, seed: int = 0, level: float = 0.95
) -> list[float] | None:
    """Percentile interval of the pooled rate sum(successes) / sum(attempts), resampling heaps.

    successes, attempts: (H,) per heap. Each resample draws H heaps with replacement (the
    attempts of one heap stay together: they are correlated); resamples with no attempt are
    dropped. None when there is no attempt at all.
    """
    s = np.asarray(successes, dtype=np.float64)
    a = np.asarray(attempts, dtype=np.float64)
    if len(a) == 0 or a.sum() == 0:
        return None
    idx = _heap_resamples(len(a), resamples, seed)
    total = a[idx].sum(axis=1)
    return _percentiles(s[idx].sum(axis=1)[total > 0] / total[total > 0], level)


def bootstrap_lead_ci(
    six: np.ndarray, four: np.ndarray, resamples: int = 2000, seed: int = 0, level: float = 0.95
) -> list[float] | None:
    """Percentile interval of the lead of the 6-DoF arm's pooled rate over the 4-DoF arm's, paired:
    each resample draws the same heaps for both arms.

    six, four: (H, 2) per heap, [successes, attempts] of that arm (each over its own judged
    attempts); resamples where either arm has no attempt are dropped. None when one arm has none.
    """
    s6, s4 = np.asarray(six, dtype=np.float64), np.asarray(four, dtype=np.float64)
    if len(s6) == 0 or s6[:, 1].sum() == 0 or s4[:, 1].sum() == 0:
        return None
    idx = _heap_resamples(len(s6), resamples, seed)
    sums6, sums4 = s6[idx].sum(axis=1), s4[idx].sum(axis=1)  # (R, 2) each
    both = (sums6[:, 1] > 0) & (sums4[:, 1] > 0)
    return _percentiles(sums6[both, 0] / sums6[both, 1] - sums4[both, 0] / sums4[both, 1], level)


def _heap_resamples(heaps: int, resamples: int, seed: int) -> np.ndarray:
    """(resamples, heaps) heap indices drawn with replacement."""
    return np.random.default_rng(seed).integers(0, heaps, size=(resamples, heaps))


def _percentiles(values: np.ndarray, level: float) -> list[float]:
    tail = (1 - level) / 2
    lo, hi = np.quantile(values, [tail, 1 - tail])
    return [round(float(lo), 4), round(float(hi), 4)]
