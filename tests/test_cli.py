"""CLI basics: map-info's documented JSON, errors exit 1 with one message and no traceback."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from graphbounce.cli import main

REPO = Path(__file__).resolve().parents[1]
TB3 = REPO / "maps" / "tb3_sandbox" / "tb3_sandbox.yaml"


def test_map_info_json(capsys) -> None:
    assert main(["map-info", str(TB3), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("width_cells", "height_cells", "resolution", "origin", "bounds", "free_fraction", "obstacle_fraction", "esdf_min", "esdf_max"):
        assert key in out
    assert (out["width_cells"], out["height_cells"]) == (384, 384)
    assert out["resolution"] == pytest.approx(0.05)
    assert out["origin"] == pytest.approx([-10.0, -10.0, 0.0])
    assert out["bounds"] == pytest.approx([-10.0, -10.0, 9.2, 9.2])
    # 5.4 % of tb3_sandbox's cells are free; inflating by 0.2 m leaves fewer free robot positions
    assert 0.02 < out["free_fraction"] < 0.054
    assert out["obstacle_fraction"] == pytest.approx(0.946, abs=0.005)
    assert out["esdf_min"] < -1.0 < 0.0 < out["esdf_max"] < 2.0


def test_map_info_text(capsys) -> None:
    assert main(["map-info", str(TB3)]) == 0
    text = capsys.readouterr().out
    assert "384 x 384 cells" in text and "19.20 x 19.20 m" in text


@pytest.mark.parametrize("argv, needle", [
    (["map-info", "/nonexistent/map.yaml"], "map YAML not found"),
    (["map-info", str(TB3), "--robot-radius", "-1"], "robot radius"),
    (["evaluate", "/nonexistent/a.tum", "/nonexistent/b.tum"], "not found"),
])
def test_errors_exit_1_without_traceback(argv: list[str], needle: str) -> None:
    proc = subprocess.run([sys.executable, "-m", "graphbounce.cli", *argv], capture_output=True, text=True)
    assert proc.returncode == 1
    assert needle in proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stderr.count("\n") == 1
