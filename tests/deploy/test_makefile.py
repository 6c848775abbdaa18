"""The Makefile's installs (issue 14, item 5): `make run` installs what running needs, not the
test tools, and shows pip's progress; `make test` after it still installs the dev extra; and
an install is redone when pyproject.toml changes. Real make, in dry-run mode (-n), on a copy of
the Makefile beside stand-ins of the files its stamps depend on."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DEPS = (
    "pyproject.toml",
    "setup.py",
    "tracer/native/kernel.c",
    "tracer/native/embree4.h",
    "tracer/native/scan.c",
    "tracer/native/trace.c",
    "tracer/native/camera.c",
    "tracer/native/shade.c",
    "tracer/native/kernel.h",
    "tracer/native/trace.h",
)  # the Makefile's install stamps depend on these

pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="no make")


@pytest.fixture
def tree(tmp_path):
    shutil.copy(ROOT / "Makefile", tmp_path / "Makefile")
    for dep in DEPS:
        (tmp_path / dep).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / dep).write_text("")
        os.utime(tmp_path / dep, (1_000_000, 1_000_000))  # older than any stamp made below
    (tmp_path / ".venv" / "bin").mkdir(parents=True)
    return tmp_path


def _installs(tree: Path, target: str) -> list[str]:
    """The pip install commands `make TARGET` would run now."""
    out = subprocess.run(["make", "-n", target], cwd=tree, capture_output=True, text=True,
                         check=True).stdout  # fmt: skip
    return [
        line for line in out.splitlines() if "pip install" in line and "upgrade pip" not in line
    ]


def _do_installs(tree: Path, target: str) -> None:
    """What the install recipes leave: their stamps (make -n printed the touch)."""
    out = subprocess.run(["make", "-n", target], cwd=tree, capture_output=True, text=True,
                         check=True).stdout  # fmt: skip
    for line in out.splitlines():
        if line.startswith("touch .venv/"):
            subprocess.run(line.split(), cwd=tree, check=True)


def test_run_installs_no_test_tools_and_shows_progress(tree):
    assert _installs(tree, "run") == [".venv/bin/python -m pip install -e ."]


def test_test_after_a_run_only_install_installs_the_dev_extra(tree):
    _do_installs(tree, "run")
    assert _installs(tree, "run") == []  # installed
    assert _installs(tree, "lint") == [".venv/bin/python -m pip install -e '.[dev]'"]
    _do_installs(tree, "lint")
    assert _installs(tree, "lint") == [] and _installs(tree, "run") == []  # dev covers run


def test_a_changed_pyproject_installs_again(tree):
    _do_installs(tree, "lint")
    later = (tree / ".venv" / ".installed-dev").stat().st_mtime + 10  # newer than the stamps
    os.utime(tree / "pyproject.toml", (later, later))
    assert _installs(tree, "run") == [".venv/bin/python -m pip install -e ."]
    assert _installs(tree, "lint") == [".venv/bin/python -m pip install -e '.[dev]'"]
