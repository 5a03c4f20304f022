"""Modes of a weighted pose-particle cloud: grid hashing in (x, y, yaw) and connected components.

Particles are hashed into cells of ``cell_xy`` metres and ``cell_yaw`` radians (the yaw axis wraps);
occupied cells that touch (26-neighbourhood) form one mode. Each mode gets its probability (the sum
of its particles' weights), its weighted mean (circular mean for yaw) and its weighted 3x3
covariance in ``map`` (x, y in m, yaw in rad, yaw deviations taken about the circular mean).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Mode:
    """One mode of the particle cloud.

    Attributes:
        pose: (3,) weighted mean (x, y m; yaw rad) in ``map``.
        cov: (3, 3) weighted covariance (m^2, m rad, rad^2).
        probability: summed weight of its particles (the weights sum to 1 over the cloud).
        particles: number of particles in it.
    """

    pose: np.ndarray
    cov: np.ndarray
    probability: float
    particles: int

    @property
    def sigma_xy(self) -> float:
        """1-sigma semi-major axis of the position covariance (m)."""
        return float(math.sqrt(max(float(np.linalg.eigvalsh(self.cov[:2, :2]).max()), 0.0)))

    @property
    def sigma_yaw(self) -> float:
        """1-sigma heading (rad)."""
        return float(math.sqrt(max(float(self.cov[2, 2]), 0.0)))

    def as_dict(self) -> dict:
        """JSON-ready ``{x, y, yaw, probability, cov, particles}`` (cov as a 3x3 nested list)."""
        return {"x": float(self.pose[0]), "y": float(self.pose[1]), "yaw": float(self.pose[2]),
                "probability": float(self.probability), "cov": np.asarray(self.cov, float).tolist(),
                "particles": int(self.particles)}


class _UnionFind:
    def __init__(self, n: int) -> None:
        self.parent = np.arange(n)

    def find_all(self) -> np.ndarray:
        p = self.parent
        while True:
            q = p[p]
            if np.array_equal(q, p):
                return p
            p = q

    def union_pairs(self, a: np.ndarray, b: np.ndarray) -> None:
        # repeated vectorised hooking of roots (min label wins) until every pair shares a root
        while a.size:
            ra = self.find_all()[a]
            rb = self.find_all()[b]
            diff = ra != rb
            if not np.any(diff):
                return
            ra, rb = ra[diff], rb[diff]
            lo, hi = np.minimum(ra, rb), np.maximum(ra, rb)
            np.minimum.at(self.parent, hi, lo)
            self.parent = self.find_all()
            a, b = a[diff], b[diff]


def extract_modes(xy: np.ndarray, yaw: np.ndarray, weights: np.ndarray, cell_xy: float = 0.5, cell_yaw: float = 0.5,
                  min_probability: float = 1e-4) -> list[Mode]:
    """Cluster weighted pose particles into modes (see the module docstring; arguments as
    :func:`cluster_modes`).

    Returns:
        Modes sorted by probability, heaviest first.
    """
    return cluster_modes(xy, yaw, weights, cell_xy, cell_yaw, min_probability)[0]


def cluster_modes(xy: np.ndarray, yaw: np.ndarray, weights: np.ndarray, cell_xy: float = 0.5, cell_yaw: float = 0.5,
                  min_probability: float = 1e-4) -> tuple[list[Mode], np.ndarray]:
    """Cluster weighted pose particles into modes and label each particle with its mode.

    Args:
        xy: (N, 2) positions in ``map`` (m).
        yaw: (N,) headings (rad).
        weights: (N,) non-negative weights (normalised here).
        cell_xy: hash cell size in x and y (m).
        cell_yaw: hash cell size in yaw (rad); the number of yaw cells is ``ceil(2 pi / cell_yaw)``.
        min_probability: modes lighter than this are dropped.

    Returns:
        (modes sorted by probability, heaviest first; (N,) int index of each particle's mode in that
        list, -1 for particles of modes lighter than ``min_probability``).
    """
    w = np.asarray(weights, dtype=float)
    total = w.sum()
    if w.size == 0 or not total > 0:
        return [], np.full(w.size, -1, dtype=np.int64)
    w = w / total
    ny = max(int(math.ceil(2 * math.pi / cell_yaw)), 1)
    ix = np.floor(xy[:, 0] / cell_xy).astype(np.int64)
    iy = np.floor(xy[:, 1] / cell_xy).astype(np.int64)
    ia = np.floor((np.mod(yaw, 2 * math.pi)) / (2 * math.pi) * ny).astype(np.int64) % ny
    ix -= ix.min() - 1
    iy -= iy.min() - 1
    sx = int(ix.max()) + 2
    sy = int(iy.max()) + 2
    keys = (ix * sy + iy) * ny + ia
    ukeys, inv = np.unique(keys, return_inverse=True)
    m = ukeys.size
    uf = _UnionFind(m)
    ca = ukeys % ny
    cxy = ukeys // ny
    cy = cxy % sy
    cx = cxy // sy
    pa: list[np.ndarray] = []
    pb: list[np.ndarray] = []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for da in (-1, 0, 1):
                if (dx, dy, da) <= (0, 0, 0):
                    continue  # each unordered neighbour pair once
                nk = ((cx + dx) * sy + (cy + dy)) * ny + (ca + da) % ny
                j = np.searchsorted(ukeys, nk)
                j = np.minimum(j, m - 1)
                hit = ukeys[j] == nk
                if np.any(hit):
                    pa.append(np.nonzero(hit)[0])
                    pb.append(j[hit])
    if pa:
        uf.union_pairs(np.concatenate(pa), np.concatenate(pb))
    root = uf.find_all()
    _, label_cell = np.unique(root, return_inverse=True)
    label = label_cell[inv]
    k = int(label.max()) + 1
    prob = np.bincount(label, weights=w, minlength=k)
    count = np.bincount(label, minlength=k)
    c, s = np.cos(yaw), np.sin(yaw)
    mx = np.bincount(label, weights=w * xy[:, 0], minlength=k)
    my = np.bincount(label, weights=w * xy[:, 1], minlength=k)
    mc = np.bincount(label, weights=w * c, minlength=k)
    ms = np.bincount(label, weights=w * s, minlength=k)
    modes: list[Mode] = []
    rank = np.full(k, -1, dtype=np.int64)
    for lab in np.argsort(-prob):
        p = float(prob[lab])
        if p < min_probability:
            break
        rank[lab] = len(modes)
        sel = label == lab
        ws = w[sel] / p
        mean = np.array([mx[lab] / p, my[lab] / p, math.atan2(ms[lab], mc[lab])])
        dev = np.column_stack([xy[sel, 0] - mean[0], xy[sel, 1] - mean[1],
                               (yaw[sel] - mean[2] + math.pi) % (2 * math.pi) - math.pi])
        cov = (dev * ws[:, None]).T @ dev
        modes.append(Mode(pose=mean, cov=0.5 * (cov + cov.T), probability=p, particles=int(count[lab])))
    return modes, rank[label]

