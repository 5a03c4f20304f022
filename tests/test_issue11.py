"""The code-hygiene bar of "one clear path through the code", checked on the sources themselves.

Read from the syntax trees of the three packages (``graphbounce``, ``factors``, ``planner``) and of
``tests/``: no probing of our own API (a literal-name ``getattr``/``hasattr`` only where the object is
a third party's), every broad ``except`` says why or re-raises, no module touching another's private
fields, no library module over 600 lines without its docstring saying why, no issue numbers in the
code and no measured figures in docstrings, one class per public class name and one module per
public function name, and tests that import what they use (no ``importorskip`` of our modules, no
module loaded by file path, no ``scripts/`` on ``sys.path``). The import layers are checked by
``tests/test_layers.py``.

Where a known leftover is owned by someone else, it is listed in ``LEFTOVERS`` with its owner: the
check fails on anything new, and passes when a leftover goes.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("graphbounce", "factors", "planner")
MAX_LINES = 600

# literal-name getattr/hasattr on objects that are not ours: (file, attribute) -> why
THIRD_PARTY_PROBES = {
    ("graphbounce/core/maps.py", "problem_mark"): "PyYAML: only MarkedYAMLError carries the line",
    ("graphbounce/core/maps.py", "problem"): "PyYAML: only MarkedYAMLError carries the problem text",
    ("graphbounce/params.py", "problem_mark"): "PyYAML, as above",
    ("graphbounce/params.py", "problem"): "PyYAML, as above",
    ("graphbounce/sim/robots.py", "problem_mark"): "PyYAML, as above",
    ("graphbounce/params.py", "__name__"): "a typing construct (Optional[...], Literal[...]) has no __name__",
    ("graphbounce/runner.py", "name"): "run_batch takes any picklable job; a name is optional",
    ("graphbounce/live/player.py", "__msgtype__"): "a generic walk of rosbags' message classes (nested messages)",
}

# known leftovers owned by others this session: what, and who owns it
LEFTOVERS = {
    "probe": {},
    "class": {},
    "private": {},
    "test_by_path": {},
}


def _sources(*roots: str) -> list[tuple[str, str, ast.Module]]:
    out = []
    for root in roots:
        for f in sorted((ROOT / root).rglob("*.py")):
            text = f.read_text()
            out.append((f.relative_to(ROOT).as_posix(), text, ast.parse(text)))
    return out


LIBRARY = _sources(*PACKAGES)
TESTS = _sources("tests")


def _literal_probes(tree: ast.Module) -> list[tuple[int, str, str]]:
    """(line, function, attribute) of every getattr/hasattr call whose attribute name is a string literal."""
    return [(n.lineno, n.func.id, n.args[1].value) for n in ast.walk(tree)
            if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id in ("getattr", "hasattr")
            and len(n.args) >= 2 and isinstance(n.args[1], ast.Constant) and isinstance(n.args[1].value, str)]


def test_no_probing_of_our_own_api() -> None:
    """A literal-name getattr/hasattr on our own objects hides a missing attribute behind a default; ours are
    accessed plainly. Name loops over a dataclass's own fields (``getattr(self, name)``) are not probes."""
    found = {(f, attr): (f, line, fn) for f, _, tree in LIBRARY for line, fn, attr in _literal_probes(tree)}
    unexplained = {k: v for k, v in found.items() if k not in THIRD_PARTY_PROBES and k not in LEFTOVERS["probe"]}
    assert unexplained == {}


def test_the_probe_check_catches_a_probe() -> None:
    tree = ast.parse("def f(sm):\n    if hasattr(sm, 'batch_active'):\n        return getattr(sm, '_isam', None)\n")
    assert _literal_probes(tree) == [(2, "hasattr", "batch_active"), (3, "getattr", "_isam")]


def _broad_handlers_without_reason(text: str, tree: ast.Module) -> list[int]:
    lines = text.splitlines()
    bad = []
    for n in ast.walk(tree):
        if not isinstance(n, ast.ExceptHandler):
            continue
        types = [] if n.type is None else list(n.type.elts) if isinstance(n.type, ast.Tuple) else [n.type]
        broad = n.type is None or any(isinstance(t, ast.Name) and t.id in ("Exception", "BaseException") for t in types)
        reraises = any(isinstance(b, ast.Raise) and b.exc is None for b in ast.walk(n))
        if broad and not reraises and "#" not in lines[n.lineno - 1]:
            bad.append(n.lineno)
    return bad


def test_every_broad_except_says_why_or_reraises() -> None:
    """``except Exception`` around our own code turns a bug into silence (a detector bug once became zero contacts):
    each broad handler re-raises or carries a comment on its line naming what it catches and why."""
    bad = {f: lines for f, text, tree in LIBRARY if (lines := _broad_handlers_without_reason(text, tree))}
    assert bad == {}
    text = "try:\n    f()\nexcept Exception:\n    pass\n"
    assert _broad_handlers_without_reason(text, ast.parse(text)) == [3]


# argparse has no public way to list a parser's subcommands
STDLIB_PRIVATE = {("graphbounce/cli.py", "_SubParsersAction"), ("graphbounce/cli.py", "_actions")}


def _foreign_private_fields(tree: ast.Module) -> set[str]:
    """``obj._field`` read or written in this module, on an object other than ``self``/``cls``, where no ``self._field``
    of this module defines it: another module's private state (the smoother once read ``sm._isam`` across modules)."""
    own = {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name) and n.value.id in ("self", "cls")}
    return {n.attr for n in ast.walk(tree)
            if isinstance(n, ast.Attribute) and n.attr.startswith("_") and not n.attr.startswith("__")
            and isinstance(n.value, ast.Name) and n.value.id not in ("self", "cls") and n.attr not in own}


def test_no_module_touches_another_modules_private_fields() -> None:
    found = {(f, a) for f, _, tree in LIBRARY for a in _foreign_private_fields(tree)}
    assert found - STDLIB_PRIVATE - set(LEFTOVERS["private"]) == set()
    assert _foreign_private_fields(ast.parse("def f(sm):\n    return sm._isam, sm._n_free\n")) == {"_isam", "_n_free"}
    assert _foreign_private_fields(ast.parse("class A:\n    def g(self, o):\n        self._x = 1\n        return o._x\n")) == set()


def test_no_library_module_over_600_lines_without_a_reason() -> None:
    """A module over 600 lines states in its docstring why it is one module ("... lines because ...")."""
    long = {f: (len(text.splitlines()), " ".join((ast.get_docstring(tree) or "").split()))
            for f, text, tree in LIBRARY if len(text.splitlines()) > MAX_LINES}
    unexplained = {f: n for f, (n, doc) in long.items() if "lines because" not in doc}
    assert unexplained == {}


def test_no_issue_numbers_in_the_code() -> None:
    """History belongs in git and docs/, not in docstrings or comments."""
    hits = [f"{f}:{i}" for f, text, _ in LIBRARY for i, line in enumerate(text.splitlines(), 1)
            if re.search(r"\bissues? *#?\d", line, flags=re.I)]
    assert hits == []


# the common forms of a measured figure: "RMSE 0.034", "median ratio 0.22", "143x real time", "13 of 20 seeds"
FIGURE = re.compile(r"\b(rmse|median|ape|a?nees|ratio to|seeds?)\b[^.\n]{0,25}?\d+\.\d+|\d+(\.\d+)? ?x real time"
                    r"|\b\d+ of \d+ (seeds|runs|trials)\b|\d+(\.\d+)? ?% of (seeds|runs|trials)", flags=re.I)
FIGURE_LIKE_CONSTANTS = {("graphbounce/core/noise.py", "measure_odometry_noise")}  # "median absolute value (x 1.4826)": the MAD factor


def _docstring_figures(tree: ast.Module) -> list[tuple[str, str]]:
    nodes = [n for n in ast.walk(tree) if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))]
    return [(getattr(n, "name", "<module>"), m.group(0)) for n in nodes for m in FIGURE.finditer(ast.get_docstring(n) or "")]


def test_no_measured_figures_in_docstrings() -> None:
    """Measured figures go to the README and docs/, where they are re-measured; in a docstring they go stale."""
    hits = [(f, name, text) for f, _, tree in LIBRARY for name, text in _docstring_figures(tree) if (f, name) not in FIGURE_LIKE_CONSTANTS]
    assert hits == []
    caught = _docstring_figures(ast.parse('def f():\n    """Batch RMSE 0.034 m; 143x real time; 13 of 20 seeds."""\n'))
    assert [t for _, t in caught] == ["RMSE 0.034", "143x real time", "13 of 20 seeds"]


def test_one_class_per_public_class_name() -> None:
    """Two classes of one name (there were two ``SensorBatch``) make every import a question."""
    where: dict[str, list[str]] = {}
    for f, _, tree in LIBRARY:
        for n in tree.body:
            if isinstance(n, ast.ClassDef) and not n.name.startswith("_"):
                where.setdefault(n.name, []).append(f)
    twice = {name: files for name, files in where.items() if len(files) > 1 and name not in LEFTOVERS["class"]}
    assert twice == {}


# public functions of one name in several modules, each a different thing named by its module
SAME_NAME_FUNCTIONS = {
    "run": "each graphbounce.commands.<name>.run is that subcommand's entry point (the CLI dispatch calls it)",
    "summarize": "the simulate command's run summary, the smoother's and the navigation Monte Carlo's tables",
    "evaluate": "graphbounce.evaluation.evaluate (APE of a trajectory) and reproduce.detection.evaluate (detection scores)",
    "store": "live.messages.store (a decoded message) and planner.cache.store (a roadmap on disk)",
    "synthetic_run": "the two synthetic worlds of graphbounce.testing (room: the filters', bumps: the smoother's)",
    "resolve_contacts": "smoother.localize.resolve_contacts adapts the one resolver, graphbounce.contacts.resolve_contacts",
}


def test_one_module_per_public_function_name() -> None:
    """One helper per concept (there were three semi-major-sigma helpers and two ``unit_rows``): a public function
    name defined in two modules is either listed above with what each one is, or a second copy."""
    where: dict[str, list[str]] = {}
    for f, _, tree in LIBRARY:
        for n in tree.body:
            if isinstance(n, ast.FunctionDef) and not n.name.startswith("_"):
                where.setdefault(n.name, []).append(f)
    assert {name: files for name, files in where.items() if len(files) > 1 and name not in SAME_NAME_FUNCTIONS} == {}
    assert where["semi_major_sigma"] == where["unit_rows"] == ["graphbounce/core/geometry.py"]


def _loads_by_path(text: str, tree: ast.Module) -> bool:
    calls = {n.func.attr if isinstance(n.func, ast.Attribute) else getattr(n.func, "id", "")
             for n in ast.walk(tree) if isinstance(n, ast.Call)}
    return bool(calls & {"spec_from_file_location", "run_path", "importorskip"}) or bool(
        re.search(r"sys\.path\.(insert|append)\(", text))


def test_tests_import_what_they_use() -> None:
    """No ``importorskip`` (a broken import of ours would skip instead of fail), no module loaded by its file path,
    no ``scripts/`` on ``sys.path``: script helpers live in the package (``graphbounce.reproduce``)."""
    this = Path(__file__).relative_to(ROOT).as_posix()
    found = {f for f, text, tree in TESTS if f != this and _loads_by_path(text, tree)}
    assert found - set(LEFTOVERS["test_by_path"]) == set()


@pytest.mark.parametrize("snippet", [
    "import pytest\nmod = pytest.importorskip('graphbounce.smoother')\n",
    "import importlib.util\nspec = importlib.util.spec_from_file_location('x', 'tests/test_smoother.py')\n",
    "import sys\nsys.path.insert(0, 'scripts')\n",
])
def test_the_test_check_catches_each_form(snippet: str) -> None:
    assert _loads_by_path(snippet, ast.parse(snippet))
