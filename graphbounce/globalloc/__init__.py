"""Global localization by contacts alone: unknown start pose, modes, convergence, kidnap recovery.

Public API: :class:`~graphbounce.globalloc.config.GlobalConfig`,
:class:`~graphbounce.globalloc.pf.GlobalLocalizer` (online: ``add_odometry`` / ``add_contact``),
:func:`~graphbounce.globalloc.localize.localize_global` (recorded runs),
:func:`~graphbounce.globalloc.modes.extract_modes` and :class:`~graphbounce.globalloc.modes.Mode`,
:func:`~graphbounce.globalloc.splice.splice_runs` (kidnapped-robot runs from two simulated runs).
Active disambiguation (bumps chosen to split the hypotheses, then navigation to a goal) lives in
:mod:`graphbounce.globalloc.active` (imported on demand: it pulls in the navigation loop).
"""

from __future__ import annotations

from graphbounce.globalloc.localize import GlobalResult, localize_global
from graphbounce.globalloc.modes import Mode, extract_modes
from graphbounce.globalloc.pf import ContactOutcome, GlobalConfig, GlobalLocalizer
from graphbounce.globalloc.splice import splice_runs

__all__ = ["ContactOutcome", "GlobalConfig", "GlobalLocalizer", "GlobalResult", "Mode", "extract_modes", "localize_global", "splice_runs"]
