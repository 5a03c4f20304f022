"""TUM trajectory files: evo-compatible layout, round trip, and errors naming the file and line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from graphbounce.core.geometry import wrap_angle
from graphbounce.errors import RunError
from graphbounce.io.tum import read_tum, write_tum


def _traj(n: int = 200) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(4)
    t = 1_700_000_000.0 + np.cumsum(rng.uniform(0.005, 0.02, n))
    pose = np.column_stack([rng.uniform(-20, 20, n), rng.uniform(-20, 20, n), rng.uniform(-np.pi, np.pi, n)])
    pose[:3, 2] = [np.pi - 1e-9, -np.pi + 1e-9, 0.0]
    return t, pose


def test_round_trip_and_layout(tmp_path: Path) -> None:
    t, pose = _traj()
    path = write_tum(tmp_path / "sub" / "gt.tum", t, pose)
    lines = path.read_text().splitlines()
    assert lines[0] == "# timestamp tx ty tz qx qy qz qw"
    first = lines[1].split()
    assert len(first) == 8 and float(first[3]) == 0.0 and float(first[4]) == 0.0  # planar: tz, qx = 0
    back = read_tum(path)
    assert np.max(np.abs(back.t - t)) < 1e-6  # 9 decimals on absolute seconds
    assert np.max(np.abs(back.pose[:, :2] - pose[:, :2])) < 1e-6  # 9 significant digits on +-20 m
    assert np.max(np.abs(wrap_angle(back.pose[:, 2] - pose[:, 2]))) < 1e-7
    assert not [p for p in path.parent.iterdir() if p.name.startswith(".")]  # atomic: no temporaries


def test_reads_comma_separated_and_comments(tmp_path: Path) -> None:
    p = tmp_path / "a.tum"
    p.write_text("# evo\n\n1.5,1,2,0,0,0,0.7071067811865476,0.7071067811865476\n2.5 3 4 0 0 0 0 1\n")
    tr = read_tum(p)
    assert tr.t.tolist() == [1.5, 2.5]
    assert tr.pose[:, :2].tolist() == [[1.0, 2.0], [3.0, 4.0]]
    assert tr.pose[:, 2] == pytest.approx([np.pi / 2, 0.0], abs=1e-12)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "no poses"),
        ("# only a comment\n", "no poses"),
        ("1 2 3 4 5 6 7\n", r":1: expected 8 numbers"),
        ("1 2 3 4 5 6 7 8\n2 2 3 x 5 6 7 8\n", r":2: not a number"),
        ("1 2 nan 0 0 0 0 1\n", "NaN/inf"),
    ],
)
def test_bad_files(tmp_path: Path, text: str, match: str) -> None:
    p = tmp_path / "bad.tum"
    p.write_text(text)
    with pytest.raises(RunError, match=match) as info:
        read_tum(p)
    assert str(p) in str(info.value)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(RunError, match="TUM file not found"):
        read_tum(tmp_path / "none.tum")
