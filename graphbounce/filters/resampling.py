"""Resampling for particle filters: pure functions over normalised weights returning indices.

After filterpy's ``monte_carlo/resampling.py`` (Labbe), with explicit randomness: every function
takes a ``numpy.random.Generator`` (or, for the deterministic-offset schemes, the offset itself so
tests can hand-compute the result). References: Douc, Cappe & Moulines, "Comparison of resampling
schemes for particle filtering" (ISPA 2005); Kitagawa (1996) for systematic resampling, which is
what the paper uses (Sec. III-B step 4: the cumulative weight is cut into N equal parts and one
sample is drawn in each part with the same random offset).
"""

from __future__ import annotations

import numpy as np

from graphbounce.errors import ConfigError


def _check(weights: np.ndarray) -> np.ndarray:
    w = np.asarray(weights, dtype=float)
    if w.ndim != 1 or w.size == 0:
        raise ConfigError(f"resampling: weights must be a non-empty 1-D array, got shape {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ConfigError("resampling: weights must be finite and >= 0")
    total = w.sum()
    if total <= 0:
        raise ConfigError("resampling: weights sum to zero")
    return w / total


def _pick(cumsum: np.ndarray, positions: np.ndarray) -> np.ndarray:
    # index i such that cumsum[i-1] <= u < cumsum[i]; guard the last bin against round-off
    idx = np.searchsorted(cumsum, positions, side="right")
    return np.minimum(idx, cumsum.size - 1).astype(np.int64)


def systematic_resample(weights: np.ndarray, rng: np.random.Generator | None = None, offset: float | None = None, n: int | None = None) -> np.ndarray:
    """Systematic resampling: positions ``(offset + i) / n`` for i = 0..n-1 with one offset in [0, 1).

    Args:
        weights: (N,) non-negative weights (normalised internally).
        rng: draws the offset when ``offset`` is None.
        offset: the common offset in [0, 1) (for reproducible tests).
        n: number of indices to return (default N).

    Returns:
        (n,) int indices into ``weights``, non-decreasing.
    """
    w = _check(weights)
    m = w.size if n is None else int(n)
    if offset is None:
        if rng is None:
            raise ConfigError("systematic_resample: pass rng or offset")
        offset = float(rng.random())
    if not 0.0 <= offset < 1.0:
        raise ConfigError(f"systematic_resample: offset must be in [0, 1), got {offset}")
    positions = (offset + np.arange(m)) / m
    return _pick(np.cumsum(w), positions)


def stratified_resample(weights: np.ndarray, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Stratified resampling: one uniform draw inside each of the n equal strata of [0, 1)."""
    w = _check(weights)
    m = w.size if n is None else int(n)
    positions = (rng.random(m) + np.arange(m)) / m
    return _pick(np.cumsum(w), positions)


def multinomial_resample(weights: np.ndarray, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Multinomial resampling: n independent draws from the weights (sorted indices)."""
    w = _check(weights)
    m = w.size if n is None else int(n)
    return _pick(np.cumsum(w), np.sort(rng.random(m)))


def residual_resample(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Residual resampling: floor(N w_i) copies of each, the rest multinomially from the residuals."""
    w = _check(weights)
    m = w.size
    copies = np.floor(m * w).astype(np.int64)
    idx = np.repeat(np.arange(m), copies)
    rest = m - idx.size
    if rest > 0:
        resid = m * w - copies
        extra = _pick(np.cumsum(resid / resid.sum()), np.sort(rng.random(rest)))
        idx = np.sort(np.concatenate([idx, extra]))
    return idx


def effective_sample_size(weights: np.ndarray) -> float:
    """Effective sample size ``1 / sum(w_i^2)`` of normalised weights (N for uniform, 1 for degenerate)."""
    w = _check(weights)
    return float(1.0 / np.sum(w * w))
