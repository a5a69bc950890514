"""The data installed with the package: the default checkpoint and the default gripper, found
through the packages (importlib.resources), not through the checkout's path; nothing else."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from model.grippers import default_gripper_file
from models import default_checkpoint
from tests.conftest import ROOT

#: what a copy of the checkout for building leaves out (hidden folders such as .git and .venv, outputs)
NOT_SOURCES = (".*", "var", "shared", "build", "dist", "*.egg-info", "__pycache__")


def test_the_default_checkpoint_and_gripper_are_found_in_their_packages():
    folder = default_checkpoint()
    assert folder == ROOT / "models" / "default"
    assert {"model.safetensors", "model.json", "README.md"} <= {p.name for p in folder.iterdir()}
    assert default_gripper_file() == ROOT / "model" / "grippers" / "default.toml"
    assert default_gripper_file().is_file()


def test_the_package_data_names_only_the_default_model_and_gripper():
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert setuptools["package-data"] == {
        "models.default": ["model.safetensors", "model.json", "README.md"],
        "model.grippers": ["default.toml"],
    }
    assert not [p for p in setuptools["packages"]["find"]["include"] if p.startswith("models") and p.endswith("*")]


def _build_wheel(out: Path) -> Path:
    """A wheel built from a copy of the checkout (so the build leaves nothing in it)."""
    source = out / "source"
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(*NOT_SOURCES))
    command = [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(out), "."]
    subprocess.run(command, cwd=source, check=True, capture_output=True, timeout=300)
    (wheel,) = out.glob("binpick-*.whl")
    return wheel


#: run from an unpacked wheel: where the installed code finds the default model and gripper
PROBE = """
import json, cli.dataset, cli.sample, cli.serve, model, models
from model.gripper import Gripper
from model.grippers import default_gripper_file
from model.inference import DEFAULT_MODEL
print(json.dumps({
    "package": model.__file__, "models": models.__file__, "default_model": str(DEFAULT_MODEL),
    "model_json": (DEFAULT_MODEL / "model.json").is_file(), "gripper": Gripper.load(default_gripper_file()).name,
    "cli_grippers": [str(m.DEFAULT_GRIPPER) for m in (cli.dataset, cli.sample, cli.serve)],
}))
"""


@pytest.mark.slow
def test_the_wheel_holds_one_model_and_the_gripper_and_its_code_finds_them(tmp_path):
    wheel = _build_wheel(tmp_path)
    names = zipfile.ZipFile(wheel).namelist()
    assert [n for n in names if n.endswith(".safetensors")] == ["models/default/model.safetensors"]
    assert "models/default/model.json" in names and "model/grippers/default.toml" in names
    data = [n for n in names if not n.endswith(".py") and ".dist-info/" not in n]
    assert sorted(data) == sorted(
        ["models/default/model.safetensors", "models/default/model.json", "models/default/README.md",
         "model/grippers/default.toml"]
    )  # fmt: skip
    installed, elsewhere = tmp_path / "installed", tmp_path / "elsewhere"
    zipfile.ZipFile(wheel).extractall(installed)
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(installed), "PYTHONSAFEPATH": "1"}
    run = subprocess.run([sys.executable, "-c", PROBE], cwd=elsewhere, env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    found = json.loads(run.stdout)
    for path in [found["package"], found["models"], found["default_model"], *found["cli_grippers"]]:
        assert Path(path).is_relative_to(installed), path
    assert found["model_json"] and found["gripper"] == "parallel-jaw-60"
