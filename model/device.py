"""Where torch runs: the device a command uses and the CPU threads it may take.

Every command that trains or scores (``binpick train`` / ``retrain`` / ``serve`` / ``predict``,
cross-validation, the benchmarks) picks its device and thread count here, so "CUDA when there is a
GPU, else the CPU" and "every core this process may use" mean the same everywhere.
"""

from __future__ import annotations

import os

# Before torch starts its OpenMP pool: threads that sleep instead of spinning when they wait. On a
# small shared CPU the spinning default made convolutions 2-4x slower under load (measured).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import torch


def pick_device(device: str | torch.device | None = None) -> torch.device:
    """``device`` if given (``"cpu"``, ``"cuda"``, ``"cuda:1"``, a :class:`torch.device`), else CUDA
    when available, else the CPU."""
    if device:
        return torch.device(device)
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def set_threads(threads: int | None) -> int:
    """Use ``threads`` torch threads (default: the cores this process may run on); returns the number."""
    if threads is None:
        threads = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    torch.set_num_threads(max(1, threads))
    return torch.get_num_threads()
