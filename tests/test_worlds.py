"""Procedural worlds: the seeded random cluttered map of Fig. 7 and the small test worlds."""

from __future__ import annotations

import numpy as np
import pytest

from graphbounce.core.esdf import build_esdf
from graphbounce.core.worlds import box_room, corridor, random_cluttered


def test_random_cluttered_is_the_papers_map_and_seeded() -> None:
    a = random_cluttered(0)
    assert a.grid.shape == (550, 550) and a.resolution == 0.04
    assert a.bounds() == pytest.approx((-11.0, -11.0, 11.0, 11.0))
    b = random_cluttered(0)
    assert np.array_equal(a.grid, b.grid)
    c = random_cluttered(1)
    assert not np.array_equal(a.grid, c.grid)
    assert np.array_equal(random_cluttered(np.random.default_rng(5)).grid, random_cluttered(np.random.default_rng(5)).grid)
    occ = a.obstacle_mask()
    assert occ[0].all() and occ[-1].all() and occ[:, 0].all() and occ[:, -1].all()  # enclosed
    frac = occ.mean()
    assert 0.08 < frac < 0.4, frac  # cluttered, not blocked
    esdf = build_esdf(a, robot_radius=0.2)
    d = esdf.value(np.array([[-5.0, 1.0], [4.0, -3.0]]))
    assert np.all(d > 0.6)  # start and goal of Sec. V-D kept free (1 m radius minus 0.2 m robot)
    # one connected free space (the rest was filled)
    from scipy import ndimage

    _, n = ndimage.label(~occ)
    assert n == 1


def test_corridor_geometry() -> None:
    m = corridor(10.0, 1.0, 0.05)
    esdf = build_esdf(m, robot_radius=0.2)
    d = esdf.value(np.array([[5.0, 0.0], [5.0, 0.29], [0.5, 0.0], [-0.1, 0.0], [5.0, 0.6]]))
    assert d[0] == pytest.approx(0.5 - 0.2, abs=0.03)
    assert d[1] == pytest.approx(0.5 - 0.29 - 0.2, abs=0.03)
    assert d[2] == pytest.approx(0.3, abs=0.03)  # the end wall at x = 0 limits it here
    assert d[3] < 0 and d[4] < 0


def test_box_room_with_box() -> None:
    m = box_room(6.0, 4.0, 0.05, box=(2.0, 1.0, 3.0, 2.0))
    esdf = build_esdf(m, robot_radius=0.2)
    d = esdf.value(np.array([[2.5, 1.5], [2.5, 3.0], [1.0, 1.5]]))
    assert d[0] < 0
    assert d[1] == pytest.approx(min(1.0, 1.0) - 0.2, abs=0.04)
    assert d[2] == pytest.approx(1.0 - 0.2, abs=0.04)
