"""What a tab will likely show next, computed before the key press that shows it.

Showing a candidate needs the model's details for it (its crop cut and the approach decoder run:
:meth:`annotator.grasps.SceneGrasps.detail`) and its physics hints (the cloud around the gripper):
about 0.1-0.5 s of CPU on this machine, most of a key press's time on the server. After each
selection the app asks a :class:`Prefetcher` for the candidates the queue serves next
(:meth:`annotator.session.LabellingSession.upcoming`); one background thread, at a lower CPU
priority than the server's own threads, computes them into the scene's caches. A key press that
comes first waits for the computation already under way instead of repeating it.
"""

from __future__ import annotations

import logging
import os
import threading
from collections import deque
from collections.abc import Iterable

from annotator.grasps import SceneGrasps, Scorer

log = logging.getLogger("binpick.prefetch")

#: requests waiting at most (older ones are dropped first: the tab has moved on)
MAX_PENDING = 4
#: how much nicer (Linux thread priority) the prefetch thread runs than the server
NICENESS = 5


class Prefetcher:
    """One background thread computing :meth:`SceneGrasps.prepare` (details and hints) on request."""

    def __init__(self, max_pending: int = MAX_PENDING, niceness: int = NICENESS) -> None:
        self._pending: deque[tuple[SceneGrasps, tuple[int, ...], Scorer, bool]] = deque(maxlen=max_pending)
        self._wake = threading.Condition()
        self._stop = False
        self._niceness = niceness
        #: candidates computed (tests and the benchmark read it)
        self.computed = 0
        self._thread = threading.Thread(target=self._run, name="prefetch", daemon=True)
        self._thread.start()

    def request(self, grasps: SceneGrasps, indices: Iterable[int], scorer: Scorer, six_dof: bool = True) -> None:
        """Compute the details and hints of candidates ``indices`` of ``grasps`` not prepared yet."""
        todo = tuple(int(i) for i in indices if not grasps.is_prepared(int(i), six_dof))
        if not todo:
            return
        with self._wake:
            self._pending.append((grasps, todo, scorer, bool(six_dof)))
            self._wake.notify()

    def idle(self) -> bool:
        """True when nothing is waiting to be computed (a computation may still be finishing)."""
        with self._wake:
            return not self._pending

    def close(self) -> None:
        with self._wake:
            self._stop = True
            self._pending.clear()
            self._wake.notify()
        self._thread.join(timeout=10.0)

    def _run(self) -> None:
        try:  # Linux: a thread's own nice value; elsewhere it runs at the process's priority
            os.setpriority(
                os.PRIO_PROCESS, threading.get_native_id(), os.getpriority(os.PRIO_PROCESS, 0) + self._niceness
            )
        except (AttributeError, OSError):
            pass
        while True:
            with self._wake:
                while not self._pending and not self._stop:
                    self._wake.wait()
                if self._stop:
                    return
                grasps, indices, scorer, six_dof = self._pending.popleft()
            try:
                grasps.prepare(indices, scorer, six_dof)
                self.computed += len(indices)
            except Exception:  # a prefetch is a guess: the key press computes (and reports) it again
                log.exception("prefetching candidates %s of %s", indices, grasps.scene_id)
