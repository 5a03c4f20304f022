"""Maps: nav2 map_io semantics, world<->cell transforms on the five shared maps, free-component
filtering, and every bad input raising GraphBounceError naming the file and field."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy import ndimage

from graphbounce.core.esdf import build_esdf
from graphbounce.core.maps import FREE, OCCUPIED, UNKNOWN, OccupancyMap, from_array, load_map, save_map
from graphbounce.errors import GraphBounceError, MapError

MAP_NAMES = ("tb3_sandbox", "depot", "warehouse", "willow", "stata_basement")
VALID = {"resolution": 0.05, "origin": [1.0, -2.0, 0.0], "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196}


def write_map(tmp: Path, pixels: np.ndarray, name: str = "m", fmt: str = "PNG", image: object = None, **fields: object) -> Path:
    """Write ``pixels`` (H, W[, C]) uint8 as an image plus a YAML with the VALID fields overridden by ``fields``."""
    import yaml

    ext = {"PNG": ".png", "PPM": ".pgm"}[fmt]
    Image.fromarray(np.asarray(pixels, dtype=np.uint8)).save(tmp / f"{name}{ext}", format=fmt)
    doc: dict[str, object] = {"image": image if image is not None else f"{name}{ext}", **VALID}
    if image is _DROP:
        del doc["image"]
    for k, v in fields.items():
        if v is _DROP:
            doc.pop(k, None)
        else:
            doc[k] = v
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


_DROP = object()


# --- the five shared maps --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def loaded(shared_maps: dict[str, Path]) -> dict[str, OccupancyMap]:
    return {name: load_map(shared_maps[name]) for name in MAP_NAMES}


@pytest.mark.parametrize("name", MAP_NAMES)
def test_world_cell_round_trip_on_shared_maps(loaded: dict[str, OccupancyMap], name: str) -> None:
    m = loaded[name]
    rng = np.random.default_rng(3)
    cells = np.stack([rng.integers(0, m.height, 500), rng.integers(0, m.width, 500)], -1)
    centres = m.cell_to_world(cells)
    np.testing.assert_array_equal(m.world_to_cell(centres), cells)
    uv = rng.uniform(-5, 5 + max(m.width, m.height), (500, 2))
    np.testing.assert_allclose(m.world_to_grid(m.grid_to_world(uv)), uv, atol=1e-9)
    # a cell centre lies half a cell (rotated) from its lower-left corner, which is the origin for (0, 0)
    c, s = math.cos(m.origin[2]), math.sin(m.origin[2])
    half = 0.5 * m.resolution
    np.testing.assert_allclose(m.cell_to_world(np.array([0, 0])), [m.origin[0] + half * (c - s), m.origin[1] + half * (s + c)], atol=1e-12)
    # neighbouring cells are one resolution apart in the map frame, along the rotated axes
    np.testing.assert_allclose(m.cell_to_world(np.array([0, 1])) - m.cell_to_world(np.array([0, 0])), [m.resolution * c, m.resolution * s], atol=1e-12)
    np.testing.assert_allclose(m.cell_to_world(np.array([1, 0])) - m.cell_to_world(np.array([0, 0])), [-m.resolution * s, m.resolution * c], atol=1e-12)
    xmin, ymin, xmax, ymax = m.bounds()
    allc = m.cell_to_world(np.array([[0, 0], [m.height - 1, m.width - 1], [0, m.width - 1], [m.height - 1, 0]]))
    assert np.all(allc[:, 0] > xmin) and np.all(allc[:, 0] < xmax) and np.all(allc[:, 1] > ymin) and np.all(allc[:, 1] < ymax)
    assert m.in_bounds(cells).all() and not m.in_bounds(np.array([[-1, 0], [0, m.width], [m.height, 0]])).any()


def test_shared_map_sizes_and_fields(loaded: dict[str, OccupancyMap]) -> None:
    expect = {
        "tb3_sandbox": ((384, 384), 0.05, (-10.0, -10.0, 0.0)),
        "depot": ((307, 604), 0.05, (0.0, 0.0, 0.0)),
        "warehouse": ((1674, 1006), 0.03, (-15.1, -25.0, 0.0)),
        "willow": ((608, 566), 0.1, (0.0, 0.0, 0.0)),
        "stata_basement": ((1300, 1730), 0.0504, (25.9, 48.5, 3.14)),
    }
    for name, (shape, res, origin) in expect.items():
        m = loaded[name]
        assert m.grid.shape == shape and m.resolution == res and m.origin == origin, name
        assert set(np.unique(m.grid)) <= {UNKNOWN, FREE, OCCUPIED}
        assert 0.01 < np.mean(m.grid == FREE) < 0.99


def test_stata_yaw_puts_cells_where_nav2_does(loaded: dict[str, OccupancyMap], shared_maps: dict[str, Path]) -> None:
    """nav2: data[width * (height - y - 1) + x] is image pixel (y, x); cell (row, col) covers the
    square [col, col+1) x [row, row+1) res of the grid frame, which is origin (x, y) rotated by yaw."""
    m = loaded["stata_basement"]
    img = np.asarray(Image.open(shared_maps["stata_basement"].parent / "stata_basement.png"), dtype=float)
    h, w = m.height, m.width
    # image pixel (y=265, x=422) is white (free) in the PNG; it is grid cell (h - 1 - 265, 422)
    assert img[265, 422].mean() > 250
    row, col = h - 1 - 265, 422
    assert m.grid[row, col] == FREE
    yaw = 3.14
    px = 25.9 + math.cos(yaw) * (col + 0.5) * 0.0504 - math.sin(yaw) * (row + 0.5) * 0.0504
    py = 48.5 + math.sin(yaw) * (col + 0.5) * 0.0504 + math.cos(yaw) * (row + 0.5) * 0.0504
    np.testing.assert_allclose(m.cell_to_world(np.array([row, col])), [px, py], atol=1e-12)
    # yaw ~ pi: the map is turned around, image right is map -x, image top is map -y
    assert m.cell_to_world(np.array([row, col + 10]))[0] < px - 0.5
    assert m.cell_to_world(np.array([row + 10, col]))[1] < py - 0.5
    np.testing.assert_array_equal(m.world_to_cell(np.array([px, py])), [row, col])
    # every image pixel's classification matches (RGB mean, trinary, strict thresholds)
    occ = 1.0 - img.mean(axis=-1) / 255.0
    expect = np.full(occ.shape, UNKNOWN)
    expect[occ > 0.65] = OCCUPIED
    expect[occ < 0.196] = FREE
    np.testing.assert_array_equal(m.grid, expect[::-1])
    # the bounds come from the rotated corners: origin is the max corner in x and y for yaw ~ pi
    xmin, ymin, xmax, ymax = m.bounds()
    assert xmax == pytest.approx(25.9, abs=0.15) and ymax == pytest.approx(48.5, abs=0.15)
    assert xmax - xmin == pytest.approx(w * 0.0504, abs=0.3) and ymax - ymin == pytest.approx(h * 0.0504, abs=0.3)


def test_depot_keep_free_component(loaded: dict[str, OccupancyMap]) -> None:
    m = loaded["depot"]
    free = m.grid == FREE
    labels, n = ndimage.label(free)
    assert n > 10  # the box interiors load as free, disconnected from the hall
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    big = int(np.argmax(sizes))
    cells = np.argwhere(labels == big)
    seed = m.cell_to_world(cells[len(cells) // 2])
    box = np.argwhere(labels == int(np.argsort(sizes)[-2]))  # the largest box interior
    box_pt = m.cell_to_world(box[len(box) // 2])
    kept = m.keep_free_component(seed)
    assert ndimage.label(kept.grid == FREE)[1] == 1
    assert np.sum(kept.grid == FREE) == sizes[big]
    assert kept.grid[tuple(box[0])] == OCCUPIED
    np.testing.assert_array_equal(kept.grid[~free], m.grid[~free])  # nothing else changes
    e_before = build_esdf(m, 0.2)
    e_after = build_esdf(kept, 0.2)
    assert e_before.value(box_pt) > 0.0 > e_after.value(box_pt)
    with pytest.raises(MapError, match="not in a free cell"):
        m.keep_free_component(np.array([-5.0, -5.0]))


# --- nav2 map_io semantics ---------------------------------------------------------------------------
def test_trinary_strict_thresholds_and_row0_top(tmp_path: Path) -> None:
    # occ = 1 - v/255: v=51 -> occ 0.8 exactly (not > 0.8: unknown), v=50 -> occupied,
    # v=204 -> 0.19999999999999996 (< 0.2: free), v=203 -> 0.2039 (unknown), v=255 free, v=0 occupied
    px = np.array([[51, 50, 204], [203, 255, 0]], dtype=np.uint8)
    m = load_map(write_map(tmp_path, px, occupied_thresh=0.8, free_thresh=0.2))
    top = [UNKNOWN, OCCUPIED, FREE]
    bottom = [UNKNOWN, FREE, OCCUPIED]
    np.testing.assert_array_equal(m.grid, [bottom, top])  # image row 0 (top) is grid row H-1
    assert m.resolution == 0.05 and m.origin == (1.0, -2.0, 0.0)


def test_negate_and_pgm(tmp_path: Path) -> None:
    px = np.array([[0, 255, 128]], dtype=np.uint8)
    m = load_map(write_map(tmp_path, px, fmt="PPM", negate=1))
    np.testing.assert_array_equal(m.grid, [[FREE, OCCUPIED, UNKNOWN]])
    m0 = load_map(write_map(tmp_path, px, name="n0", fmt="PPM", negate=False))
    np.testing.assert_array_equal(m0.grid, [[OCCUPIED, FREE, UNKNOWN]])


def test_rgb_mean_and_alpha_in_trinary(tmp_path: Path) -> None:
    rgb = np.zeros((1, 3, 3), np.uint8)
    rgb[0, 0] = (255, 255, 0)  # mean 170 -> occ 0.333: unknown
    rgb[0, 1] = (255, 255, 240)  # mean 250 -> occ 0.02: free
    rgb[0, 2] = (30, 0, 0)  # mean 10 -> occ 0.96: occupied
    np.testing.assert_array_equal(load_map(write_map(tmp_path, rgb)).grid, [[UNKNOWN, FREE, OCCUPIED]])
    rgba = np.zeros((1, 2, 4), np.uint8)
    rgba[0, 0] = (255, 255, 255, 0)  # transparent white: mean of (255,255,255,0)=191 -> occ .25: unknown
    rgba[0, 1] = (255, 255, 255, 255)
    m = load_map(write_map(tmp_path, rgba, name="a"))
    np.testing.assert_array_equal(m.grid, [[UNKNOWN, FREE]])
    # grey + alpha: nav2 reads R = G = B = grey, so shade = (3 grey + alpha) / 4
    la = np.zeros((1, 2, 2), np.uint8)
    la[0, 0] = (255, 0)  # (765 + 0) / 4 = 191 -> occ 0.25: unknown ((255 + 0) / 2 would be occ 0.5)
    la[0, 1] = (255, 60)  # (765 + 60) / 4 = 206 -> occ 0.19: free (< 0.196)
    m = load_map(write_map(tmp_path, la, name="la"))  # (H, W, 2) uint8 saves as an LA png
    np.testing.assert_array_equal(m.grid, [[UNKNOWN, FREE]])


def test_scale_and_raw_modes(tmp_path: Path) -> None:
    # scale: occ in [free, occ] maps to rint((occ - free)/(occ_th - free) * 100)
    px = np.array([[255, 0, 140, 102]], dtype=np.uint8)  # occ 0, 1, 0.451, 0.6
    m = load_map(write_map(tmp_path, px, mode="scale", occupied_thresh=0.9, free_thresh=0.1))
    np.testing.assert_array_equal(m.grid, [[FREE, OCCUPIED, 44, 62]])  # 43.87, 62.5 -> 62 (rint: half to even)
    rgba = np.full((1, 2, 4), 255, np.uint8)
    rgba[0, 0, 3] = 254  # scale mode: any transparency is unknown
    np.testing.assert_array_equal(load_map(write_map(tmp_path, rgba, name="s2", mode="scale")).grid, [[UNKNOWN, FREE]])
    # raw: the pixel value itself when in [0, 100], else unknown (negate ignored)
    raw = np.array([[0, 37, 100, 101, 255]], dtype=np.uint8)
    np.testing.assert_array_equal(load_map(write_map(tmp_path, raw, name="r", mode="raw", negate=1)).grid, [[0, 37, 100, UNKNOWN, UNKNOWN]])
    occ = build_esdf(load_map(write_map(tmp_path, np.array([[255, 255, 255, 255, 0]] * 3, np.uint8), name="o")), 0.0)
    assert occ.values[1, 4] < 0 < occ.values[1, 1]


def test_absolute_image_path_and_save_round_trip(tmp_path: Path) -> None:
    sub = tmp_path / "sub"
    sub.mkdir()
    px = np.array([[0, 255], [205, 255]], np.uint8)
    path = write_map(sub, px, image=str(sub / "m.png"))
    moved = tmp_path / "elsewhere.yaml"
    moved.write_text(path.read_text())
    m = load_map(moved)
    np.testing.assert_array_equal(m.grid, [[UNKNOWN, FREE], [OCCUPIED, FREE]])
    out = save_map(m, tmp_path / "saved" / "copy.yaml")
    back = load_map(out)
    np.testing.assert_array_equal(back.grid, m.grid)
    assert back.resolution == m.resolution and back.origin == m.origin


def test_from_array() -> None:
    occ = np.zeros((3, 4), bool)
    occ[0, 0] = True
    unk = np.zeros((3, 4), bool)
    unk[2, 3] = True
    m = from_array(occ, 0.1, origin=(1, 2, 0.5), unknown=unk)
    assert m.grid[0, 0] == OCCUPIED and m.grid[2, 3] == UNKNOWN and m.grid[1, 1] == FREE
    assert m.origin == (1.0, 2.0, 0.5)
    top = from_array(occ, 0.1, row0_top=True)
    assert top.grid[2, 0] == OCCUPIED
    assert m.obstacle_mask().sum() == 2 and m.obstacle_mask(unknown_is_obstacle=False).sum() == 1


# --- bad input -------------------------------------------------------------------------------------------
OK_PX = np.array([[255, 0], [255, 255]], np.uint8)


@pytest.mark.parametrize("field_name", ["image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh"])
def test_missing_required_field(tmp_path: Path, field_name: str) -> None:
    path = write_map(tmp_path, OK_PX, **{field_name: _DROP})
    with pytest.raises(GraphBounceError) as exc:
        load_map(path)
    assert str(path) in str(exc.value) and f"'{field_name}'" in str(exc.value)


@pytest.mark.parametrize(
    ("field_name", "value"),
    [
        ("resolution", "fine"),
        ("resolution", True),
        ("origin", "0 0 0"),
        ("origin", [0.0, "a", 0.0]),
        ("negate", "no"),
        ("occupied_thresh", [0.6]),
        ("free_thresh", None),
        ("image", 3),
        ("mode", 1),
    ],
)
def test_wrong_field_type(tmp_path: Path, field_name: str, value: object) -> None:
    path = write_map(tmp_path, OK_PX, **{field_name: value})
    with pytest.raises(GraphBounceError) as exc:
        load_map(path)
    assert str(path) in str(exc.value) and f"'{field_name}'" in str(exc.value)


@pytest.mark.parametrize(
    ("field_name", "value"),
    [("origin", [0.0, 0.0]), ("origin", [0.0, 0.0, 0.0, 1.0]), ("mode", "fancy"), ("resolution", -0.05), ("resolution", 0), ("image", "")],
)
def test_bad_field_value(tmp_path: Path, field_name: str, value: object) -> None:
    path = write_map(tmp_path, OK_PX, **{field_name: value})
    with pytest.raises(GraphBounceError) as exc:
        load_map(path)
    assert str(path) in str(exc.value) and f"'{field_name}'" in str(exc.value)


def test_bad_thresholds(tmp_path: Path) -> None:
    path = write_map(tmp_path, OK_PX, free_thresh=0.7, occupied_thresh=0.6)
    with pytest.raises(GraphBounceError, match="free_thresh"):
        load_map(path)


def test_missing_unreadable_truncated_image(tmp_path: Path) -> None:
    path = write_map(tmp_path, OK_PX, image="nope.pgm")
    with pytest.raises(GraphBounceError) as exc:
        load_map(path)
    assert str(path) in str(exc.value) and "nope.pgm" in str(exc.value) and "'image'" in str(exc.value)
    (tmp_path / "junk.pgm").write_bytes(b"this is not an image at all")
    path = write_map(tmp_path, OK_PX, name="j", image="junk.pgm")
    with pytest.raises(GraphBounceError) as exc:
        load_map(path)
    assert "junk.pgm" in str(exc.value) and str(path) in str(exc.value)
    full = tmp_path / "full.pgm"
    Image.fromarray(np.full((40, 50), 255, np.uint8)).save(full, format="PPM")
    (tmp_path / "cut.pgm").write_bytes(full.read_bytes()[:-700])
    path = write_map(tmp_path, OK_PX, name="c", image="cut.pgm")
    with pytest.raises(GraphBounceError) as exc:
        load_map(path)
    assert "cut.pgm" in str(exc.value)


def test_missing_or_invalid_yaml(tmp_path: Path) -> None:
    with pytest.raises(GraphBounceError, match="absent.yaml"):
        load_map(tmp_path / "absent.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("image: [unclosed\n")
    with pytest.raises(GraphBounceError, match="bad.yaml"):
        load_map(bad)
    lst = tmp_path / "list.yaml"
    lst.write_text("- 1\n- 2\n")
    with pytest.raises(GraphBounceError, match="list.yaml"):
        load_map(lst)


def test_no_free_cell_and_bad_radius(tmp_path: Path) -> None:
    path = write_map(tmp_path, np.zeros((4, 4), np.uint8))
    m = load_map(path)
    with pytest.raises(GraphBounceError) as exc:
        build_esdf(m, 0.2)
    assert str(path) in str(exc.value) and "free" in str(exc.value)
    ok = load_map(write_map(tmp_path, np.full((8, 8), 255, np.uint8), name="ok"))
    for r in (-0.1, float("nan"), float("inf")):
        with pytest.raises(GraphBounceError, match="radius"):
            build_esdf(ok, r)
    with pytest.raises(GraphBounceError, match="no free space"):
        build_esdf(ok, 5.0)  # 8 cells of 0.05 m cannot hold a 5 m robot
    with pytest.raises(GraphBounceError, match="resolution"):
        OccupancyMap(grid=np.zeros((2, 2), np.int8), resolution=-1.0)
    with pytest.raises(GraphBounceError, match="grid"):
        OccupancyMap(grid=np.zeros((0, 2), np.int8), resolution=1.0)


def test_sixteen_bit_images(tmp_path: Path) -> None:
    """16-bit PGM/PNG shades are relative to 65535 (the PGM maxval), even when the image is dark."""
    import yaml

    px = np.array([[0, 200, 65535, 30000]], np.uint16)  # occ 1, ~1, 0, 0.54
    for ext, fmt in ((".png", "PNG"), (".pgm", "PPM")):
        Image.fromarray(px).save(tmp_path / f"s{ext}", format=fmt)
        (tmp_path / f"s{ext}.yaml").write_text(yaml.safe_dump({**VALID, "image": f"s{ext}"}))
        np.testing.assert_array_equal(load_map(tmp_path / f"s{ext}.yaml").grid, [[OCCUPIED, OCCUPIED, FREE, UNKNOWN]], err_msg=ext)
