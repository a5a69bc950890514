"""Peak memory of ``binpick picks import`` for ``binpick bench`` (section ``picks-memory``).

Logs over the sample scenes (``sample_scenes/picks.jsonl``'s 8 lines repeated, each copy with its
own ``attempt`` and ``cycle``: another import key, so every line is stored) are written to a temp
folder and imported into a new database by ``binpick picks import`` in a child process; its peak
resident set (``ru_maxrss`` of that child, from ``os.wait4``) is reported in MB (10^6 bytes):

- ``floor_8_lines_mb``: the 8-line sample log: the interpreter, torch and open3d imports, the 8
  scenes read and sampled (what every import costs before its first line).
- ``lines_200k_mb``: 200,000 lines (``lines_200k_s``: its wall time; ``lines_200k_imported``: the
  attempts stored). Target < 500 MB.
- ``fifo_refused_s`` / ``device_refused_s``: wall time of the same command with a FIFO
  (``os.mkfifo``) and ``/dev/zero`` as the log (refused at once, exit status 2; the floor's
  interpreter start-up included), with the exit status (``*_exit``).

``--quick``: 20,000 lines instead of 200,000 (the keys say the count).
"""

from __future__ import annotations

import json
import os
import signal
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

SAMPLE_SCENES = Path(__file__).resolve().parent.parent / "sample_scenes"
#: a refusal that takes longer than this is reported as blocked (the child is killed)
REFUSAL_TIMEOUT_S = 120.0


def write_sample_log(path: Path, lines: int) -> None:
    """``lines`` lines: the sample log's lines in turn, scenes as absolute paths, ``attempt`` the
    line's index and ``cycle`` its round (distinct import keys); written streamed."""
    base = [json.loads(line) for line in (SAMPLE_SCENES / "picks.jsonl").read_text().splitlines() if line.strip()]
    for record in base:
        record["scene"] = str((SAMPLE_SCENES / record["scene"]).absolute())
    with open(path, "w", encoding="utf-8") as fh:
        for i in range(lines):
            record = {**base[i % len(base)], "attempt": i, "cycle": f"memory-{i // len(base)}"}
            fh.write(json.dumps(record) + "\n")


def run_import(log: Path, db: Path, timeout_s: float = 3600.0) -> tuple[int, float, float, str]:
    """``binpick picks import LOG --db DB --json`` in a child process: (exit status, its peak RSS in
    MB, wall seconds, its stdout); exit status -9 when it ran past ``timeout_s`` (killed)."""
    argv = [sys.executable, "-c", "import sys; from cli.main import main; sys.exit(main())"]
    argv += ["picks", "import", str(log), "--db", str(db), "--json"]
    env = {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}
    with tempfile.TemporaryFile() as out:
        files = [(os.POSIX_SPAWN_DUP2, out.fileno(), 1), (os.POSIX_SPAWN_OPEN, 2, os.devnull, os.O_WRONLY, 0)]
        t0 = time.perf_counter()
        pid = os.posix_spawn(sys.executable, argv, env, file_actions=files)
        status, usage = _wait(pid, t0 + timeout_s)
        seconds = time.perf_counter() - t0
        out.seek(0)
        text = out.read().decode("utf-8", "replace")
    peak_mb = usage.ru_maxrss * 1024 / 1e6  # ru_maxrss is in KiB on Linux
    return os.waitstatus_to_exitcode(status), round(peak_mb, 1), round(seconds, 2), text


def _wait(pid: int, deadline: float) -> tuple[int, Any]:
    """(wait status, resource usage) of child ``pid`` (``os.wait4``: that child's own peak RSS),
    killed at ``deadline`` (a ``time.perf_counter`` value)."""
    while True:
        done, status, usage = os.wait4(pid, os.WNOHANG)
        if done:
            return status, usage
        if time.perf_counter() > deadline:
            os.kill(pid, signal.SIGKILL)
            _, status, usage = os.wait4(pid, 0)
            return status, usage
        time.sleep(0.02)


def _refusal(log: Path, db: Path) -> tuple[float, int]:
    """(wall seconds, exit status) of importing ``log`` (a FIFO or a device): refused at once."""
    code, _, seconds, _ = run_import(log, db, timeout_s=REFUSAL_TIMEOUT_S)
    return seconds, code


def run(quick: bool = False) -> dict[str, Any]:
    """``{"picks-memory": {...}}`` (module docstring)."""
    lines = 20_000 if quick else 200_000
    tag = f"lines_{lines // 1000}k"
    result: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for key, count in (("floor_8_lines", 8), (tag, lines)):
            log = folder / f"{key}.jsonl"
            write_sample_log(log, count)
            code, peak_mb, seconds, out = run_import(log, folder / f"{key}.db")
            result[f"{key}_mb"] = peak_mb
            if key == tag:
                result[f"{key}_s"] = seconds
                result[f"{key}_imported"] = json.loads(out)["imported"] if code == 0 else f"exit {code}"
            log.unlink()
        fifo = folder / "fifo.jsonl"
        os.mkfifo(fifo)
        result["fifo_refused_s"], result["fifo_exit"] = _refusal(fifo, folder / "fifo.db")
        result["device_refused_s"], result["device_exit"] = _refusal(Path("/dev/zero"), folder / "device.db")
    result["load_average"] = round(os.getloadavg()[0], 1)
    return {"picks-memory": result}
