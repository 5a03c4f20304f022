"""Noise self-calibration: variance-component estimation (VCE) on a solved factor graph.

Each scaled factor's covariance is a sum of components ``Sigma_i = sum_k theta_k U_ik`` (an
odometry between factor: translation-noise part, heading-noise part and an unscaled impact part;
a contact factor: one component). At the solution, with whitened Jacobian ``A`` and the state
covariance ``Q = (A^T A)^-1``, Foerstner's iterative estimator updates

    theta_k <- theta_k * sum_i e_i^T W_i U_ik W_i e_i / sum_i tr(W_i U_ik (I - W_i J_i Q J_i^T)),

(``W_i = Sigma_i^-1``, ``e_i`` the unwhitened error, ``J_i`` its Jacobian): the weighted squared
residuals of a component over its share of the redundancy. Robust (Huber) factors enter
through their re-weighted linearization. A profile's value is the prior: an inverse-gamma with
``prior_dof`` pseudo-observations at ``theta = 1`` (relative to the profile), and the result is
clamped to ``[bounds[0], bounds[1]]``. The caller re-solves the graph with the new scales and
calls again until the scales are stable.

The per-factor blocks of ``J Q J^T`` come from the linear-time selected inversion of a pose chain
with a border (:class:`~graphbounce.smoother.chain_marginals.ChainCovariance`: the keyframe
graph's structure); for graphs of another structure from one dense inverse of the information
matrix when small, else ``gtsam.Marginals`` (joint marginals of each factor's keys).
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
from scipy.linalg import cho_factor, cho_solve
from threadpoolctl import threadpool_limits

from graphbounce.core.types import FloatArray
from graphbounce.smoother.chain_marginals import ChainCovariance, NotAChainError
from graphbounce.smoother.linsolve import marginals


@dataclass(frozen=True)
class ScaledFactor:
    """A factor of the graph whose covariance is built from scaled components.

    Attributes:
        index: the factor's index in the graph.
        components: component name per covariance part (e.g. ("odom_t", "odom_y", None)); None = not scaled.
        parts: (dim, dim) unscaled component covariances, one per name (unwhitened units).
        robust: the factor has a robust noise model (single component, whitened treatment).
        rank: informative dimensions of the error (a unit-vector difference has 2 components but
            1 degree of freedom); None = its dimension.
    """

    index: int
    components: tuple[str | None, ...]
    parts: tuple[FloatArray, ...]
    robust: bool = False
    rank: int | None = None


@dataclass(frozen=True)
class ComponentStats:
    """Per-component sums at one VCE step: weighted squared residual and redundancy share."""

    residual: float
    redundancy: float
    count: int


def vce_step(
    graph: gtsam.NonlinearFactorGraph,
    values: gtsam.Values,
    factors: list[ScaledFactor],
    scales: dict[str, float],
    dense_limit: int = 3000,
    lin_graph: gtsam.NonlinearFactorGraph | None = None,
) -> dict[str, ComponentStats]:
    """Residual and redundancy sums per component at ``values`` (the graph built with ``scales``).

    Args:
        graph: the solved graph (its noise models built with ``scales``).
        values: the solution.
        factors: the scaled factors (others, e.g. priors and free-space factors, only contribute to Q).
        scales: current variance scale per component name.
        dense_limit: for a graph that is not a pose chain with a border: up to this many state
            dimensions the state covariance is one dense inverse of the information matrix;
            above, per-factor joint marginals from ``gtsam.Marginals``.
        lin_graph: a graph with the same factors in the same order whose linearization at ``values``
            is ``graph``'s (e.g. native linearized odometry factors); linearized instead of ``graph``,
            whose noise models are still read.

    Returns:
        {component: ComponentStats}.
    """
    lin = (lin_graph if lin_graph is not None else graph).linearize(values)
    blocks = [lin.at(i).jacobian() for i in range(lin.size())]
    keys_of = [list(lin.at(i).keys()) for i in range(lin.size())]
    dims: dict[int, int] = {}
    for key in (k for ks in keys_of for k in ks):
        if key not in dims:
            dims[key] = 3 if _is_pose2(values, key) else \
                int(np.asarray(values.atVector(key)).shape[0])
    offs: dict[int, int] = {}
    n = 0
    for key, d in dims.items():
        offs[key] = n
        n += d
    chain_cov: ChainCovariance | None = None
    try:  # the keyframe graph is a pose chain with a border (calibration): linear-time blocks
        chain_cov = ChainCovariance([a for a, _ in blocks], keys_of, dims, sorted(k for k in dims if _is_pose2(values, k)))
    except (NotAChainError, np.linalg.LinAlgError):  # another structure, or a singular pivot
        pass
    dense = chain_cov is None and n <= dense_limit
    if dense:
        info = np.zeros((n, n))
        for (a, _), ks in zip(blocks, keys_of):
            cols = np.concatenate([np.arange(offs[k], offs[k] + dims[k]) for k in ks]) if ks else np.zeros(0, int)
            info[np.ix_(cols, cols)] += a.T @ a
        # one BLAS thread: on a loaded machine OpenBLAS' threads make this 10-20x slower
        with threadpool_limits(1):
            qfull = cho_solve(cho_factor(info + np.eye(n) * 1e-12, lower=True), np.eye(n))
    elif chain_cov is None:
        marg = marginals(lin_graph if lin_graph is not None else graph, values)
    acc: dict[str, list[float]] = {}
    for sf in factors:
        a, b = blocks[sf.index]
        keys = keys_of[sf.index]
        if chain_cov is not None:
            q = chain_cov.joint(keys)
        elif dense:
            cols = np.concatenate([np.arange(offs[k], offs[k] + dims[k]) for k in keys])
            q = qfull[np.ix_(cols, cols)]
        else:
            q = np.asarray(marg.jointMarginalCovariance(gtsam.KeyVector(keys)).fullMatrix())
        h = a @ q @ a.T  # whitened hat block
        ebar = -np.asarray(b, float)
        dim = len(ebar)
        if sf.robust or len(sf.parts) == 1:
            name = sf.components[0]
            if name is None:
                continue
            s = acc.setdefault(name, [0.0, 0.0, 0.0])
            s[0] += float(ebar @ ebar)
            s[1] += float((sf.rank if sf.rank is not None else dim) - np.trace(h))
            s[2] += 1
            continue
        nm = graph.at(sf.index).noiseModel()
        r = np.asarray(nm.R())
        for name, u in zip(sf.components, sf.parts):
            if name is None:
                continue
            ub = r @ (scales.get(name, 1.0) * np.asarray(u)) @ r.T
            s = acc.setdefault(name, [0.0, 0.0, 0.0])
            s[0] += float(ebar @ ub @ ebar)
            s[1] += float(np.trace(ub @ (np.eye(dim) - h)))
            s[2] += 1
    return {k: ComponentStats(v[0], v[1], int(v[2])) for k, v in acc.items()}


def update_scales(
    stats: dict[str, ComponentStats],
    scales: dict[str, float],
    prior_dof: float | dict[str, float] = 4.0,
    bounds: tuple[float, float] = (0.05, 400.0),
    relax: float = 3.0,
) -> dict[str, float]:
    """One VCE update of the variance scales with an inverse-gamma prior at 1 (``prior_dof`` pseudo-observations).

    The plain fixed point is ``theta_new = (theta * residual + prior_dof) / (redundancy + prior_dof)``.
    It fixes a common scale of all components in one step but converges slowly in their ratios
    when components share the redundancy, so the ratio part of the step (each component's factor
    over the redundancy-weighted geometric mean) is over-relaxed by ``relax`` in log space (the
    fixed point is the same); each step is limited to a factor of 5 and the result clamped to
    ``bounds``. A component with no redundancy stays at the prior's value.
    """
    out = dict(scales)
    names = list(stats)
    if not names:
        return out
    logs, weights = [], []
    for name in names:
        st = stats[name]
        th = scales.get(name, 1.0)
        red = max(st.redundancy, 0.0)
        nu = prior_dof.get(name, 4.0) if isinstance(prior_dof, dict) else prior_dof
        plain = (th * st.residual + nu) / (red + nu) if red + nu > 0 else th
        logs.append(np.log(max(plain, 1e-12) / th))
        weights.append(red + nu + 1e-9)
    lg = np.asarray(logs)
    w = np.asarray(weights)
    common = float(np.sum(w * lg) / np.sum(w))
    for name, l in zip(names, lg):
        step = float(np.clip(common + relax * (l - common), np.log(0.2), np.log(5.0)))
        out[name] = float(np.clip(scales.get(name, 1.0) * np.exp(step), bounds[0], bounds[1]))
    return out


# the white-noise measurement is numpy-only and shared with the filters: it lives in the core
from graphbounce.core.noise import OdometryWhiteNoise, measure_odometry_noise  # noqa: E402,F401


def _is_pose2(values: gtsam.Values, key: int) -> bool:
    return chr(gtsam.Symbol(key).chr()) == "x"
