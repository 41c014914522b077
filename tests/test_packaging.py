"""Every non-Python file under src/mcadas that git tracks is declared as package data, so a
non-editable install (what CI and users get) carries it: the PRISM grammar was once missing."""

from __future__ import annotations

import fnmatch
import pathlib
import subprocess
import sys

import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    tomllib = pytest.importorskip("tomli")

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_tracked_data_files_are_package_data():
    try:
        out = subprocess.run(["git", "ls-files", "src/mcadas"], cwd=ROOT, check=True,
                             capture_output=True, text=True).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout: no list of tracked files to compare with")
    patterns = tomllib.loads((ROOT / "pyproject.toml").read_text())[
        "tool"]["setuptools"]["package-data"]["mcadas"]
    data = [p[len("src/mcadas/"):] for p in out if not p.endswith(".py")]
    assert data, "expected some data files (grammars, the die model)"
    missing = [f for f in data if not any(fnmatch.fnmatch(f, pat) for pat in patterns)]
    assert not missing, f"not declared as package data in pyproject.toml: {missing}"
