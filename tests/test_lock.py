"""The lock files: every dependency pyproject.toml names is locked, pinned exactly and hashed.

Static: nothing here re-resolves or reaches a package index (`./run lock` does that).
"""

from __future__ import annotations

import re
import tomllib
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
LOCKS = {"requirements-cpu.lock": ("cpu", "sim", "dev"), "requirements-cuda.lock": ("cuda", "sim", "dev")}
_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==(\S+)")


def read_lock(path: Path) -> dict[str, tuple[Version, int]]:
    """``{canonical name: (pinned version, number of hashes)}`` of a pip-compile lock file."""
    entries: dict[str, tuple[Version, int]] = {}
    name = None
    for line in path.read_text().splitlines():
        match = _PIN.match(line)
        if match:
            name = canonicalize_name(match[1])
            entries[name] = (Version(match[2]), 0)
        elif name and line.strip().startswith("--hash=sha256:"):
            version, hashes = entries[name]
            entries[name] = (version, hashes + 1)
        elif line and not line.startswith((" ", "#")):
            name = None
    return entries


def requirements_for(extras: tuple[str, ...]) -> list[Requirement]:
    """The project's own requirements plus those of ``extras``, as pyproject.toml states them."""
    project = PYPROJECT["project"]
    names = list(project["dependencies"])
    for extra in extras:
        names += project["optional-dependencies"][extra]
    return [Requirement(text) for text in names]


@pytest.mark.parametrize("lock_name", sorted(LOCKS))
def test_every_dependency_of_pyproject_is_locked_at_a_version_it_allows(lock_name):
    lock = read_lock(ROOT / lock_name)
    problems = []
    for requirement in requirements_for(LOCKS[lock_name]):
        name = canonicalize_name(requirement.name)
        if name not in lock:
            problems.append(f"{requirement} is not in {lock_name}: run ./run lock")
        elif not requirement.specifier.contains(lock[name][0], prereleases=True):
            problems.append(f"{requirement} does not allow the locked {name}=={lock[name][0]}: run ./run lock")
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("lock_name", sorted(LOCKS))
def test_every_locked_package_is_pinned_with_a_hash(lock_name):
    lock = read_lock(ROOT / lock_name)
    assert "torch" in lock and "numpy" in lock
    assert [name for name, (_, hashes) in lock.items() if hashes == 0] == []


def test_the_cpu_lock_takes_the_cpu_torch_and_the_cuda_lock_is_marked_untested():
    assert read_lock(ROOT / "requirements-cpu.lock")["torch"][0].local == "cpu"
    assert read_lock(ROOT / "requirements-cuda.lock")["torch"][0].local is None
    assert "open3d-cpu" in read_lock(ROOT / "requirements-cpu.lock")
    assert "open3d" in read_lock(ROOT / "requirements-cuda.lock")
    assert (ROOT / "requirements-cuda.lock").read_text().startswith("# UNTESTED")


def test_run_installs_from_the_lock_with_hashes_and_its_stamp_covers_the_locks():
    run = (ROOT / "run").read_text()
    assert '--require-hashes --no-deps -r "$lock"' in run
    assert "requirements-*.lock" in run.split("want=", 1)[1].splitlines()[0]


def test_the_environment_under_test_is_the_cpu_lock():
    """The packages installed here are exactly the tested lock's versions (no drift since set-up)."""
    lock = read_lock(ROOT / "requirements-cpu.lock")
    installed = {canonicalize_name(d.metadata["Name"]): Version(d.version) for d in metadata.distributions()}
    if "open3d" in installed and "open3d-cpu" not in installed:
        pytest.skip("a GPU environment from requirements-cuda.lock")
    drift = {
        name: (str(installed.get(name)), str(version))
        for name, (version, _) in lock.items()
        if installed.get(name) != version
    }
    assert drift == {}, f"installed vs locked: {drift}"
