"""Jacobian shape checking (before gtsam sees a Jacobian) and numerical differentiation helpers.

gtsam 4.3 segfaults on a 1-D, transposed or missing Jacobian in a ``CustomFactor`` callback and
silently accepts one with too many columns, so every wrapper assigns through :func:`set_jacobians`,
which raises :class:`FactorShapeError` first. :func:`linearize_numerically` is a port of gtsam's
C++ ``factorTesting.h::linearizeNumerically``: central differences of a factor's unwhitened error
through ``Values.retract``; :func:`numerical_jacobian` does the same for a pure numpy residual.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import math
from typing import Any

import numpy as np

from graphbounce.core.geometry import compose
from graphbounce.core.types import FloatArray
from graphbounce.errors import GraphBounceError


class FactorShapeError(GraphBounceError):
    """A factor produced an error vector or Jacobian of the wrong shape (caught before gtsam crashes)."""


def check_jacobian(jac: Any, error_dim: int, var_dim: int, what: str = "factor", index: int = 0) -> np.ndarray:
    """Return ``jac`` as a C-contiguous float (error_dim, var_dim) array, or raise FactorShapeError.

    Args:
        jac: the candidate Jacobian.
        error_dim: length of the factor's error vector.
        var_dim: tangent dimension of variable ``index`` (2 for Point2, 3 for Pose2).
        what: factor name for the message.
        index: which of the factor's keys this Jacobian belongs to.
    """
    a = np.asarray(jac, dtype=float)
    if a.ndim != 2 or a.shape != (error_dim, var_dim):
        raise FactorShapeError(
            f"{what}: Jacobian {index} has shape {a.shape}, expected ({error_dim}, {var_dim}) "
            "(error_dim x variable tangent dim); refusing to hand it to gtsam"
        )
    if not _finite(a):
        raise FactorShapeError(f"{what}: Jacobian {index} is not finite: {a.tolist()}")
    return np.ascontiguousarray(a)


def _finite(a: np.ndarray) -> bool:
    """Every entry of the float array ``a`` is finite. The sum is finite when every entry is (a NaN
    or an infinity makes it non-finite), one cheap reduction on the callbacks' hot path; only a
    non-finite sum (a bad entry, or finite entries overflowing it) pays the element-wise test. For the
    small arrays of a factor callback (a large one costs a Python float per entry)."""
    return math.isfinite(_sum(a)) or bool(np.isfinite(a).all())


def _sum(a: np.ndarray) -> float:
    """The sum of a small float array's entries as Python floats (for an error vector or a
    Jacobian, cheaper than a numpy reduction)."""
    return float(sum(a.ravel().tolist()))


def set_jacobians(H: Any, jacobians: Sequence[Any], error: Any, var_dims: Sequence[int], what: str = "factor") -> np.ndarray:
    """Check the error and every Jacobian, then fill gtsam's placeholder list ``H`` (if not None).

    Args:
        H: the ``H`` argument of a CustomFactor callback (None when only the error is wanted: the
            Jacobians are then not checked, since gtsam never sees them).
        jacobians: one (error_dim, var_dim) array per key.
        error: the unwhitened error vector.
        var_dims: tangent dimension per key.
        what: factor name for messages.

    Returns:
        the error as a 1-D float array.
    """
    e = np.asarray(error, dtype=float)
    if e.ndim != 1:
        raise FactorShapeError(f"{what}: error must be 1-D, got shape {e.shape}")
    if len(jacobians) != len(var_dims):
        raise FactorShapeError(f"{what}: {len(jacobians)} Jacobians for {len(var_dims)} keys")
    if H is None:  # gtsam wants the error only: the Jacobians never reach it
        if not _finite(e):
            raise FactorShapeError(f"{what}: error is not finite: {e.tolist()}")
        return e
    if len(H) != len(jacobians):
        raise FactorShapeError(f"{what}: gtsam asked for {len(H)} Jacobians, factor has {len(jacobians)}")
    # the hot path (every relinearization of every Python factor): the shapes, then one sum over the
    # error and all Jacobians for finiteness; :func:`check_jacobian` words the failures
    rows = e.shape[0]
    total = _sum(e)
    for i, (j, d) in enumerate(zip(jacobians, var_dims)):
        a = j if type(j) is np.ndarray and j.dtype == np.float64 else np.asarray(j, dtype=float)
        if a.shape != (rows, d):
            check_jacobian(a, rows, d, what, i)  # raises
        total += _sum(a)
        H[i] = a if a.flags.c_contiguous else np.ascontiguousarray(a)
    if not math.isfinite(total):  # a NaN or infinity somewhere, or finite entries overflowing the sum
        if not _finite(e):
            raise FactorShapeError(f"{what}: error is not finite: {e.tolist()}")
        for i, (j, d) in enumerate(zip(jacobians, var_dims)):
            check_jacobian(j, rows, d, what, i)
    return e


def numerical_jacobian(
    fn: Callable[[FloatArray], FloatArray], x: FloatArray, kind: str = "point", eps: float = 1e-6
) -> FloatArray:
    """Central-difference Jacobian of a residual ``fn(x) -> e`` on the state's tangent.

    Args:
        fn: residual returning the error vector only.
        x: (2,) Point2 or (3,) Pose2 (x, y, theta) in the map frame.
        kind: "point" (perturb p + d) or "pose" (perturb x * Exp(d), d = (vx, vy, omega) in the body frame).
        eps: step.

    Returns:
        (e, dim) Jacobian.
    """
    x = np.asarray(x, dtype=float)
    dim = 2 if kind == "point" else 3
    cols = []
    for j in range(dim):
        d = np.zeros(dim)
        d[j] = eps
        if kind == "point":
            xp, xm = x + d, x - d
        else:
            xp, xm = compose(x, d), compose(x, -d)
        cols.append((np.asarray(fn(xp), float) - np.asarray(fn(xm), float)) / (2.0 * eps))
    return np.stack(cols, axis=-1)


def linearize_numerically(factor: Any, values: Any, delta: float = 1e-5) -> list[np.ndarray]:
    """Port of gtsam ``linearizeNumerically``: unwhitened-error Jacobians per key by central differences.

    Args:
        factor: a gtsam NoiseModelFactor (CustomFactor or native).
        values: gtsam.Values at which to linearize.
        delta: tangent step.

    Returns:
        one (error_dim, var_dim) array per key of ``factor`` (unwhitened, like the callback's H).
    """
    import gtsam  # local: keep this module importable for the numpy tests

    zero = values.zeroVectors()
    all_keys = list(values.keys())
    dims = {k: zero.at(k).shape[0] for k in all_keys}

    def shifted(key: int, d: np.ndarray) -> Any:
        vv = gtsam.VectorValues()
        for k in all_keys:
            vv.insert(k, d if k == key else np.zeros(dims[k]))
        return values.retract(vv)

    blocks = []
    for key in factor.keys():
        dim = dims[key]
        cols = []
        for j in range(dim):
            d = np.zeros(dim)
            d[j] = delta
            ep = factor.unwhitenedError(shifted(key, d))
            em = factor.unwhitenedError(shifted(key, -d))
            cols.append((np.asarray(ep) - np.asarray(em)) / (2.0 * delta))
        blocks.append(np.stack(cols, axis=-1))
    return blocks
