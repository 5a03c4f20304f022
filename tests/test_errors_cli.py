"""More of the CLI's error contract: cases found by trying each command as a new user would.

One stderr line, exit 1, no traceback, before any work is done: a bag whose metadata.yaml is not
YAML (the parser's message spans lines), ``--out`` under a file or in a directory that cannot be
written (``simulate``, ``demo``), and a tolerance that is not positive (``--max-dt``).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from graphbounce.cli import _one_line, main
from graphbounce.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]
ROOM = REPO / "graphbounce" / "data" / "maps" / "paper_room.yaml"


def run_main(capsys, *argv: str) -> tuple[int, str, str]:
    """``main(argv)`` in-process; argparse's exits are caught; returns (code, stdout, stderr)."""
    try:
        code = main(list(argv))
    except SystemExit as exc:
        code = int(exc.code)
    out = capsys.readouterr()
    return code, out.out, out.err


def the_error_line(err: str, command: str) -> str:
    """The one stderr line of a failed command (exactly one, no traceback)."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err and len(lines) == 1, err
    assert lines[0].startswith(f"graphbounce {command}: error: "), lines[0]
    return lines[0]


def test_bag_metadata_that_is_not_yaml(tmp_path, capsys) -> None:
    bag = tmp_path / "run"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: [5\n")
    (bag / "run.mcap").write_bytes(b"")
    code, out, err = run_main(capsys, "localize", str(bag), "--map", str(ROOM), "--method", "odom")
    assert code == 1 and out == ""
    line = the_error_line(err, "localize")
    assert "metadata.yaml" in line and "line 2" in line


def test_one_line_joins_a_multi_line_message() -> None:
    assert _one_line("while parsing\n  in <string>, line 2\n   ^\nexpected ','") == "while parsing in <string>, line 2 ^ expected ','"
    assert _one_line(str(ConfigError("a\tb\n\nc"))) == "a b c"


@pytest.mark.parametrize("command", ["simulate", "demo"])
def test_out_under_a_file(tmp_path, capsys, command: str) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, out, err = run_main(capsys, command, "--out", str(blocker / "run"))
    assert code == 1
    line = the_error_line(err, command)
    assert line.endswith(f"--out {blocker / 'run'}: {blocker} is a file, not a directory")
    assert not (tmp_path / "file" / "run").exists()


@pytest.mark.parametrize("command", ["simulate", "demo"])
def test_out_where_no_file_can_be_created(capsys, command: str) -> None:
    code, out, err = run_main(capsys, command, "--out", "/proc/graphbounce-out")
    assert code == 1
    assert "--out /proc/graphbounce-out: cannot create files in /proc" in the_error_line(err, command)


def test_demo_out_is_a_file(tmp_path, capsys) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, _, err = run_main(capsys, "demo", "--out", str(blocker))
    assert code == 1 and the_error_line(err, "demo").endswith(f"--out {blocker}: is a file; expected a directory")


@pytest.mark.parametrize("argv", [
    ["evaluate", "a.tum", "b.tum", "--max-dt", "-1"],
    ["localize", "r", "--map", str(ROOM), "--max-dt", "0"],
    ["evaluate", "a.tum", "b.tum", "--max-dt", "nan"],
])
def test_max_dt_must_be_positive(capsys, argv: list[str]) -> None:
    code, out, err = run_main(capsys, *argv)
    assert code == 1 and out == ""
    line = the_error_line(err, argv[0])
    assert "argument --max-dt: expected a positive number, got" in line and line.endswith(f"(see graphbounce {argv[0]} --help)")
