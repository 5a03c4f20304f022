"""Contacts on one wall face share the map normal's error: their normal factors' joint information.

A contact-normal factor compares the measured force direction with the ESDF normal at the contact
pose. Its sigma ``s`` (rad) has two parts: the direction's own error (independent from contact to
contact) and the map normal's error (the rasterised wall's cell-to-cell wiggle, variance
``floor^2`` with ``floor = SmootherConfig.contact_normal_floor``). Contacts at nearly the same place
on one face see the SAME map error: it does not average down. Treating their normal factors as
independent lets repeated bumps of one straight wall shrink the posterior *along* the wall (the
wiggle's gradient ranks positions along it) without bound.

The joint model of ``n`` contacts on one face, with independent variances ``v_i = s_i^2 - floor^2``
and the shared ``floor^2``: the mean of their residuals has variance ``floor^2 + 1 / sum(1 / v_i)``,
so together they carry the information ``I_n = 1 / (floor^2 + 1 / sum(1 / v_i))`` (1/rad^2), at
most ``1 / floor^2`` however many there are. Online, contact ``n`` gets the increment
``I_n - I_{n-1}`` as its factor's information (sigma ``1 / sqrt(I_n - I_{n-1})``): the first contact
of a face keeps its own sigma, the sum over the face telescopes to ``I_n``. Contacts on different
faces stay independent.

A face patch is found from the map only (never truth): the ESDF's zero-level point and normal at
the contact's estimated position; two contacts share a patch when their normals differ by at most
``face_angle`` (rad), their points lie within ``face_length`` (m) of each other along the face and
within ``face_offset`` (m) across it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from graphbounce.core.esdf import ESDF


@dataclass(frozen=True)
class Face:
    """Where a contact touched the map: ``point`` (2,) on the ESDF's zero level set and the unit
    outward ``normal`` (2,) there (map frame, m)."""

    point: np.ndarray
    normal: np.ndarray


def contact_face(esdf: ESDF, position: Sequence[float]) -> Face | None:
    """The face a contact at map position ``position`` (2,, m) touched: the position moved along the
    ESDF gradient onto its zero level set, and the normalised gradient; None where the gradient
    vanishes (a medial axis) or leaves the map."""
    x, y = float(position[0]), float(position[1])
    d, gx, gy = esdf.query_scalar(x, y)
    ng = math.hypot(gx, gy)
    if not math.isfinite(d) or not math.isfinite(ng) or ng < 1e-6:
        return None
    n = np.array([gx / ng, gy / ng])
    return Face(np.array([x, y]) - d * n, n)


def same_patch(a: Face, b: Face, max_angle: float, max_along: float, max_offset: float) -> bool:
    """Whether faces ``a`` and ``b`` are one patch: normals within ``max_angle`` (rad), points within
    ``max_along`` (m) along ``a``'s face and ``max_offset`` (m) across it. Unlike
    :func:`graphbounce.smoother.hypotheses.same_face` (one infinite face plane, from two positions
    looked up now) a patch is bounded along the face and compares faces stored at insertion."""
    if float(np.dot(a.normal, b.normal)) < math.cos(max_angle):
        return False
    dp = b.point - a.point
    across = abs(float(np.dot(dp, a.normal)))
    along = abs(float(a.normal[0] * dp[1] - a.normal[1] * dp[0]))
    return along <= max_along and across <= max_offset


def face_information(sigmas: Sequence[float], floor: float) -> float:
    """Joint normal information (1/rad^2) of contacts with normal sigmas ``sigmas`` (rad) on one face
    whose map normal error is shared with standard deviation ``floor`` (rad): ``1 / (floor^2 + 1 /
    sum(1 / v_i))`` with ``v_i = s_i^2 - floor^2`` (the shared part clipped to the smallest sigma)."""
    if not sigmas:
        return 0.0
    s2 = min(floor, min(sigmas)) ** 2
    inv = 0.0
    for s in sigmas:
        v = s * s - s2
        if v <= 1e-18:
            return 1.0 / s2
        inv += 1.0 / v
    return 1.0 / (s2 + 1.0 / inv)


def shared_face_sigma(own_sigma: float, earlier: Sequence[float], floor: float, max_sigma: float = 10.0) -> float:
    """The normal sigma (rad) a contact with its own sigma ``own_sigma`` (rad) takes when ``earlier``
    (own sigmas, rad) contacts on its face are already in the graph: the information it adds to
    theirs, ``I(earlier + own) - I(earlier)`` of :func:`face_information`; at most ``max_sigma``
    (a factor that carries nothing). Without earlier contacts: ``own_sigma``."""
    if not earlier:
        return float(own_sigma)
    gain = face_information(list(earlier) + [own_sigma], floor) - face_information(list(earlier), floor)
    if gain <= 1.0 / max_sigma**2:
        return float(max_sigma)
    return float(1.0 / math.sqrt(gain))
