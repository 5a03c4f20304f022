"""Whole recordings in one call: :func:`log_localization`, :func:`log_plan`, :func:`log_navigation`.

Each writes a self-describing recording (readme, map, blueprint, content) to an ``.rrd`` path, a
:class:`~graphbounce.viz.rerun_log.recorder.Recorder` or stream the caller owns, or a running viewer.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import rerun as rr

from graphbounce.core.esdf import ESDF
from graphbounce.errors import GraphBounceError
from graphbounce.estimate import Estimate
from graphbounce.run import Contacts, PoseSeries, Run
from graphbounce.viz.common import (
    COVARIANCE_PERIOD_S,
    GOAL_COLOR,
    MAX_PARTICLES,
    N_SIGMA,
    START_COLOR,
    PlanArrays,
    contacts_in_map,
    empty_plan,
    interpolate_poses,
    method_color,
    plan_arrays,
    rotate,
    trajectory_bounds,
)
from graphbounce.viz.rerun_log.blueprints import localization_blueprint, plan_blueprint
from graphbounce.viz.rerun_log.entities import (
    _DRAW_POSE,
    APP_ID,
    LOCALIZATION_APP_ID,
    NAVIGATION_APP_ID,
    PARTICLE_WINDOW_S,
    PLAN,
    PLAN_APP_ID,
    estimate_entity,
)
from graphbounce.viz.rerun_log.recorder import Recorder

if TYPE_CHECKING:
    from planner.api import PlanResult
    from planner.roadmap import Roadmap


def _recorder(
    target: "str | Path | Recorder | rr.RecordingStream | None",
    recording_id: str,
    connect: bool = False,
    url: str | None = None,
    app_id: str = APP_ID,
) -> tuple[Recorder, bool]:
    """A recorder for ``target``; True when this call owns it (and must close it)."""
    if isinstance(target, Recorder):
        return target, False
    if isinstance(target, rr.RecordingStream):
        return Recorder(target), False
    if target is None and not connect:
        raise GraphBounceError("a recording needs a target: an .rrd path, a Recorder/stream, or connect=True")
    return Recorder.open(None if target is None else str(target), connect=connect, url=url, recording_id=recording_id, app_id=app_id), True



@contextmanager
def _session(
    target: "str | Path | Recorder | rr.RecordingStream | None",
    recording_id: str,
    connect: bool,
    url: str | None,
    app_id: str,
) -> Iterator[tuple[Recorder, dict[str, Any]]]:
    """A recorder for ``target`` and a summary dict; a recorder this call made is closed at the end
    (``summary["path"]`` = the file written, or None) or, on an error, abandoned without a file."""
    rec, own = _recorder(target, recording_id, connect, url, app_id)
    summary: dict[str, Any] = {}
    try:
        yield rec, summary
    except BaseException:
        if own:
            rec.__exit__(RuntimeError, None, None)
        raise
    if own:
        closed = rec.close()
        summary["path"] = None if closed is None else str(closed)

def localization_doc(run: Run, estimates: Sequence[Estimate], n_sigma: float = N_SIGMA, extra: str = "") -> str:
    """Markdown describing a localization recording: the run, the methods and how to read the views."""
    lines = [
        "# graphbounce localization recording",
        "",
        f"* run: `{run.source}` ({run.duration:.1f} s, {len(run.odom)} odometry and {len(run.imu)} IMU samples)",
    ]
    if run.meta:
        keys = ", ".join(f"{k}={run.meta[k]}" for k in ("scenario", "seed", "robot_radius") if k in run.meta)
        if keys:
            lines.append(f"* meta: {keys}")
    lines.append(f"* ground truth: {'yes, green' if run.ground_truth is not None else 'not available'}")
    lines += ["", "| method | colour (RGB) | poses | runtime (s) | contacts used |", "|---|---|---|---|---|"]
    for e in estimates:
        lines.append(f"| {e.method} | {method_color(e.method)} | {len(e.t)} | {e.runtime_s:.3f} | {e.contacts_used}/{e.contacts_detected} |")
    lines += [
        "",
        "## How to read it",
        "* **Time line `time`** holds the run's own stamps (no wall clock). Drag the cursor: paths and contacts",
        "  accumulate up to it; the dots with heading arrows are each method's pose at the cursor.",
        "* **Map view** is the `map` frame in metres, +x right, +y up (the scene is mirrored once at `/world`",
        "  because rerun's 2D view draws +y down; hover coordinates therefore show -y). White: free; light grey:",
        "  closer to a wall than the robot radius; dark grey: occupied; mid grey: unknown. The ESDF layer",
        "  (`world/map/esdf`, red inside / blue free) is hidden by default.",
        f"* **Ellipses** are the exact {n_sigma:g}-sigma contours of each method's position covariance (map frame),",
        f"  semi-axes {n_sigma:g} x sqrt(eigenvalues), drawn every {COVARIANCE_PERIOD_S:g} s; the latest one is shown.",
        "* **Contacts** (magenta dots, accumulated): magenta arrow = measured force direction rotated into the map",
        "  by the reference heading (ground truth when known); black arrow = ESDF outward normal there. They should agree.",
        f"* **Particles** (purple; light purple before the contact update): at most {MAX_PARTICLES} per snapshot, shown for",
        f"  {PARTICLE_WINDOW_S:g} s after it. Keyframes: small dots in the method's colour. A smoother's used contacts sit at",
        "  its estimated keyframe pose (`world/estimates/<method>/contacts`).",
        "* **Plots**: position error against ground truth (m) and the 1-sigma semi-major uncertainty (m) per method.",
    ]
    if extra:
        lines += ["", extra]
    return "\n".join(lines) + "\n"


def log_estimate(rec: Recorder, est: Estimate, ground_truth: PoseSeries | None = None, n_sigma: float = N_SIGMA) -> dict[str, int]:
    """Log everything of one estimate: trajectory, pose, covariances, keyframes, particles, error/sigma scalars.

    Keyframes come from ``est.extras["keyframe_t"]`` with ``extras["keyframe_pose"]`` ((K, 3), as
    the smoothers return them; positions are interpolated on the trajectory without it). Particles
    come from ``extras["snapshots"]`` (the PF's list of dicts with ``t``, ``before`` and ``after``
    (P, 3) arrays: ``after`` is logged at ``/particles``, ``before`` at ``/particles_before``) or
    from ``extras["particle_t"]`` (S,) with ``extras["particles"]`` (S arrays (P, >= 2)). The
    contacts a smoother used (``extras["contacts"]``: dicts with ``t``, ``position``, ``normal``,
    ``direction_body``, ``keyframe``) go to ``/contacts`` at the estimated keyframe pose.

    Returns:
        Counts logged per kind (poses, ellipses, keyframes, particles, contacts, error, sigma).
    """
    counts = {"poses": int(len(est.t))}
    rec.log_trajectory(est.method, est.t, est.pose)
    counts["ellipses"] = rec.log_covariances(est.method, est.t, est.pose[:, :2], est.cov, n_sigma=n_sigma) if est.cov is not None else 0
    kf_t = est.extras.get("keyframe_t")
    counts["keyframes"] = 0
    if kf_t is not None:
        kt = np.asarray(kf_t, dtype=float).reshape(-1)
        kf_pose = est.extras.get("keyframe_pose")
        kf_pos = interpolate_poses(est.t, est.pose, kt) if kf_pose is None else np.asarray(kf_pose, dtype=float)
        counts["keyframes"] = rec.log_keyframes(est.method, kt, kf_pos[:, :2])
    particle_t = est.extras.get("particle_t")
    counts["particles"] = 0
    if particle_t is not None and "particles" in est.extras:
        counts["particles"] = rec.log_particles(est.method, np.asarray(particle_t, dtype=float).reshape(-1), est.extras["particles"])
    snaps = est.extras.get("snapshots")
    if isinstance(snaps, (list, tuple)) and snaps and isinstance(snaps[0], dict) and "t" in snaps[0]:
        for key, suffix in (("after", "particles"), ("before", "particles_before")):
            have = [sn for sn in snaps if sn.get(key) is not None]
            if have:
                n = rec.log_particles(est.method, np.array([sn["t"] for sn in have]), [sn[key] for sn in have], entity_suffix=suffix)
                counts["particles"] += n if key == "after" else 0
    used = est.extras.get("contacts")
    counts["contacts"] = 0
    if isinstance(used, (list, tuple)) and used and isinstance(used[0], dict) and {"t", "position"} <= set(used[0]):
        ct = np.array([c["t"] for c in used], dtype=float)
        cpos = np.array([c["position"] for c in used], dtype=float).reshape(-1, 2)
        kf_pose = est.extras.get("keyframe_pose")
        if kf_pose is not None and all("keyframe" in c for c in used):
            yaw = np.asarray(kf_pose, dtype=float)[[int(c["keyframe"]) for c in used], 2]
        else:
            yaw = interpolate_poses(est.t, est.pose, ct)[:, 2]
        body = np.array([c.get("direction_body", (np.nan, np.nan)) for c in used], dtype=float).reshape(-1, 2)
        force = rotate(yaw, body)
        normal = np.array([c["normal"] for c in used], dtype=float).reshape(-1, 2) if all("normal" in c for c in used) else None
        ok = np.all(np.isfinite(force), axis=1)
        counts["contacts"] = rec.log_contacts(ct[ok], cpos[ok], force[ok], None if normal is None else normal[ok],
                                              entity=f"{estimate_entity(est.method)}/contacts")
    counts.update(rec.log_error_and_sigma(est, ground_truth))
    return counts


def log_localization(
    path: "str | Path | Recorder | rr.RecordingStream | None",
    run: Run,
    esdf: ESDF,
    estimates: Sequence[Estimate] = (),
    contacts: Contacts | None = None,
    *,
    estimate: Estimate | None = None,
    connect: bool = False,
    url: str | None = None,
    contact_reference: str | None = None,
    bounds: tuple[float, float, float, float] | None = None,
    recording_id: str = "localization",
    doc_extra: str = "",
) -> dict[str, Any]:
    """Write a localization recording: doc, map, ground truth, every estimate, contacts, plots, blueprint.

    Args:
        path: an ``.rrd`` path (written and closed here), a :class:`Recorder` / stream (left open),
            or None with ``connect=True`` (stream to a running viewer only).
        run: the run (ground truth is drawn when present).
        esdf: the map's ESDF.
        estimates: one :class:`Estimate` per method.
        contacts: detected contacts (body frame) to draw at :data:`CONTACTS`, or None. A smoother's
            used contacts (``extras["contacts"]``) are drawn per method anyway.
        estimate: a single estimate (appended to ``estimates``; for ``graphbounce localize``).
        connect: also stream to a running viewer (``url``, default ``rerun+http://127.0.0.1:9876/proxy``).
        contact_reference: method whose trajectory places the contacts; default ground truth if known,
            else the last estimate.
        bounds: (xmin, ymin, xmax, ymax) region the map view shows first; default: the trajectories
            padded by 1.5 m, clipped to the map.
        recording_id: fixed recording id.

    Returns:
        Summary counts per method and contacts, and ``path`` (the file, if one was written).
    """
    estimates = list(estimates) + ([estimate] if estimate is not None else [])
    with _session(path, recording_id, connect, url, LOCALIZATION_APP_ID) as (rec, summary):
        methods = [e.method for e in estimates]
        if bounds is None:
            bounds = trajectory_bounds(esdf, [e.pose for e in estimates] + ([run.ground_truth.pose] if run.ground_truth is not None else []))
        rec.send_blueprint(localization_blueprint(methods, bounds))
        rec.log_doc(localization_doc(run, estimates, extra=doc_extra))
        rec.log_map(esdf)
        summary["methods"] = {}
        gt = run.ground_truth
        if gt is not None and len(gt):
            rec.log_ground_truth(gt.t, gt.pose)
            summary["ground_truth"] = len(gt)
        for est in estimates:
            summary["methods"][est.method] = log_estimate(rec, est, gt)
        if contacts is not None and len(contacts):
            if contact_reference is None and gt is not None and len(gt):
                t_ref, pose_ref = gt.t, gt.pose
            else:
                ref = next((e for e in estimates if e.method == contact_reference), estimates[-1] if estimates else None)
                if ref is None:
                    raise GraphBounceError("contacts need a reference trajectory: ground truth or an estimate")
                t_ref, pose_ref = ref.t, ref.pose
            pos, force, normal = contacts_in_map(contacts, t_ref, pose_ref, esdf)
            summary["contacts"] = rec.log_contacts(contacts.t, pos, force, normal)
        summary["messages"] = rec.messages
    return summary


def log_plan(
    path: "str | Path | Recorder | rr.RecordingStream | None",
    esdf: ESDF,
    plan_result: "PlanResult | PlanArrays | Sequence[PlanResult | PlanArrays]",
    *,
    roadmap: "Roadmap | None" = None,
    start: Sequence[float] | None = None,
    goal: Sequence[float] | None = None,
    label: str | None = None,
    connect: bool = False,
    url: str | None = None,
    recording_id: str = "plan",
    doc_extra: str = "",
) -> dict[str, Any]:
    """Write a plan recording: doc, map, roadmap (bounce and free samples), path, bounce nodes, predicted uncertainty.

    Args:
        path: an ``.rrd`` path (written and closed here), a :class:`Recorder` / stream (left open), or
            None with ``connect=True`` (stream to a running viewer at ``url``).
        plan_result: one plan, or a sequence of plans (e.g. several thresholds sharing a roadmap; the
            roadmap is logged with the first).
        start, goal: (x, y) map-frame markers (m).

    Returns:
        Per plan label: waypoints, bounces, samples; and ``path``.
    """
    plans = list(plan_result) if isinstance(plan_result, (list, tuple)) else [plan_result]
    with _session(path, recording_id, connect, url, PLAN_APP_ID) as (rec, summary):
        arrays = [plan_arrays(p, label if len(plans) == 1 else None, roadmap) for p in plans]
        pts = [a.path for a in arrays] + [a.samples for a in arrays]
        rec.send_blueprint(plan_blueprint(trajectory_bounds(esdf, pts, pad=1.0)))
        doc = [
            "# graphbounce plan recording",
            "",
            "* red dots: bounce samples (on obstacle surfaces, ESDF = 0); blue dots: free samples.",
            "* black line: planned path; large red dots: planned bounces (collisions), black arrows their contact normals;",
            f"  orange ellipses: predicted {N_SIGMA:g}-sigma position covariance after arriving at each waypoint (exact contour).",
            "* plot: predicted uncertainty per waypoint (time line `waypoint`).",
            "",
            "| plan | threshold (m) | waypoints | bounces | final uncertainty (m) |",
            "|---|---|---|---|---|",
        ]
        for a in arrays:
            fin = f"{a.uncertainty[-1]:.3f}" if a.uncertainty is not None and a.uncertainty.size else "-"
            thr = f"{a.threshold:.3f}" if a.threshold is not None else "-"
            status = "" if a.found else " (no path found)"
            doc.append(f"| {a.label}{status} | {thr} | {a.path.shape[0]} | {int(a.bounce.sum())} | {fin} |")
        if doc_extra:
            doc += ["", doc_extra]
        rec.log_doc("\n".join(doc) + "\n")
        rec.log_map(esdf)
        summary["plans"] = {}
        for i, a in enumerate(arrays):
            rec.log_plan(a, log_roadmap=(i == 0))
            summary["plans"][a.label] = {"found": a.found, "waypoints": int(a.path.shape[0]), "bounces": int(a.bounce.sum()),
                                         "samples": int(a.samples.shape[0])}
        _log_start_goal(rec, start, goal)
        summary["messages"] = rec.messages
    return summary


def _log_start_goal(rec: Recorder, start: Sequence[float] | None, goal: Sequence[float] | None) -> None:
    if start is not None:
        rec.log_static(f"{PLAN}/start", rr.Points2D([list(start)[:2]], colors=START_COLOR, radii=-6.0, labels=["start"], draw_order=_DRAW_POSE + 1))
    if goal is not None:
        rec.log_static(f"{PLAN}/goal", rr.Points2D([list(goal)[:2]], colors=GOAL_COLOR, radii=-6.0, labels=["goal"], draw_order=_DRAW_POSE + 1))


def log_navigation(
    path: "str | Path | Recorder | rr.RecordingStream | None",
    esdf: ESDF,
    *,
    run: Run | None = None,
    estimate: Estimate | None = None,
    plans: "Sequence[PlanResult | PlanArrays]" = (),
    plan_times: Sequence[float] | None = None,
    contacts: Contacts | None = None,
    start: Sequence[float] | None = None,
    goal: Sequence[float] | None = None,
    connect: bool = False,
    url: str | None = None,
    recording_id: str = "navigation",
    doc_extra: str = "",
) -> dict[str, Any]:
    """Write a closed-loop navigation recording: the driven run, the online estimate, every (re)plan and contacts.

    With ``plan_times`` (the stamp of each (re)plan) the plans go on the time line under
    :data:`ACTIVE_PLAN` (``/path``, ``/bounce_nodes``, ``/uncertainty``), so the cursor shows the plan
    in force; without, every plan is logged statically under ``world/plan/plan_{i}``. The roadmap
    of the first plan is logged once.

    Returns:
        Summary counts and ``path``.
    """
    with _session(path, recording_id, connect, url, NAVIGATION_APP_ID) as (rec, summary):
        methods = [estimate.method] if estimate is not None else []
        polys = [estimate.pose] if estimate is not None else []
        if run is not None and run.ground_truth is not None:
            polys.append(run.ground_truth.pose)
        rec.send_blueprint(localization_blueprint(methods, trajectory_bounds(esdf, polys + [plan_arrays(p).path for p in plans])))
        doc = ["# graphbounce navigation recording", "", "The robot drives the planned bounce path blind, bumps, smooths and replans.", ""]
        if estimate is not None:
            doc.append(f"* online estimate: **{estimate.method}** (colour rgb{method_color(estimate.method)}), {len(estimate.t)} poses")
        doc.append(f"* plans: {len(plans)}; the cursor shows the plan in force (black line, large red dots = planned bounces,")
        doc.append(f"  orange = predicted {N_SIGMA:g}-sigma ellipses); green: the ground truth driven; magenta: contacts")
        if doc_extra:
            doc += ["", doc_extra]
        rec.log_doc("\n".join(doc) + "\n")
        rec.log_map(esdf)
        gt = run.ground_truth if run is not None else None
        if gt is not None and len(gt):
            rec.log_ground_truth(gt.t, gt.pose)
            summary["ground_truth"] = len(gt)
        if estimate is not None:
            summary["estimate"] = log_estimate(rec, estimate, gt)
        arrays = [plan_arrays(p, f"plan_{i}") for i, p in enumerate(plans)]
        if plan_times is None:
            for i, a in enumerate(arrays):
                rec.log_plan(a, log_roadmap=(i == 0))
        elif arrays:
            pt = np.asarray(plan_times, dtype=float).reshape(-1)
            if pt.size != len(arrays):
                raise GraphBounceError(f"navigation: {len(arrays)} plans but {pt.size} plan times")
            rec.log_plan(empty_plan(arrays[0].samples, arrays[0].is_bounce), log_roadmap=True)
            summary["replans"] = rec.log_active_plans(pt, arrays)
        summary["plans"] = len(arrays)
        if contacts is not None and len(contacts):
            ref = (gt.t, gt.pose) if gt is not None and len(gt) else ((estimate.t, estimate.pose) if estimate is not None else None)
            if ref is None:
                raise GraphBounceError("navigation contacts need ground truth or an estimate to place them")
            pos, force, normal = contacts_in_map(contacts, ref[0], ref[1], esdf)
            summary["contacts"] = rec.log_contacts(contacts.t, pos, force, normal)
        _log_start_goal(rec, start, goal)
        summary["messages"] = rec.messages
    return summary

