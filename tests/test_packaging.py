"""The three packages import from this repository (not unrelated PyPI distributions) and the layers hold."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_packages_come_from_repo() -> None:
    import factors
    import graphbounce
    import planner

    for mod in (graphbounce, factors, planner):
        assert Path(mod.__file__).resolve().is_relative_to(REPO), mod.__file__


def test_import_layers() -> None:
    """import-linter contracts in pyproject.toml: the numpy core and planner import no gtsam/rerun/matplotlib/CLI."""
    lint = Path(sys.executable).with_name("lint-imports")
    out = subprocess.run([str(lint), str(REPO / "pyproject.toml")], cwd=REPO, capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


def test_cli_help_is_light() -> None:
    """``graphbounce --help`` must not import gtsam, rerun or matplotlib."""
    code = "import sys; from graphbounce.cli import build_parser; build_parser(); print(sorted(m for m in ('gtsam','rerun','matplotlib','scipy') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
