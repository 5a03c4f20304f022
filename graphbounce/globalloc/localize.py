"""Global localization of a recorded run: the contact particle filter fed the run in time order.

:func:`localize_global` resolves the run's contacts with the one resolver
(:func:`graphbounce.contacts.resolve_contacts`), merges them with the odometry by stamp, feeds
:class:`~graphbounce.globalloc.pf.GlobalLocalizer` (each contact at the end of its impact pulse, as
``localize_run`` takes it), and returns what is known at the end: whether
and when it converged, after how many contacts, the kidnaps it detected, the modes, and the top
mode's trajectory at every odometry stamp while converged (nothing before convergence and nothing
between a kidnap detection and the re-convergence).

After convergence the particle filter keeps tracking (it runs the kidnap test); its trajectory is
the top mode's mean at its latest update composed with the odometry since. With
``handoff="smoother"`` (default) each converged stretch is then handed to the collision-factor
smoother (:func:`graphbounce.smoother.localize.localize_run`, batch): one smoother per mode that
held >= ``handoff_min_probability`` at the convergence, started at that mode's mean and covariance
and fed the rest of the stretch (odometry, IMU, contacts); the one whose trajectory explains the
stretch's contacts best (lowest summed robust contact chi-square) is kept, the others are pruned,
and its trajectory replaces the filter's for that stretch. (The hand-off is done after the
filter pass, on the recorded run; the kidnap test stays the filter's.)
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from graphbounce.contacts import align_imu_clock, resolve_contacts
from graphbounce.core.esdf import ESDF
from graphbounce.core.geometry import between, compose, rot2
from graphbounce.detection import DetectionConfig
from graphbounce.errors import ConfigError, RunError
from graphbounce.globalloc.modes import Mode
from graphbounce.globalloc.pf import ContactOutcome, GlobalConfig, GlobalLocalizer
from graphbounce.run import Contacts, ImuSeries, OdomSeries, PoseSeries, Run
from graphbounce.smoother.timing import pulse_end_times


@dataclass
class GlobalResult:
    """Outcome of :func:`localize_global`.

    Attributes:
        converged: converged at the end of the run (tracking with the top mode's 1-sigma within
            ``GlobalConfig.keep_sigma_xy``: a confident answer).
        converged_at_s: stamp (s) of the first convergence, or None.
        contacts_to_converge: contacts used until the first convergence, or None.
        convergences: (stamp s, contacts since the global (re)start) of every convergence.
        kidnaps: stamps (s) of detected kidnaps.
        modes: modes at the end of the run (heaviest first).
        t, pose: (K,) stamps and (K, 3) top-mode poses in ``map`` while converged.
        outcomes: per contact: chi2 under the top mode, best chi2, reset/kidnap flags.
        contact_report: which contacts were used (see ``ResolvedContacts.report``).
        runtime_s: wall time of the filter (s).
        n_particles: particle count.
        tracking: the filter tracks a converged hypothesis at the end (its covariance may have grown
            beyond ``keep_sigma_xy`` since the last contact: then not ``converged``).
    """

    converged: bool
    converged_at_s: float | None
    contacts_to_converge: int | None
    convergences: list[tuple[float, int]]
    kidnaps: list[float]
    modes: list[Mode]
    t: np.ndarray
    pose: np.ndarray
    outcomes: list[ContactOutcome]
    contact_report: dict[str, Any]
    runtime_s: float
    n_particles: int
    extras: dict[str, Any] = field(default_factory=dict)
    tracking: bool = False
    handoff: list[dict[str, Any]] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready summary (no trajectory)."""
        return {"converged": bool(self.converged), "tracking": bool(self.tracking), "converged_at_s": self.converged_at_s,
                "contacts_to_converge": self.contacts_to_converge,
                "convergences": [{"t": float(t), "contacts": int(c)} for t, c in self.convergences],
                "kidnaps": [float(k) for k in self.kidnaps], "modes": [m.as_dict() for m in self.modes[:10]],
                "n_modes": len(self.modes), "elsewhere": float(self.extras.get("elsewhere", 0.0)),
                "outside": float(self.extras.get("outside", 0.0)),
                "outside_upper": float(self.extras.get("outside_upper", 0.0)),
                "outside_unjudged": bool(self.extras.get("outside_unjudged", False)),
                "particles": int(self.n_particles), "runtime_s": float(self.runtime_s),
                "handoff": self.handoff,
                "contact_report": self.contact_report}


def localize_global(
    run: Run,
    esdf: ESDF,
    config: GlobalConfig | None = None,
    rng: np.random.Generator | None = None,
    region: tuple[float, float, float, float] | None = None,
    contacts: Contacts | None = None,
    contact_source: str = "auto",
    detection: DetectionConfig | None = None,
    handoff: str = "smoother",
    smoother: Any = None,
    handoff_min_probability: float = 0.01,
    on_contact: Callable[[GlobalLocalizer, ContactOutcome], None] | None = None,
) -> GlobalResult:
    """Localize ``run`` without a start pose.

    Args:
        run: the run (odometry; IMU or bumper for the contacts; ``initial_pose`` is ignored).
        esdf: the map's ESDF inflated by the robot radius.
        config: filter options.
        rng: randomness (default ``numpy.random.default_rng(0)``).
        region: start region ``(x0, y0, x1, y1)`` in ``map`` (m), or None for the whole map.
        contacts: explicit contacts (body-frame directions), else from ``contact_source``.
        contact_source: see :func:`graphbounce.contacts.resolve_contacts`.
        detection: IMU detector parameters.
        handoff: "smoother" (refine each converged stretch with the smoother, see the module
            docstring) or "none" (the filter's tracking trajectory).
        smoother: :class:`graphbounce.smoother.config.SmootherConfig` of the hand-off (None: defaults).
        handoff_min_probability: modes at convergence at least this heavy get a smoother.
        on_contact: called with the filter and the outcome after each contact it used (an observer,
            e.g. an evaluation scoring the particles against a ground truth; it must not change them).

    Returns:
        :class:`GlobalResult`.

    Raises:
        RunError: fewer than two odometry messages. ConfigError: a start region without free space.
    """
    if handoff not in ("smoother", "none"):
        raise ConfigError(f"localize_global: handoff must be 'smoother' or 'none', got {handoff!r}")
    if len(run.odom) < 2:
        raise RunError(f"{run.source}: needs at least 2 odometry messages, got {len(run.odom)}")
    run = align_imu_clock(run)[0]  # the IMU on the odometry's clock (as methods.localize and localize_run)
    resolved = resolve_contacts(run, contact_source, contacts, detection)
    cts = resolved.contacts
    t0 = time.perf_counter()
    gl = GlobalLocalizer(esdf, config, rng, region)
    ot = np.asarray(run.odom.t, dtype=float)
    op = np.asarray(run.odom.pose, dtype=float)
    cd = np.asarray(cts.direction, dtype=float).reshape(-1, 2)
    # the filter takes each contact at the end of its impact pulse, as localize_run does (the hand-off's
    # localize_run is given the resolved onsets and moves them itself)
    ct = pulse_end_times(run.imu, np.asarray(cts.t, dtype=float), cd) if len(run.imu) else np.asarray(cts.t, dtype=float)
    order = np.argsort(ct, kind="stable")
    ct, cd = ct[order], cd[order]
    # contact j is handled after every odometry message with stamp <= its stamp
    at = np.searchsorted(ot, ct, side="right")
    out_t: list[float] = []
    out_pose: list[np.ndarray] = []
    anchor: tuple[np.ndarray, np.ndarray] | None = None  # (map pose, odom pose) of the top mode at its last update
    used = 0
    before = 0
    stretches: list[dict[str, Any]] = []  # converged stretches: first/last odometry index, modes at convergence
    was = False
    j = 0
    nc = ct.size

    def feed(i: int) -> None:
        """Give contact ``i`` to the filter; count it as used or as arriving before the filter's start."""
        nonlocal used, before
        res = gl.add_contact(ct[i], cd[i])
        if res is None:
            before += 1
            return
        used += 1
        if on_contact is not None:
            on_contact(gl, res)

    for k in range(ot.size):
        gl.add_odometry(ot[k], op[k])
        while j < nc and at[j] <= k + 1:
            feed(j)
            anchor = None
            j += 1
        if gl.converged and not was:
            stretches.append({"k0": k, "k1": k, "modes": [m for m in gl.modes[:3] if m.probability >= handoff_min_probability]})
        was = gl.converged
        if gl.converged:
            stretches[-1]["k1"] = k
            top = gl.modes[0].pose
            if anchor is None or not np.array_equal(anchor[0], top):
                anchor = (top.copy(), op[k].copy())
            out_t.append(float(ot[k]))
            out_pose.append(compose(anchor[0], between(anchor[1], op[k])))
        else:
            anchor = None
    while j < nc:  # contacts after the last odometry message
        feed(j)
        j += 1
    gl.finish()
    out_t_arr = np.asarray(out_t)
    out_pose_arr = np.asarray(out_pose).reshape(-1, 3)
    report: list[dict[str, Any]] = []
    if handoff == "smoother":
        for st in stretches:
            report.append(_hand_off(run, esdf, st, cts.select(order), smoother, gl,
                                    out_t_arr, out_pose_arr))
    runtime = time.perf_counter() - t0
    return GlobalResult(
        converged=bool(gl.confident), converged_at_s=gl.converged_at, contacts_to_converge=gl.contacts_to_converge,
        convergences=list(gl.convergences), kidnaps=list(gl.kidnaps), modes=list(gl.modes),
        t=out_t_arr, pose=out_pose_arr, outcomes=list(gl.outcomes), handoff=report,
        contact_report=resolved.report(used, {"before the first odometry or without a direction": before}),
        runtime_s=runtime, n_particles=gl.cfg.n_particles, extras={"resets": list(gl.resets), "elsewhere": float(gl.elsewhere),
                                                                            "outside": float(gl.outside),
                                                                            "outside_upper": float(gl.outside_upper),
                                                                            "outside_unjudged": bool(gl.outside_unjudged)},
        tracking=bool(gl.converged))


def _contact_cost(gl: GlobalLocalizer, t: np.ndarray, pose: np.ndarray, contacts: Contacts) -> float:
    """Summed robust contact chi-square of a trajectory at the contacts inside its time span."""
    k = (contacts.t >= t[0]) & (contacts.t <= t[-1])
    if not np.any(k):
        return 0.0
    i = np.clip(np.searchsorted(t, contacts.t[k]), 0, len(t) - 1)
    chi2 = [float(gl.contact_chi2(pose[ii:ii + 1, :2], pose[ii:ii + 1, 2], np.asarray(f, float))[0])
            for ii, f in zip(i.tolist(), contacts.direction[k])]
    return float(np.minimum(chi2, gl.cfg.gate).sum())


def _hand_off(run: Run, esdf: ESDF, st: dict[str, Any], contacts: Contacts, smoother: Any, gl: GlobalLocalizer,
              out_t: np.ndarray, out_pose: np.ndarray) -> dict[str, Any]:
    """One smoother per mode at the stretch's convergence; the best replaces the filter's poses in place."""
    from graphbounce.errors import GraphBounceError
    from graphbounce.smoother.localize import localize_run

    k0, k1 = int(st["k0"]), int(st["k1"])
    t = np.asarray(run.odom.t)
    ta, tb = float(t[k0]), float(t[k1])
    rows = (out_t >= ta - 1e-9) & (out_t <= tb + 1e-9)
    info: dict[str, Any] = {"t0": ta, "t1": tb, "hypotheses": len(st["modes"]), "costs": [], "kept": None, "filter_cost": None}
    if k1 - k0 < 2 or not np.any(rows):
        info["skipped"] = "stretch shorter than 2 odometry messages"
        return info
    info["filter_cost"] = _contact_cost(gl, out_t[rows], out_pose[rows], contacts)
    imu_k = (run.imu.t >= ta) & (run.imu.t <= tb)
    gt = run.ground_truth
    seg_gt = None
    if gt is not None:
        g = (gt.t >= ta) & (gt.t <= tb)
        seg_gt = PoseSeries(gt.t[g], gt.pose[g])
    ck = (contacts.t > ta) & (contacts.t <= tb)
    seg_c = contacts.select(ck)
    best: tuple[float, np.ndarray] | None = None
    for m in st["modes"]:
        c = np.asarray(m.cov, float).copy()
        r = rot2(float(m.pose[2]))
        c[:2, :2] = r.T @ c[:2, :2] @ r  # the smoother's prior is in the body frame
        c[:2, 2] = r.T @ c[:2, 2]
        c[2, :2] = c[:2, 2]
        c = c + np.diag([1e-6, 1e-6, 1e-6])
        seg = Run(odom=OdomSeries(t[k0:k1 + 1], run.odom.pose[k0:k1 + 1], run.odom.twist[k0:k1 + 1]),
                  imu=ImuSeries(run.imu.t[imu_k], run.imu.acc[imu_k], run.imu.gyro[imu_k]),
                  initial_pose=np.asarray(m.pose, float), initial_cov=c, ground_truth=seg_gt, meta={}, source=run.source)
        try:
            est = localize_run(seg, esdf, "batch", config=smoother, contacts=seg_c, covariance=False)
        except GraphBounceError as exc:
            info["costs"].append(None)
            info.setdefault("errors", []).append(str(exc))
            continue
        cost = _contact_cost(gl, est.t, est.pose, contacts)
        info["costs"].append(cost)
        if best is None or cost < best[0]:
            best = (cost, est.pose)
            info["kept"] = len(info["costs"]) - 1
    if best is not None:
        idx = np.searchsorted(t[k0:k1 + 1], out_t[rows])
        out_pose[rows] = best[1][np.clip(idx, 0, k1 - k0)]
    return info
