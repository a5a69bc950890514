"""What to label next: queue orders and filters over a scene's candidates (vectorised, no loops).

Orders (``store.db.records.QueueOrder``):
- ``uncertain``: score nearest 0.5 first (the model learns most from these);
- ``score``: highest score first (accept / reject the model's proposals);
- ``random``: a fixed shuffle for a seed (an unbiased sample for evaluation);
- ``scene``: the sampler's order (candidates as they lie in the scene).
Ties keep the sampler's order, so every order is deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from store.errors import ConfigError

ORDERS: tuple[str, ...] = ("uncertain", "score", "random", "scene")

#: current-label codes kept per candidate in memory (``LabelCodes``)
NONE, FEASIBLE, INFEASIBLE, SKIP, DISPUTED = 0, 1, 2, 3, 4
LABEL_CODES: dict[str, int] = {"feasible": FEASIBLE, "infeasible": INFEASIBLE, "skip": SKIP, "disputed": DISPUTED}
CODE_LABELS: dict[int, str] = {v: k for k, v in LABEL_CODES.items()}
#: label filter choices -> accepted codes
LABEL_FILTERS: dict[str, tuple[int, ...]] = {
    "unlabelled": (NONE,),
    "all": (NONE, FEASIBLE, INFEASIBLE, SKIP, DISPUTED),
    "labelled": (FEASIBLE, INFEASIBLE, SKIP, DISPUTED),
    "feasible": (FEASIBLE,),
    "infeasible": (INFEASIBLE,),
    "skip": (SKIP,),
    "disputed": (DISPUTED,),
}
ANY = "any"


def order_indices(scores: np.ndarray, order: str, seed: int = 0) -> np.ndarray:
    """Candidate indices in queue order.

    scores: (N,) float in [0, 1] (CNN score, or the sampler's quality before a model exists).
    Returns (N,) int64, a permutation of ``arange(N)``.
    """
    scores = np.asarray(scores, dtype=np.float64)
    n = len(scores)
    if order == "uncertain":
        return np.argsort(np.abs(scores - 0.5), kind="stable")
    if order == "score":
        return np.argsort(-scores, kind="stable")
    if order == "random":
        return np.random.default_rng(seed).permutation(n).astype(np.int64)
    if order == "scene":
        return np.arange(n, dtype=np.int64)
    raise ConfigError(f"queue order {order!r}: choose one of {', '.join(ORDERS)}")


@dataclass(frozen=True)
class CandidateFilter:
    """Which candidates are shown and queued.

    label: a key of ``LABEL_FILTERS``; score_range: inclusive [lo, hi] on the shown score;
    source: of the latest label (``"any"`` for all); operator: candidates this operator has a
    current label on (``"any"`` for all). An unlabelled candidate passes only ``"any"``.
    candidates: only these candidate ids (e.g. a report's likely label errors, reviewed with the
    usual keys); None: every candidate.
    """

    label: str = "all"
    score_range: tuple[float, float] = (0.0, 1.0)
    source: str = ANY
    operator: str = ANY
    candidates: frozenset[int] | None = None

    def __post_init__(self) -> None:
        if self.label not in LABEL_FILTERS:
            raise ConfigError(f"label filter {self.label!r}: choose one of {', '.join(LABEL_FILTERS)}")
        lo, hi = self.score_range
        if not 0.0 <= lo <= hi <= 1.0:
            raise ConfigError(f"score range {self.score_range}: expected 0 <= lo <= hi <= 1")

    def mask(
        self,
        scores: np.ndarray,
        codes: np.ndarray,
        sources: np.ndarray,
        operator_codes: np.ndarray | None,
        ids: np.ndarray | None = None,
    ) -> np.ndarray:
        """(N,) bool: which candidates pass.

        scores: (N,) float; codes: (N,) int8 overall label codes; sources: (N,) object array of the
        latest label's source ("" where unlabelled); operator_codes: (N,) int8 the filter
        operator's own label codes (ignored, may be None, when ``operator`` is ``"any"``); ids:
        (N,) int64 candidate ids (needed when ``candidates`` is set; None there passes nothing).
        """
        lo, hi = self.score_range
        keep = np.isin(codes, LABEL_FILTERS[self.label]) & (scores >= lo) & (scores <= hi)
        if self.source != ANY:
            keep &= sources == self.source
        if self.operator != ANY:
            keep &= operator_codes != NONE if operator_codes is not None else False
        if self.candidates is not None:
            wanted = np.fromiter(self.candidates, np.int64, len(self.candidates))
            keep &= np.isin(ids, wanted) if ids is not None else False
        return keep


def queue_indices(
    scores: np.ndarray,
    codes: np.ndarray,
    sources: np.ndarray,
    operator_codes: np.ndarray | None,
    order: str,
    candidate_filter: CandidateFilter,
    seed: int = 0,
    ids: np.ndarray | None = None,
) -> np.ndarray:
    """(K,) int64 indices of the candidates passing the filter, in queue order (ids: (N,) candidate ids)."""
    idx = order_indices(scores, order, seed)
    return idx[candidate_filter.mask(scores, codes, sources, operator_codes, ids)[idx]]
