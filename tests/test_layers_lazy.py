"""What import-linter sees: imports inside functions (lazy imports) are edges; ``importlib`` calls are not.

import-linter builds its graph with grimp, which reads every ``import`` / ``from ... import``
statement of a module's syntax tree, at module level or nested in a function, a method or an
``if TYPE_CHECKING:`` block. So a lazy upward import breaks the layers contract exactly as a
top-level one does (first test, on a throwaway package). It does not see
``importlib.import_module(...)``: ``tests/test_layers.py`` checks the literal ones against the layer
order, and the last test here pins the two computed ones (the CLI's subcommand dispatch and the
smoother package's lazy exports) to the modules they may reach.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("graphbounce", "factors", "planner")
LINT = Path(sys.executable).with_name("lint-imports")


def _lint(root: Path, files: dict[str, str]) -> subprocess.CompletedProcess:
    """Write package ``toy`` (``files``: module name -> source) and an ini with a two-layer contract under ``root``; run lint-imports."""
    pkg = root / "toy"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    for name, src in files.items():
        (pkg / f"{name}.py").write_text(src)
    ini = root / "layers.ini"
    ini.write_text("[importlinter]\nroot_package = toy\n\n[importlinter:contract:layers]\nname = toy layers\ntype = layers\nlayers =\n    toy.high\n    toy.low\n")
    env = dict(os.environ, PYTHONPATH=str(root))
    return subprocess.run([str(LINT), "--config", str(ini), "--no-cache"], cwd=root, capture_output=True, text=True, env=env)


def test_lint_imports_sees_an_upward_import_inside_a_function(tmp_path) -> None:
    out = _lint(tmp_path, {
        "high": "from toy import low\n",
        "low": "def helper():\n    from toy.high import something  # lazy, upward\n    return something\n",
    })
    assert out.returncode == 1, out.stdout
    assert "BROKEN" in out.stdout and "toy.low -> toy.high" in out.stdout


def test_lint_imports_sees_a_type_checking_import(tmp_path) -> None:
    out = _lint(tmp_path, {
        "high": "",
        "low": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from toy.high import Thing\n",
    })
    assert out.returncode == 1 and "toy.low -> toy.high" in out.stdout, out.stdout


def test_lint_imports_does_not_see_importlib(tmp_path) -> None:
    """The gap that tests/test_layers.py closes for literal names and the test below for computed ones."""
    out = _lint(tmp_path, {
        "high": "",
        "low": "import importlib\n\ndef helper():\n    return importlib.import_module('toy.high')\n",
    })
    assert out.returncode == 0 and "Contracts: 1 kept, 0 broken" in out.stdout, out.stdout


def _computed_imports() -> list[tuple[str, int]]:
    """(file, line) of every ``import_module`` / ``__import__`` call whose module name is not a string literal."""
    found = []
    for pkg in PACKAGES:
        for path in sorted((REPO / pkg).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if not isinstance(node, ast.Call):
                    continue
                fn = node.func
                name = fn.attr if isinstance(fn, ast.Attribute) else fn.id if isinstance(fn, ast.Name) else None
                if name in ("import_module", "__import__") and node.args and not (
                        isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
                    found.append((str(path.relative_to(REPO)), node.lineno))
    return found


def test_computed_imports_reach_only_their_own_package_or_below() -> None:
    files = sorted({f for f, _ in _computed_imports()})
    assert files == ["graphbounce/cli.py", "graphbounce/smoother/__init__.py"], (
        f"a new computed import (import-linter cannot see it): {_computed_imports()}; import plainly or pin its targets here")
    # cli.py: f"graphbounce.commands.{subcommand}", a module of the layer below the cli for every subcommand
    (call,) = [n for n in ast.walk(ast.parse((REPO / "graphbounce/cli.py").read_text()))
               if isinstance(n, ast.Call) and getattr(n.func, "attr", None) == "import_module"]
    arg = call.args[0]
    assert isinstance(arg, ast.JoinedStr) and arg.values[0].value == "graphbounce.commands."
    from graphbounce.cli import _subcommands, build_parser

    for name in _subcommands(build_parser()):
        assert (REPO / "graphbounce" / "commands" / f"{name.replace('-', '_')}.py").is_file(), name
    # smoother/__init__.py: its lazy exports name modules of the smoother package only
    import graphbounce.smoother as smoother

    targets = set(smoother._EXPORTS.values())
    assert targets and all(t.startswith("graphbounce.smoother.") for t in targets), targets
