"""Shared fixtures: paths to the real captures, and the no-skip rule of CI."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
REAL = ROOT.parent / "shared" / "data" / "real"
ENSENSO_ZIP = REAL / "ensenso_n35_bins" / "13126031178767_150457.zip"
PCD_ORGANIZED = REAL / "pcl" / "table_scene_mug_stereo_textured.pcd"
PCD_UNORGANIZED = REAL / "pcl" / "head_segment_unorganized.pcd"
CORNELL_TIFF = REAL / "cornell" / "pcd0100d.tiff"
CORNELL_PNG = REAL / "cornell" / "pcd0100r.png"
CORNELL_RECTS = REAL / "cornell" / "pcd0100r_annotations.txt"


def require_real(path: Path) -> Path:
    """Return ``path``; skip (fail under BINPICK_NO_SKIPS=1, as in CI) when the real data is absent."""
    if not path.exists():
        pytest.skip(f"real capture not found: {path}")
    return path


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if os.environ.get("BINPICK_NO_SKIPS") == "1" and report.skipped and not hasattr(report, "wasxfail"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        report.outcome = "failed"
        report.longrepr = f"skipped under BINPICK_NO_SKIPS=1 (CI must run every test): {reason}"
