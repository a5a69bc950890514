"""A retrain in a background process, with progress, cancel and its outcome (the app's Model tab).

:class:`RetrainJob` runs :func:`annotator.retrain.retrain` in a child process (``multiprocessing``
with the spawn start method: a fresh interpreter, none of the server's threads), niced and with
one torch thread by default, so labelling in the server stays responsive. The child opens the
database itself (SQLite WAL: its reads never block the server's label writes) and sends events
through a queue: those of :func:`annotator.retrain.retrain` (``phase``, ``crops``, ``epoch``) and
one that ends the job::

    {"kind": "finished", "result": RetrainResult.to_dict()}
    {"kind": "failed", "message": one line}
    {"kind": "cancelled"}

Cancel sends SIGTERM; the child turns it into :class:`annotator.retrain.RetrainCancelled` at once
(the checkpoint is written to a temporary folder that is then removed), unless it is already
committing (renaming the finished folder into place and registering it), which completes: a
cancelled job leaves no model version and no folder, a finished one a whole checkpoint.
"""

from __future__ import annotations

import multiprocessing
import os
import queue
import shutil
import signal
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from annotator.retrain import Event, RetrainCancelled, RetrainConfig, retrain
from store.errors import BinpickError

Status = Literal["starting", "running", "finished", "failed", "cancelled"]
#: how nice (lower priority) the retrain process is: the server's labelling comes first
NICE = 10
#: seconds a cancelled child is given to clean up before it is killed
CANCEL_GRACE_S = 30.0


@dataclass
class JobState:
    """What the Model tab shows of a job: status, phase, epochs done, per-epoch history, outcome.

    history: one dict per epoch (``epoch``, ``train_loss``, ``average_precision``, ...);
    result: :meth:`annotator.retrain.RetrainResult.to_dict` once finished; message: why it failed.
    """

    status: Status = "starting"
    phase: str = ""
    epoch: int = 0
    epochs: int = 0
    crops: int = 0
    history: list[dict[str, Any]] = field(default_factory=list)
    result: dict[str, Any] | None = None
    message: str = ""
    started: float = field(default_factory=time.time)
    ended: float | None = None

    @property
    def done(self) -> bool:
        return self.status in ("finished", "failed", "cancelled")

    @property
    def fraction(self) -> float:
        """Progress in [0, 1]: epochs done over epochs (1 once finished)."""
        if self.status == "finished":
            return 1.0
        return self.epoch / self.epochs if self.epochs else 0.0

    def apply(self, event: Event) -> None:
        """Fold one event of the child into the state."""
        kind = event.get("kind")
        if kind == "phase":
            self.phase = str(event["phase"])
            self.status = "running"
        elif kind == "crops":
            self.crops += int(event["count"])
        elif kind == "epoch":
            self.epoch = int(event["epoch"])
            self.history.append({k: v for k, v in event.items() if k not in ("kind", "epochs")})
        elif kind == "finished":
            self.status, self.result, self.phase = "finished", event["result"], "done"
        elif kind == "failed":
            self.status, self.message = "failed", str(event["message"])
        elif kind == "cancelled":
            self.status, self.message = "cancelled", "cancelled; nothing was written"
        if self.done and self.ended is None:
            self.ended = time.time()


def _child(db_path: str, out: str, parent: str | None, config: RetrainConfig, events: Any, nice: int) -> None:
    """The retrain process: nice, cancel on SIGTERM (except while committing), events to the queue."""
    from store.db import LabelStore

    committing = False

    def on_term(_signum: int, _frame: object) -> None:
        if not committing:
            raise RetrainCancelled()

    def emit(event: Event) -> None:
        nonlocal committing
        if event.get("phase") == "commit":
            committing = True  # the folder is complete: rename and register it whatever comes
        events.put(event)

    signal.signal(signal.SIGTERM, on_term)
    if nice:
        os.nice(nice)
    try:
        with LabelStore.open(db_path, create=False) as store:
            result = retrain(store, Path(out), None if parent is None else Path(parent), config, on_event=emit)
        events.put({"kind": "finished", "result": result.to_dict()})
    except RetrainCancelled:
        events.put({"kind": "cancelled"})
    except BinpickError as error:
        events.put({"kind": "failed", "message": str(error)})
    except Exception as error:  # reported, never a silent death of the job
        traceback.print_exc()
        events.put({"kind": "failed", "message": f"{type(error).__name__}: {error}"})


class RetrainJob:
    """One retrain of ``db_path``'s labels into checkpoint folder ``out``, in a background process.

    parent: the checkpoint to fine-tune (None with ``config.scratch``). on_event: called (from the
    job's reader thread) with each event after the state took it in. threads: the child's torch
    threads (``config.train.threads`` wins when set); nice: its nice increment.
    """

    def __init__(
        self,
        db_path: Path | str,
        out: Path | str,
        parent: Path | str | None,
        config: RetrainConfig,
        on_event: Callable[[Event], None] | None = None,
        threads: int = 1,
        nice: int = NICE,
    ) -> None:
        self.db_path = Path(db_path)
        self.out = Path(out)
        self.parent = None if parent is None else Path(parent)
        if config.train.threads is None:
            config = replace(config, train=replace(config.train, threads=threads))
        self.config = config
        self.state = JobState(epochs=config.train.epochs)
        self._on_event = on_event
        self._nice = nice
        self._lock = threading.Lock()
        self._cancel_requested = False
        self._ctx = multiprocessing.get_context("spawn")
        self._events: Any = self._ctx.Queue()
        self._process: Any = None
        self._reader: threading.Thread | None = None

    def start(self) -> RetrainJob:
        args = (str(self.db_path), str(self.out), None if self.parent is None else str(self.parent))
        self._process = self._ctx.Process(
            target=_child, args=(*args, self.config, self._events, self._nice), name="binpick-retrain", daemon=True
        )
        self._process.start()
        self._reader = threading.Thread(target=self._read, name="retrain-events", daemon=True)
        self._reader.start()
        return self

    def _read(self) -> None:
        """Take the child's events until one ends the job, or the child is gone without one."""
        while True:
            try:
                event = self._events.get(timeout=0.2)
            except queue.Empty:
                if self._process.is_alive():
                    continue
                try:  # it may have put its last event just before exiting
                    event = self._events.get(timeout=1.0)
                except queue.Empty:
                    event = self._vanished()
            self._take(event)
            if self.state.done:
                break
        self._process.join(timeout=CANCEL_GRACE_S)

    def _vanished(self) -> Event:
        """The child exited without a last word (killed before its handler was set, or crashed)."""
        self._clean_partial()
        if self._cancel_requested:
            return {"kind": "cancelled"}
        return {"kind": "failed", "message": f"the retrain process exited with status {self._process.exitcode}"}

    def _take(self, event: Event) -> None:
        with self._lock:
            self.state.apply(event)
        if self._on_event is not None:
            try:
                self._on_event(event)
            except Exception:  # a listener's error does not stop the job's bookkeeping
                traceback.print_exc()

    def cancel(self) -> None:
        """Stop the retrain: nothing is written unless it was already committing (then it finishes)."""
        if self._process is None or self.state.done:
            return
        self._cancel_requested = True
        if self._process.is_alive():
            self._process.terminate()

    def wait(self, timeout: float | None = None) -> JobState:
        """Block until the job ended (or ``timeout`` seconds passed); returns the state."""
        if self._reader is not None:
            self._reader.join(timeout)
        return self.state

    def kill(self) -> None:
        """Stop the child at once (the server is shutting down); its temporary folder is removed."""
        if self._process is not None and self._process.is_alive():
            self._cancel_requested = True
            self._process.terminate()
            self._process.join(timeout=CANCEL_GRACE_S)
            if self._process.is_alive():
                self._process.kill()
        self._clean_partial()

    def _clean_partial(self) -> None:
        """Remove what a child killed mid-write left beside ``out`` (store.write's ``.<name>.*.partial``)."""
        if self.out.parent.is_dir():
            for partial in self.out.parent.glob(f".{self.out.name}.*.partial"):
                shutil.rmtree(partial, ignore_errors=True)
