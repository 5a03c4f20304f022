"""GTSAM smoother with collision factors: keyframes, batch, iSAM2 and fixed-lag.

Public API (imported lazily so ``import graphbounce.smoother`` stays light):
``SmootherConfig``, ``KeyframeGraph`` (what entered the graph, and its factor builders),
``OnlineSmoother`` (iSAM2 / fixed-lag), ``batch_solve`` (whole-graph solve), ``localize_run``
(the run-level driver). Dependencies run one way: localize -> online -> batch -> graph
(``correction``: the corrected odometry stream, ``adapt``: online noise self-calibration, both used
by online); pyproject's import-linter contracts hold that order.
"""

from __future__ import annotations

from typing import Any

_EXPORTS = {
    "SmootherConfig": "graphbounce.smoother.config",
    "KeyframeGraph": "graphbounce.smoother.graph",
    "OnlineSmoother": "graphbounce.smoother.online",
    "localize_run": "graphbounce.smoother.localize",
    "batch_solve": "graphbounce.smoother.batch",
    "METHODS": "graphbounce.smoother.localize",
}

__all__ = list(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'graphbounce.smoother' has no attribute {name!r}")
