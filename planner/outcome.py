"""The raw result of a search on a query graph (node indices, covariances, statistics)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class SearchOutcome:
    """Raw result of a search.

    Attributes:
        found: whether the goal was reached.
        nodes: node indices from start to goal.
        cov_pre: (K, 3) covariance vectors on arrival at each node, before any contact update (m^2).
        cov_post: (K, 3) after the update (equal to ``cov_pre`` at non-bounce nodes).
        length: path length (m).
        bottleneck: largest pre-update uncertainty along the path (m), including the start.
        expansions: popped nodes/labels.
        labels: labels created (Pareto/bottleneck) or node updates (Alg. 1).
        evicted: labels dropped because a node's label set was full (0 means the search was exact).
    """

    found: bool
    nodes: list[int]
    cov_pre: np.ndarray
    cov_post: np.ndarray
    length: float
    bottleneck: float
    expansions: int
    labels: int
    evicted: int = 0


def empty_outcome(expansions: int, labels: int, evicted: int = 0) -> SearchOutcome:
    return SearchOutcome(False, [], np.zeros((0, 3)), np.zeros((0, 3)), math.inf, math.inf, expansions, labels, evicted)

