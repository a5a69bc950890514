"""What binpick reads of a synthetic heap (``binpick synth`` output) besides its depth: whether the
scene has a ground-truth sidecar, and so how high its heap stands.

A synthetic scene ``<dir>/<stem>.<ext>`` has its ground truth in ``<dir>/<stem>.gt.json``
(:mod:`sim.ground_truth` writes and reads the sidecar's contents; the scene readers skip it). The
real-depth guards (:mod:`model.guards`) work up to ``max_height_m`` above the heap's support: for a
real bin the gripper's largest opening, for a synthetic heap :data:`SYNTHETIC_HEAP_HEIGHT_M`. The
commands and the app, which know the scene's path, read it here and hand it to the guards
(:meth:`model.guards.GuardConfig.with_heap_height`); the model layer never looks at files.
"""

from __future__ import annotations

from pathlib import Path

#: the name ending of a scene's ground-truth sidecar: ``<stem>.gt.json`` beside ``<stem>.<ext>``
GROUND_TRUTH_SUFFIX = ".gt.json"

#: working-volume height above the support plane for a synthetic heap (metres): up to 25 parts
#: stacked about 150 mm above the table their bin stands on (the support plane found).
SYNTHETIC_HEAP_HEIGHT_M = 0.2


def ground_truth_path(scene_path: Path | str) -> Path:
    """``dir/stem.tif`` -> ``dir/stem.gt.json``, where a synthetic scene's ground truth lies."""
    path = Path(scene_path)
    return path.with_name(path.stem + GROUND_TRUTH_SUFFIX)


def is_synthetic_heap(scene_path: Path | str) -> bool:
    """True for a scene file with a ground-truth sidecar beside it (written by ``binpick synth``)."""
    return ground_truth_path(scene_path).is_file()


def heap_height_m(scene_path: Path | str) -> float | None:
    """How far (m) above its support the heap of the scene at ``scene_path`` reaches:
    :data:`SYNTHETIC_HEAP_HEIGHT_M` for a synthetic heap, None for any other scene (the guards'
    own default, the gripper's largest opening, applies)."""
    return SYNTHETIC_HEAP_HEIGHT_M if is_synthetic_heap(scene_path) else None
