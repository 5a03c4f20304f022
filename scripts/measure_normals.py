"""Measure ESDF accuracy against analytic shapes: normal direction error and value error.

Two shapes are rasterised at 0.05 m (a cell is occupied when its centre lies inside): a disc of
radius 1 m and a 3 m x 1.4 m rectangle rotated by 0.4 rad, both centred off the cell lattice. For a
robot of radius 0.2 m, points are spread uniformly by arc length over the whole inflated boundary
(including the rectangle's corner arcs), and the direction of

* ``grad``: the exact gradient of the bilinear distance (``ESDF.query``), and
* ``normal``: the interpolated normal field (``ESDF.normal``)

is compared with the true outward normal (degrees). The value error is ``|d - d_true|`` (m) at
those boundary points and over every map point within 1 m of the inflated shape.

Usage: ``python scripts/measure_normals.py [--sigma S] [--angles] [--offsets N]``; prints medians
and p95 (``--angles``: more rectangle angles; ``--offsets N``: the disc and the 0.4 rad rectangle
at N random sub-cell placements, median / worst of each figure, since corners land anywhere).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

import numpy as np

from graphbounce.core.esdf import ESDF, EsdfConfig, build_esdf
from graphbounce.core.maps import OccupancyMap, from_array

RES = 0.05
SIZE = 200  # cells per side (10 m)
CENTRE = (5.013, 4.981)  # off the lattice on purpose
RADIUS = 0.2


@dataclass(frozen=True)
class Shape:
    """A rasterised analytic shape with its true signed distance and sampled inflated boundary."""

    name: str
    occ_map: OccupancyMap
    boundary_points: np.ndarray  # (N, 2) on the inflated boundary, map frame
    boundary_normals: np.ndarray  # (N, 2) true outward unit normals
    sdf: object  # callable (..., 2) -> (...) true signed distance to the un-inflated shape (m)


def _cell_centres(n: int = SIZE, res: float = RES) -> np.ndarray:
    ii, jj = np.mgrid[0:n, 0:n]
    return np.stack([(jj + 0.5) * res, (ii + 0.5) * res], axis=-1)


def build_disc(radius: float = 1.0, centre: tuple[float, float] = CENTRE, robot_radius: float = RADIUS, n_points: int = 2000) -> Shape:
    """Disc of ``radius`` (m) rasterised at 0.05 m with its inflated-boundary samples."""
    c = np.asarray(centre)

    def sdf(p: np.ndarray) -> np.ndarray:
        return np.linalg.norm(np.asarray(p) - c, axis=-1) - radius

    occ = sdf(_cell_centres()) < 0
    a = np.linspace(0.0, 2 * np.pi, n_points, endpoint=False)
    nrm = np.stack([np.cos(a), np.sin(a)], -1)
    pts = c + (radius + robot_radius) * nrm
    return Shape("disc", from_array(occ, RES, source="disc"), pts, nrm, sdf)


def build_rectangle(
    half_size: tuple[float, float] = (1.5, 0.7),
    angle: float = 0.4,
    centre: tuple[float, float] = CENTRE,
    robot_radius: float = RADIUS,
    n_points: int = 4000,
) -> Shape:
    """Rectangle of half sizes ``half_size`` (m) rotated by ``angle`` (rad), with inflated-boundary samples."""
    hw, hh = half_size
    c = np.asarray(centre)
    ca, sa = math.cos(angle), math.sin(angle)
    rot = np.array([[ca, -sa], [sa, ca]])

    def sdf(p: np.ndarray) -> np.ndarray:
        q = (np.asarray(p) - c) @ rot  # local frame
        dx = np.abs(q[..., 0]) - hw
        dy = np.abs(q[..., 1]) - hh
        outside = np.hypot(np.maximum(dx, 0), np.maximum(dy, 0))
        return outside + np.minimum(np.maximum(dx, dy), 0.0)

    occ = sdf(_cell_centres()) < 0
    r = robot_radius
    corners = [(hw, hh), (-hw, hh), (-hw, -hh), (hw, -hh)]
    segs = [  # (length, kind, data) walking counter-clockwise from the right side's bottom
        (2 * hh, "line", ((hw + r, -hh), (0, 1), (1, 0))),
        (np.pi / 2 * r, "arc", (0, 0.0)),
        (2 * hw, "line", ((hw, hh + r), (-1, 0), (0, 1))),
        (np.pi / 2 * r, "arc", (1, np.pi / 2)),
        (2 * hh, "line", ((-hw - r, hh), (0, -1), (-1, 0))),
        (np.pi / 2 * r, "arc", (2, np.pi)),
        (2 * hw, "line", ((-hw, -hh - r), (1, 0), (0, -1))),
        (np.pi / 2 * r, "arc", (3, 1.5 * np.pi)),
    ]
    per = sum(s[0] for s in segs)
    pts, nrms = [], []
    for s in np.linspace(0.0, per, n_points, endpoint=False):
        for length, kind, data in segs:
            if s < length:
                break
            s -= length
        if kind == "line":
            start, tangent, normal = data
            pts.append((start[0] + s * tangent[0], start[1] + s * tangent[1]))
            nrms.append(normal)
        else:
            k, a0 = data
            a = a0 + s / r
            nrms.append((math.cos(a), math.sin(a)))
            pts.append((corners[k][0] + r * math.cos(a), corners[k][1] + r * math.sin(a)))
    pts_w = np.asarray(pts) @ rot.T + c
    nrm_w = np.asarray(nrms) @ rot.T
    return Shape(f"rectangle({angle:.2f} rad)", from_array(occ, RES, source="rectangle"), pts_w, nrm_w, sdf)


def angle_errors_deg(v: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Angle (deg) between vectors ``v`` (N, 2) and unit ``truth`` (N, 2)."""
    cosang = (v * truth).sum(-1) / np.maximum(np.linalg.norm(v, axis=-1), 1e-300)
    return np.degrees(np.arccos(np.clip(cosang, -1.0, 1.0)))


def measure(shape: Shape, esdf: ESDF) -> dict[str, float]:
    """Normal-direction errors (deg) and value errors (m) of ``esdf`` against the analytic ``shape``."""
    d, g = esdf.query(shape.boundary_points)
    n, _ = esdf.normal(shape.boundary_points)
    eg = angle_errors_deg(g, shape.boundary_normals)
    en = angle_errors_deg(n, shape.boundary_normals)
    # value error over a dense off-lattice sample of the region within 1 m of the inflated shape
    rng = np.random.default_rng(0)
    p = rng.uniform(0.3, SIZE * RES - 0.3, (40000, 2))
    true = shape.sdf(p) - esdf.robot_radius  # type: ignore[operator]
    keep = true < 1.0
    dv = esdf.value(p[keep])
    ev = np.abs(dv - true[keep])
    sign_ok = float(np.mean(np.sign(dv[np.abs(true[keep]) > 0.5 * RES]) == np.sign(true[keep][np.abs(true[keep]) > 0.5 * RES])))
    return {
        "grad_median_deg": float(np.median(eg)),
        "grad_p95_deg": float(np.percentile(eg, 95)),
        "normal_median_deg": float(np.median(en)),
        "normal_p95_deg": float(np.percentile(en, 95)),
        "zero_level_max_m": float(np.abs(d).max()),
        "value_median_m": float(np.median(ev)),
        "value_max_m": float(ev.max()),
        "sign_agreement": sign_ok,
    }


def build_shapes(angles: tuple[float, ...] = (0.4,)) -> list[Shape]:
    """The disc and one rotated rectangle per angle."""
    return [build_disc()] + [build_rectangle(angle=a) for a in angles]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sigma", type=float, default=None, help="smoothing_sigma (cells); default: EsdfConfig's")
    ap.add_argument("--angles", action="store_true", help="also rectangles at 0.1, 0.25, 0.6, 0.785 rad")
    ap.add_argument("--offsets", type=int, default=0, help="also N random sub-cell centre offsets (seeded): median and worst")
    args = ap.parse_args(argv)
    cfg = EsdfConfig(robot_radius=RADIUS) if args.sigma is None else EsdfConfig(robot_radius=RADIUS, smoothing_sigma=args.sigma)
    angles = (0.4, 0.1, 0.25, 0.6, 0.785) if args.angles else (0.4,)
    print(f"smoothing_sigma={cfg.smoothing_sigma} cells, resolution {RES} m, robot radius {RADIUS} m")
    print(f"{'shape':22s} {'grad med':>8s} {'grad p95':>8s} {'nrm med':>8s} {'nrm p95':>8s} {'|d| on bnd max':>14s} {'val med':>8s} {'val max':>8s} {'sign':>6s}")
    for shape in build_shapes(angles):
        r = measure(shape, build_esdf(shape.occ_map, config=cfg))
        print(
            f"{shape.name:22s} {r['grad_median_deg']:8.2f} {r['grad_p95_deg']:8.2f} {r['normal_median_deg']:8.2f} "
            f"{r['normal_p95_deg']:8.2f} {r['zero_level_max_m']:14.4f} {r['value_median_m']:8.4f} {r['value_max_m']:8.4f} {r['sign_agreement']:6.3f}"
        )
    if args.offsets:
        print(f"over {args.offsets} random sub-cell centre offsets (seed 7): median / worst of")
        print(f"{'':22s} grad med, grad p95, nrm med, nrm p95 (deg), |d| on bnd max, val max (m)")
        for name in ("disc", "rectangle"):
            rows = [measure(sh, build_esdf(sh.occ_map, config=cfg)) for sh in build_offset_shapes(name, args.offsets)]
            keys = ("grad_median_deg", "grad_p95_deg", "normal_median_deg", "normal_p95_deg", "zero_level_max_m", "value_max_m")
            print(f"{name + ' (0.40 rad)' * (name == 'rectangle'):22s} " + " ".join(
                f"{np.median([r[k] for r in rows]):.4g}/{max(r[k] for r in rows):.4g}" for k in keys))
    return 0


def build_offset_shapes(name: str, n: int, seed: int = 7) -> list[Shape]:
    """``n`` discs or 0.4 rad rectangles centred at random sub-cell offsets around (5, 5) m."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        c = (5.0 + float(rng.uniform(-RES / 2, RES / 2)), 5.0 + float(rng.uniform(-RES / 2, RES / 2)))
        out.append(build_disc(centre=c) if name == "disc" else build_rectangle(angle=0.4, centre=c))
    return out


if __name__ == "__main__":
    raise SystemExit(main())
