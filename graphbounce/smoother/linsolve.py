"""Linear solves and marginals that survive gtsam's conditioning check.

gtsam's Cholesky elimination (``choleskyPartial``) rejects a frontal block whose equilibrated
reciprocal condition number is below sqrt(machine epsilon) with "Indeterminate linear system",
even when the system is well posed. The smoother's graphs can be that ill-conditioned without
being degenerate: a heading from a fused gyro makes every keyframe's yaw stiff (information
1 / (q^2 dt), q the gyro's white density in rad/sqrt(s)), while the mode "every heading ramps at a
rate b and the calibration's yaw-rate bias absorbs b" is held only by the bias prior until a
contact is used; its equilibrated reciprocal condition is about 3 q^2 dt^2 / (2 sigma_b^2 T^3)
after T seconds (sigma_b the bias prior in rad/s), so every such run crosses the limit once it is
long enough. QR works on the square-root system (no squared condition number) and is used as
the fallback here; the incremental solver uses QR throughout (:mod:`graphbounce.smoother.incremental`).
"""

from __future__ import annotations

from typing import Any

import gtsam
import numpy as np


def solve_linear(lin: gtsam.GaussianFactorGraph) -> gtsam.VectorValues:
    """The solution of the linearized graph ``lin``: gtsam's Cholesky-preferring multifrontal solve
    (COLAMD), or a QR elimination when Cholesky rejects the system as indeterminate."""
    try:
        return lin.optimize()
    except RuntimeError:
        return lin.eliminateMultifrontal(gtsam.Ordering.OrderingType.COLAMD, gtsam.EliminateQR).optimize()


class QRMarginals:
    """Marginal covariances from a QR elimination of a linearized graph (``gtsam.Marginals``'
    ``marginalCovariance`` interface; body frame of each variable)."""

    def __init__(self, lin: gtsam.GaussianFactorGraph) -> None:
        self._tree = lin.eliminateMultifrontal(gtsam.Ordering.OrderingType.COLAMD, gtsam.EliminateQR)

    def marginalCovariance(self, key: int) -> np.ndarray:  # noqa: N802 - gtsam's name
        """(d, d) marginal covariance of ``key``."""
        return np.asarray(self._tree.marginalCovariance(key))


def marginals(graph: gtsam.NonlinearFactorGraph | gtsam.GaussianFactorGraph, values: gtsam.Values) -> Any:
    """``gtsam.Marginals(graph, values)``, or :class:`QRMarginals` of the same linearization when
    gtsam's Cholesky rejects the system as indeterminate."""
    try:
        return gtsam.Marginals(graph, values)
    except RuntimeError:
        lin = graph if isinstance(graph, gtsam.GaussianFactorGraph) else graph.linearize(values)
        return QRMarginals(lin)
