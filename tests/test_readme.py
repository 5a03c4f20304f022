"""The README's Python blocks run as written (each in a fresh namespace, in a temporary working directory)."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"^```python\n(.*?)^```", README.read_text(), flags=re.S | re.M)


def test_readme_has_python_blocks() -> None:
    assert len(BLOCKS) >= 2  # the Python API section and the navigation loop


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_python_block_runs(index: int, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(BLOCKS[index], f"README.md python block {index}", "exec"), {"__name__": f"readme_block_{index}"})
    assert out.getvalue().strip(), "every README block prints what it computed"


def _expected_prints(block: str) -> list[str]:
    """The outputs a block states in a trailing comment, ``print(...)  # 0.17 5.0 True`` (quotes stripped), in order."""
    out = []
    for line in block.splitlines():
        m = re.match(r"\s*print\(.*\)\s+#\s*(.+)$", line)
        if m:
            out.append(m.group(1).strip().strip('"'))
    return out


def test_readme_outputs_match_their_comments(tmp_path, monkeypatch) -> None:
    """Where the README writes what a print shows, the block prints exactly that."""
    checked = 0
    for index, block in enumerate(BLOCKS):
        expected = _expected_prints(block)
        if not expected or any(e.startswith(("graphbounce", "the ")) for e in expected):
            continue  # a comment that explains, not an output
        monkeypatch.chdir(tmp_path)
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            exec(compile(block, f"README.md python block {index}", "exec"), {"__name__": f"readme_block_{index}"})
        assert out.getvalue().splitlines() == expected, (index, out.getvalue())
        checked += 1
    assert checked >= 1


def test_expected_prints_parser() -> None:
    assert _expected_prints('x = 1\nprint(a, b)  # 0.17 5.0 True\nprint(c)\nprint(d)  # "  name: x  # y"\n') == ["0.17 5.0 True", "  name: x  # y"]


def test_readme_and_docs_links_stay_in_the_repo_and_resolve() -> None:
    """Every relative link of README.md and docs/*.md names a file of this repository (the paper link once
    pointed outside it); web links are not followed."""
    root = README.parent.resolve()
    pages = [README, *sorted((root / "docs").glob("*.md"))]
    checked, broken = 0, []
    for page in pages:
        for target in re.findall(r"\]\(([^)\s]+)\)", page.read_text()):
            if re.match(r"[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
                continue
            path = (page.parent / target.split("#")[0]).resolve()
            checked += 1
            if not (path.is_relative_to(root) and path.exists()):
                broken.append(f"{page.relative_to(root)}: {target}")
    assert checked > 20 and broken == []
