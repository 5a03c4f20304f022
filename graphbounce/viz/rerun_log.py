"""Rerun recordings of runs, estimates, contacts and plans (the only module that calls rerun).

A :class:`Recorder` wraps one ``rerun.RecordingStream`` with a fixed application and recording id,
log time and log tick disabled, and a single time line ``time`` holding the run's own stamps (as
durations in seconds, or as timestamps when the stamps look like Unix epoch seconds), so a
recording of the same inputs holds the same data every time; nothing in it depends on the wall
clock. Bulk data (trajectories, ellipses, scalars, particles) is sent column-wise with
``send_columns`` -- one call per entity, not one per sample (see ``scripts/bench_logging.py``).

Frames and display: everything spatial is in the ``map`` frame, metres, under :data:`WORLD`. Rerun's
2D view draws +y downwards (image convention), so :data:`WORLD` carries one static transform
``scale = (1, -1, 1)`` and the default blueprint views it from ``/``: on screen +x points right and
+y up, as on a map. The map raster is an ``Image`` placed by a ``Transform3D`` (translation = map
origin, rotation = origin yaw, scale = resolution), so a rotated map origin (e.g. stata_basement,
yaw 3.14) lands where the map frame says.

Entity layout (module constants; ``{m}`` is a method name such as ``batch``):

* :data:`DOC` -- markdown TextDocument describing the run and how to read the recording;
* :data:`MAP_OCCUPANCY` (static image), :data:`MAP_ESDF` (static, hidden by default);
* :data:`GROUND_TRUTH` ``/path`` (segments, accumulated up to the time cursor) and ``/pose``;
* ``world/estimates/{m}/path|pose|heading|covariance|keyframes|particles|particles_before`` and
  ``world/estimates/{m}/contacts/...`` (the contacts a smoother used, at its keyframe pose);
* :data:`CONTACTS` ``/points|force|normal`` (accumulated up to the time cursor);
* :data:`ROADMAP_BOUNCE`, :data:`ROADMAP_FREE` (static roadmap samples) and, per plan,
  ``world/plan/{label}/path|bounce_nodes|bounce_normals|uncertainty`` (static), ``world/plan/start|goal``;
* :data:`ACTIVE_PLAN` ``/path|bounce_nodes|uncertainty`` (navigation: the plan in force, on the time line);
* :data:`ERROR_PLOTS` ``/{m}`` (position error vs ground truth, m), :data:`SIGMA_PLOTS` ``/{m}``
  (1-sigma semi-major axis of the position covariance, m), :data:`PLAN_PLOTS` ``/{label}/after|
  before_contact|threshold`` (predicted uncertainty per waypoint on the sequence time line ``waypoint``).

Sinks: :meth:`Recorder.to_file` (``FILE.rrd``, written as ``FILE.rrd.part`` and renamed on close),
:meth:`Recorder.from_args` (rerun's ``--save``/``--rrd``, ``--connect [--url]``, ``--headless``),
or any ``RecordingStream`` (e.g. from ``rr.script_setup``). :class:`HeadlessViewer` drives the real
viewer offscreen (software Vulkan works) for screenshots and tests; :func:`open_viewer` opens a
file in a window or the web viewer.

Covariance ellipses are drawn exactly as closed polylines of :data:`ELLIPSE_VERTICES` points on the
``n_sigma`` contour (default :data:`N_SIGMA` = 1: semi-axes are the square roots of the covariance
eigenvalues, as in the paper, so the semi-major axis compares directly with the planner threshold).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from graphbounce.core.esdf import ESDF
from graphbounce.errors import GraphBounceError
from graphbounce.estimate import Estimate
from graphbounce.run import Contacts, Run
from graphbounce.viz.common import (  # re-exported: the rerun API names them too
    BOUNCE_SAMPLE_COLOR,
    CONTACT_ARROW_M,
    CONTACT_COLOR,
    COVARIANCE_PERIOD_S,
    ELLIPSE_VERTICES,
    FORCE_COLOR,
    FREE_SAMPLE_COLOR,
    GOAL_COLOR,
    GROUND_TRUTH_COLOR,
    HEADING_LENGTH_M,
    MAP_BAND,
    MAP_FREE,
    MAP_OCCUPIED,
    MAP_UNKNOWN,
    MAX_PARTICLES,
    METHOD_COLORS,
    N_SIGMA,
    NORMAL_COLOR,
    PARTICLE_COLOR,
    PLAN_PATH_COLOR,
    PLAN_UNCERTAINTY_COLOR,
    RGB,
    START_COLOR,
    PlanArrays,
    contacts_in_map,
    ellipse_polylines,
    esdf_raster,
    interpolate_poses,
    interpolate_positions,
    map_raster,
    method_color,
    plan_arrays,
    rotate,
    safe_name,
    semi_major_sigma,
    subsample_times,
    trajectory_bounds,
    unit_rows,
)

APP_ID = "graphbounce"
# one application id per kind of recording: rerun keeps one default blueprint per application, and
# a merged file (merge_recordings) holds localization, plan and navigation recordings side by side
LOCALIZATION_APP_ID = "graphbounce-localization"
PLAN_APP_ID = "graphbounce-plan"
NAVIGATION_APP_ID = "graphbounce-navigation"
DEFAULT_RECORDING_ID = "graphbounce"
TIMELINE = "time"

DOC = "readme"
WORLD = "world"
MAP = "world/map"
MAP_OCCUPANCY = "world/map/occupancy"
MAP_ESDF = "world/map/esdf"
GROUND_TRUTH = "world/ground_truth"
ESTIMATES = "world/estimates"
CONTACTS = "world/contacts"
PLAN = "world/plan"
ROADMAP_BOUNCE = "world/plan/roadmap/bounce"
ROADMAP_FREE = "world/plan/roadmap/free"
WAYPOINT_TIMELINE = "waypoint"
NAVIGATION = "world/navigation"
ACTIVE_PLAN = "world/navigation/active_plan"
PLOTS = "plots"
ERROR_PLOTS = "plots/error"
SIGMA_PLOTS = "plots/sigma"
PLAN_PLOTS = "plots/plan_uncertainty"
PARTICLE_WINDOW_S = 2.0  # particle snapshots stay visible this long after their stamp

# line/point sizes in UI points (negative radii mean UI points in rerun), readable at any zoom
_LINE_PT = -1.5
_GT_LINE_PT = -2.0
_POSE_PT = -5.0
_ELLIPSE_PT = -1.25
_SAMPLE_PT = -2.0
_PARTICLE_PT = -1.5

_DRAW_MAP = -20.0
_DRAW_PLAN = 10.0
_DRAW_PATH = 20.0
_DRAW_ELLIPSE = 30.0
_DRAW_CONTACT = 35.0
_DRAW_POSE = 40.0


def estimate_entity(method: str) -> str:
    """Entity path of one method's subtree, e.g. ``world/estimates/batch``."""
    return f"{ESTIMATES}/{safe_name(method)}"


class Recorder:
    """One rerun recording of graphbounce data (map frame, the run's own time line).

    Create with :meth:`to_file`, :meth:`from_args` or ``Recorder(stream=...)``; use as a context
    manager or call :meth:`close` to finish the file (a file sink writes to ``FILE.part`` and is
    renamed onto ``FILE`` on close, so a crash never leaves a truncated recording under the name).

    Args:
        stream: an existing ``rr.RecordingStream`` (e.g. from ``rr.script_setup``); default: a new
            stream with ``app_id`` / ``recording_id`` and no sink (add one with :meth:`to_file`).
        app_id: rerun application id.
        recording_id: fixed recording id (reproducible files; pass distinct ids to compare runs).
        time_kind: ``"duration"`` (stamps as seconds), ``"timestamp"`` (Unix epoch seconds) or
            ``"auto"``: timestamp when the first stamp logged is >= 1e9 s (ROS wall stamps), else duration.
    """

    def __init__(
        self,
        stream: rr.RecordingStream | None = None,
        *,
        app_id: str = APP_ID,
        recording_id: str = DEFAULT_RECORDING_ID,
        time_kind: str = "auto",
    ) -> None:
        if time_kind not in ("auto", "duration", "timestamp"):
            raise GraphBounceError(f"time_kind must be auto, duration or timestamp, got {time_kind!r}")
        # send_properties=False: the default properties hold the wall-clock start time
        self.rec = stream if stream is not None else rr.RecordingStream(app_id, recording_id=recording_id, send_properties=False)
        self.rec.set_log_time_enabled(False)
        self.rec.set_log_tick_enabled(False)
        self.time_kind = time_kind
        self._final: Path | None = None
        self._part: Path | None = None
        self._closed = False
        self.messages = 0  # send_columns / log calls made, for the logging benchmark
        self.sink_error: str | None = None
        self.log_static(WORLD, rr.Transform3D(scale=[1.0, -1.0, 1.0]))

    # --- sinks ---------------------------------------------------------------------------------
    @staticmethod
    def _file_paths(path: str | Path) -> tuple[Path, Path]:
        target = Path(path)
        if target.suffix != ".rrd":
            raise GraphBounceError(f"{target}: a rerun recording must end in .rrd")
        target.parent.mkdir(parents=True, exist_ok=True)
        return target, target.with_name(target.name + ".part")

    @classmethod
    def to_file(cls, path: str | Path, connect_url: str | None | bool = False, **kwargs: Any) -> "Recorder":
        """A recorder writing to ``path`` (.rrd), via ``path.part`` renamed on :meth:`close`.

        ``connect_url``: also stream to a running viewer (True or None: the default
        ``rerun+http://127.0.0.1:9876/proxy``; a string: that URL); False (default): file only.
        """
        target, part = cls._file_paths(path)
        r = cls(**kwargs)
        if connect_url is False:
            r.rec.save(str(part))
        else:
            # one stream teed into both sinks; what was logged before (the display transform) reaches both
            url = connect_url if isinstance(connect_url, str) else None
            r.rec.set_sinks(rr.FileSink(str(part)), rr.GrpcSink(url) if url else rr.GrpcSink())
        r._final, r._part = target, part
        return r

    @classmethod
    def from_args(cls, args: Any, **kwargs: Any) -> "Recorder | None":
        """A recorder for rerun's standard options on ``args``, or None when none asks for a recording.

        Reads (each optional): ``rrd`` or ``save`` (write FILE.rrd), ``connect`` (stream to a
        running viewer at ``url``, default ``rerun+http://127.0.0.1:9876/proxy``), ``spawn``
        (start a viewer) and ``headless`` (never spawn). ``--rrd`` and ``--connect`` may be combined.
        """
        path = getattr(args, "rrd", None) or getattr(args, "save", None)
        connect = bool(getattr(args, "connect", False))
        spawn = bool(getattr(args, "spawn", False)) and not bool(getattr(args, "headless", False))
        if not (path or connect or spawn):
            return None
        url = getattr(args, "url", None)
        if path:
            r = cls.to_file(path, connect_url=(url if url else True) if connect else False, **kwargs)
        else:
            r = cls(**kwargs)
            if connect:
                r.rec.connect_grpc(url)
        if spawn and not connect:
            r.rec.spawn()
        return r

    def close(self) -> Path | None:
        """Flush, disconnect and (for a file) rename ``FILE.part`` onto ``FILE``; returns the file or None."""
        if self._closed:
            return self._final
        self._closed = True
        try:
            self.rec.flush(timeout_sec=30.0)
        except RuntimeError as exc:  # a --connect sink whose viewer is not there; the file sink is unaffected
            self.sink_error = str(exc)
            print(f"graphbounce: rerun viewer not reachable ({exc}); recording only to file", file=sys.stderr)
        self.rec.disconnect()
        if self._part is not None and self._final is not None:
            os.replace(self._part, self._final)
        return self._final

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            self.close()
        else:
            self._closed = True
            self.rec.disconnect()
            if self._part is not None:
                self._part.unlink(missing_ok=True)

    # --- low level ---------------------------------------------------------------------------------
    def _time(self, t: np.ndarray) -> rr.TimeColumn:
        t = np.asarray(t, dtype=float).reshape(-1)
        if self.time_kind == "auto" and t.size:
            self.time_kind = "timestamp" if float(t[0]) >= 1e9 else "duration"
        if self.time_kind == "timestamp":
            return rr.TimeColumn(TIMELINE, timestamp=t)
        return rr.TimeColumn(TIMELINE, duration=t)

    def log_static(self, entity: str, *archetypes: Any) -> None:
        """Log archetypes statically (no time) at ``entity``."""
        self.rec.log(entity, *archetypes, static=True)
        self.messages += 1

    def send(self, entity: str, t: np.ndarray, columns: Any) -> None:
        """``send_columns`` one batch at ``entity`` on the ``time`` line (``t`` in s)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        if t.size == 0:
            return
        self.rec.send_columns(entity, indexes=[self._time(t)], columns=columns)
        self.messages += 1

    def set_time(self, t: float) -> None:
        """Set the stream's time cursor to stamp ``t`` (s) for later ``self.rec.log`` calls (per-message logging)."""
        self._time(np.array([t]))
        if self.time_kind == "timestamp":
            self.rec.set_time(TIMELINE, timestamp=float(t))
        else:
            self.rec.set_time(TIMELINE, duration=float(t))

    # --- content -----------------------------------------------------------------------------------
    def log_doc(self, markdown: str) -> None:
        """Log the recording's self-description (markdown) at :data:`DOC`."""
        self.log_static(DOC, rr.TextDocument(markdown, media_type=rr.MediaType.MARKDOWN))

    def log_map(self, esdf: ESDF, esdf_layer: bool = True) -> None:
        """Log the map (and optionally the ESDF) statically as images placed in map coordinates.

        The grid is placed by translation = map origin (x, y), rotation = origin yaw about z and
        scale = resolution, with grid row 0 (the bottom of the map) as image row 0, so image pixel
        (col, row) covers exactly the map-frame square of cell (row, col).
        """
        m = esdf.map
        placement = rr.Transform3D(
            translation=[float(m.origin[0]), float(m.origin[1]), 0.0],
            rotation_axis_angle=rr.RotationAxisAngle(axis=[0.0, 0.0, 1.0], radians=float(m.origin[2])),
            scale=[float(m.resolution), float(m.resolution), 1.0],
        )
        self.log_static(MAP, placement)
        self.log_static(MAP_OCCUPANCY, rr.Image(map_raster(esdf), draw_order=_DRAW_MAP, magnification_filter="Nearest"))
        if esdf_layer:
            self.log_static(MAP_ESDF, rr.Image(esdf_raster(esdf), draw_order=_DRAW_MAP + 1, opacity=0.6))

    def _path(self, entity: str, t: np.ndarray, pos: np.ndarray, color: RGB, radius: float) -> None:
        """Segments (p[k-1], p[k]) logged at t[k]: with the blueprint's cursor-relative range they accumulate into the path so far."""
        if pos.shape[0] < 2:
            return
        seg = np.stack([pos[:-1], pos[1:]], axis=1)
        self.log_static(entity, rr.LineStrips2D.from_fields(colors=[color], radii=[radius], draw_order=_DRAW_PATH))
        self.send(entity, t[1:], rr.LineStrips2D.columns(strips=seg))

    def log_ground_truth(self, t: np.ndarray, pose: np.ndarray) -> None:
        """Log the ground-truth path (``/path``) and pose (``/pose``, ``/heading``) over time (map frame, m, rad)."""
        t = np.asarray(t, dtype=float)
        pose = np.asarray(pose, dtype=float)
        self._path(f"{GROUND_TRUTH}/path", t, pose[:, :2], GROUND_TRUTH_COLOR, _GT_LINE_PT)
        self._pose(GROUND_TRUTH, t, pose, GROUND_TRUTH_COLOR, "ground truth")

    def log_trajectory(self, name: str, t: np.ndarray, pose: np.ndarray, color: RGB | None = None) -> None:
        """Log one method's trajectory: path segments and the current pose with heading (map frame).

        Args:
            name: method name (entity ``world/estimates/{name}``).
            t: (N,) stamps (s).
            pose: (N, 3) x, y (m), yaw (rad) -- or (N, 2) positions (no heading arrow).
        """
        t = np.asarray(t, dtype=float)
        pose = np.asarray(pose, dtype=float)
        c = color or method_color(name)
        self._path(f"{estimate_entity(name)}/path", t, pose[:, :2], c, _LINE_PT)
        self.log_current_pose(name, t, pose, c)

    def log_current_pose(self, name: str, t: np.ndarray, pose: np.ndarray, color: RGB | None = None) -> None:
        """Log the pose marker (``/pose``) and heading arrow (``/heading``) of method ``name`` at every stamp."""
        c = color or method_color(name)
        self._pose(estimate_entity(name), np.asarray(t, dtype=float), np.asarray(pose, dtype=float), c, name)

    def _pose(self, base: str, t: np.ndarray, pose: np.ndarray, color: RGB, label: str) -> None:
        n = t.size
        if n == 0:
            return
        self.log_static(f"{base}/pose", rr.Points2D.from_fields(colors=[color], radii=[_POSE_PT], draw_order=_DRAW_POSE, labels=[label], show_labels=False))
        self.send(f"{base}/pose", t, rr.Points2D.columns(positions=pose[:, :2]))
        if pose.shape[1] >= 3:
            vec = HEADING_LENGTH_M * np.stack([np.cos(pose[:, 2]), np.sin(pose[:, 2])], axis=-1)
            self.log_static(f"{base}/heading", rr.Arrows2D.from_fields(colors=[color], radii=[-1.5], draw_order=_DRAW_POSE))
            self.send(f"{base}/heading", t, rr.Arrows2D.columns(origins=pose[:, :2], vectors=vec))

    def log_covariances(
        self,
        name: str,
        t: np.ndarray,
        pos: np.ndarray,
        cov: np.ndarray,
        period_s: float = COVARIANCE_PERIOD_S,
        n_sigma: float = N_SIGMA,
        color: RGB | None = None,
    ) -> int:
        """Log position covariance ellipses of method ``name`` (exact polylines, map frame), one per ``period_s``.

        Args:
            t: (N,) stamps (s); pos: (N, 2) centres (m); cov: (N, 2, 2) map-frame covariances (m^2).
            period_s: keep the first ellipse in every bin of this length (0 keeps all).
            n_sigma: contour drawn (1 = semi-axes sqrt(eigenvalues)).

        Returns:
            The number of ellipses logged.
        """
        t = np.asarray(t, dtype=float)
        keep = subsample_times(t, period_s)
        if keep.size == 0:
            return 0
        cov = np.asarray(cov, dtype=float)
        ok = np.all(np.isfinite(cov[keep].reshape(keep.size, 4)), axis=1) & np.all(np.isfinite(pos[keep]), axis=1)
        keep = keep[ok]
        if keep.size == 0:
            return 0
        strips = ellipse_polylines(np.asarray(pos, dtype=float)[keep, :2], cov[keep], n_sigma)
        c = color or method_color(name)
        entity = f"{estimate_entity(name)}/covariance"
        self.log_static(entity, rr.LineStrips2D.from_fields(colors=[c], radii=[_ELLIPSE_PT], draw_order=_DRAW_ELLIPSE))
        self.send(entity, t[keep], rr.LineStrips2D.columns(strips=strips))
        return int(keep.size)

    def log_contacts(
        self, t: np.ndarray, pos: np.ndarray, force_dir_map: np.ndarray, esdf_normal: np.ndarray | None = None, entity: str = CONTACTS
    ) -> int:
        """Log contacts at their stamps: point, measured force direction and ESDF normal (map frame).

        Args:
            t: (K,) stamps (s).
            pos: (K, 2) where the contact happened (m).
            force_dir_map: (K, 2) measured force direction (map frame): the obstacle's outward normal as measured.
            esdf_normal: (K, 2) the map's outward normal at ``pos`` (ESDF normal field), or None.
            Both are drawn as arrows of :data:`CONTACT_ARROW_M` along their direction (normalised).

        Returns:
            The number of contacts logged.
        """
        t = np.asarray(t, dtype=float).reshape(-1)
        k = t.size
        if k == 0:
            return 0
        pos = np.asarray(pos, dtype=float).reshape(k, 2)
        force = unit_rows(np.asarray(force_dir_map, dtype=float).reshape(k, 2))
        self.log_static(f"{entity}/points", rr.Points2D.from_fields(colors=[CONTACT_COLOR], radii=[-4.0], draw_order=_DRAW_CONTACT))
        self.send(f"{entity}/points", t, rr.Points2D.columns(positions=pos))
        self.log_static(f"{entity}/force", rr.Arrows2D.from_fields(colors=[FORCE_COLOR], radii=[-1.5], draw_order=_DRAW_CONTACT))
        self.send(f"{entity}/force", t, rr.Arrows2D.columns(origins=pos, vectors=CONTACT_ARROW_M * force))
        if esdf_normal is not None:
            nrm = unit_rows(np.asarray(esdf_normal, dtype=float).reshape(k, 2))
            self.log_static(f"{entity}/normal", rr.Arrows2D.from_fields(colors=[NORMAL_COLOR], radii=[-1.0], draw_order=_DRAW_CONTACT))
            self.send(f"{entity}/normal", t, rr.Arrows2D.columns(origins=pos, vectors=CONTACT_ARROW_M * nrm))
        return k

    def log_particles(
        self,
        name: str,
        t: np.ndarray,
        particles: Sequence[np.ndarray] | np.ndarray,
        max_particles: int = MAX_PARTICLES,
        rng: np.random.Generator | int = 0,
        entity_suffix: str = "particles",
    ) -> int:
        """Log particle-filter snapshots, at most ``max_particles`` per snapshot (uniform subsample without replacement).

        Args:
            t: (S,) snapshot stamps (s).
            particles: S arrays (P_k, >= 2) of particle states (x, y [, yaw]) in the map frame (m).
            rng: generator or seed for the subsample (recordings stay reproducible).

        Returns:
            Total particles logged.
        """
        gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        t = np.asarray(t, dtype=float).reshape(-1)
        chunks = []
        lengths = []
        for snap in particles:
            p = np.asarray(snap, dtype=float).reshape(-1, np.asarray(snap).shape[-1])[:, :2]
            if p.shape[0] > max_particles:
                p = p[np.sort(gen.choice(p.shape[0], max_particles, replace=False))]
            chunks.append(p)
            lengths.append(p.shape[0])
        if len(chunks) != t.size:
            raise GraphBounceError(f"particles: {len(chunks)} snapshots but {t.size} stamps")
        if not chunks:
            return 0
        allp = np.concatenate(chunks, axis=0)
        entity = f"{estimate_entity(name)}/{entity_suffix}"
        color = PARTICLE_COLOR if entity_suffix == "particles" else (200, 170, 230)
        self.log_static(entity, rr.Points2D.from_fields(colors=[color], radii=[_PARTICLE_PT], draw_order=_DRAW_PLAN))
        self.send(entity, t, rr.Points2D.columns(positions=allp).partition(lengths))
        return int(allp.shape[0])

    def log_keyframes(self, name: str, t: np.ndarray, pos: np.ndarray, color: RGB | None = None) -> int:
        """Log keyframe positions (K, 2) of method ``name`` at their stamps (accumulated up to the cursor)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        k = t.size
        if k == 0:
            return 0
        c = color or method_color(name)
        entity = f"{estimate_entity(name)}/keyframes"
        self.log_static(entity, rr.Points2D.from_fields(colors=[c], radii=[-2.5], draw_order=_DRAW_POSE - 1))
        self.send(entity, t, rr.Points2D.columns(positions=np.asarray(pos, dtype=float).reshape(k, 2)))
        return k

    def log_scalars(self, entity: str, t: np.ndarray, values: np.ndarray, color: RGB, label: str) -> int:
        """Log one scalar series (e.g. ``plots/error/batch``) with its line style (static SeriesLines)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        v = np.asarray(values, dtype=float).reshape(-1)
        ok = np.isfinite(v)
        if not np.any(ok):
            return 0
        self.log_static(entity, rr.SeriesLines(colors=[color], names=[label], widths=[1.5]))
        self.send(entity, t[ok], rr.Scalars.columns(scalars=v[ok]))
        return int(ok.sum())

    def log_error_and_sigma(self, est: Estimate, ground_truth: Any | None) -> dict[str, int]:
        """Log the position error against ground truth and the 1-sigma semi-major uncertainty of ``est`` over time.

        Returns:
            {"error": samples logged, "sigma": samples logged}.
        """
        c = method_color(est.method)
        out = {"error": 0, "sigma": 0}
        if ground_truth is not None and len(ground_truth) > 0:
            ref, inside = interpolate_positions(ground_truth.t, ground_truth.pose[:, :2], est.t)
            err = np.where(inside, np.hypot(*(est.pose[:, :2] - ref).T), np.nan)
            out["error"] = self.log_scalars(f"{ERROR_PLOTS}/{safe_name(est.method)}", est.t, err, c, est.method)
        if est.cov is not None:
            out["sigma"] = self.log_scalars(f"{SIGMA_PLOTS}/{safe_name(est.method)}", est.t, semi_major_sigma(est.cov), c, est.method)
        return out

    def log_plan(self, plan: Any, label: str | None = None, roadmap: Any = None, log_roadmap: bool = True) -> PlanArrays:
        """Log a plan statically under ``world/plan/{label}``: path, bounce nodes (with contact normals), predicted uncertainty.

        The roadmap goes to :data:`ROADMAP_BOUNCE` / :data:`ROADMAP_FREE` (shared by all plans). The
        predicted uncertainty at each waypoint is drawn as the exact ``N_SIGMA`` ellipse of its
        predicted covariance (a circle of radius = predicted uncertainty when only that is known),
        and logged over the waypoint index (sequence time line ``waypoint``) at
        ``plots/plan_uncertainty/{label}/after`` and ``/before_contact``, with the threshold.
        A plan without waypoints (not found) logs only the roadmap.

        Args:
            plan: a planner result or :class:`PlanArrays` (see :func:`plan_arrays`).
            label: entity-safe name; default ``lambda_{threshold}``.
            roadmap: the roadmap, if not attached to the plan.
            log_roadmap: also log the roadmap samples (share one roadmap between plans by logging it once).
        """
        p = plan_arrays(plan, label, roadmap)
        base = f"{PLAN}/{p.label}"
        if log_roadmap and p.samples.shape[0]:
            b = p.samples[p.is_bounce]
            f = p.samples[~p.is_bounce]
            if b.shape[0]:
                self.log_static(ROADMAP_BOUNCE, rr.Points2D(b, colors=BOUNCE_SAMPLE_COLOR, radii=_SAMPLE_PT, draw_order=_DRAW_PLAN))
            if f.shape[0]:
                self.log_static(ROADMAP_FREE, rr.Points2D(f, colors=FREE_SAMPLE_COLOR, radii=_SAMPLE_PT, draw_order=_DRAW_PLAN))
        m = p.path.shape[0]
        if m == 0:
            return p
        self.log_static(f"{base}/path", rr.LineStrips2D([p.path], colors=PLAN_PATH_COLOR, radii=-2.0, draw_order=_DRAW_PATH + 1))
        bn = p.path[p.bounce]
        if bn.shape[0]:
            self.log_static(
                f"{base}/bounce_nodes",
                rr.Points2D(bn, colors=BOUNCE_SAMPLE_COLOR, radii=-5.0, labels=[f"bounce {i + 1}" for i in range(bn.shape[0])],
                            show_labels=False, draw_order=_DRAW_POSE),
            )
            if p.normals is not None:
                self.log_static(f"{base}/bounce_normals", rr.Arrows2D(origins=bn, vectors=CONTACT_ARROW_M * p.normals[p.bounce], colors=NORMAL_COLOR,
                                                                      radii=-1.0, draw_order=_DRAW_POSE))
        if p.covs is not None or p.uncertainty is not None:
            cov = p.covs if p.covs is not None else (p.uncertainty**2)[:, None, None] * np.eye(2)[None]
            rings = ellipse_polylines(p.path, cov, N_SIGMA, 48)
            labels = [f"{u:.3f} m" for u in (p.uncertainty if p.uncertainty is not None else semi_major_sigma(cov))]
            self.log_static(
                f"{base}/uncertainty",
                rr.LineStrips2D(rings, colors=PLAN_UNCERTAINTY_COLOR, radii=-1.0, labels=labels, show_labels=False, draw_order=_DRAW_ELLIPSE),
            )
        for series, values in (("after", p.uncertainty), ("before_contact", p.uncertainty_before)):
            if values is None:
                continue
            ent = f"{PLAN_PLOTS}/{p.label}/{series}"
            colour = (90, 200, 255) if series == "after" else PLAN_UNCERTAINTY_COLOR  # the plot background is dark
            self.log_static(ent, rr.SeriesLines(colors=[colour], names=[f"{p.label} {series}"]))
            self.rec.send_columns(ent, indexes=[rr.TimeColumn(WAYPOINT_TIMELINE, sequence=np.arange(m))], columns=rr.Scalars.columns(scalars=values))
            self.messages += 1
        if p.threshold is not None:
            ent = f"{PLAN_PLOTS}/{p.label}/threshold"
            self.log_static(ent, rr.SeriesLines(colors=[(200, 200, 200)], names=[f"{p.label} threshold"]))
            self.rec.send_columns(ent, indexes=[rr.TimeColumn(WAYPOINT_TIMELINE, sequence=[0, m - 1])],
                                  columns=rr.Scalars.columns(scalars=[p.threshold, p.threshold]))
            self.messages += 1
        return p

    def log_active_plans(self, t: np.ndarray, plans: Sequence[PlanArrays]) -> int:
        """Log (re)plans on the time line at :data:`ACTIVE_PLAN`: plan ``i`` is in force from ``t[i]`` (s).

        Each row holds that plan's path, bounce nodes and predicted-uncertainty ellipses (empty for a
        plan without waypoints, which clears the previous one). Returns the number of plans logged.
        """
        t = np.asarray(t, dtype=float).reshape(-1)
        if t.size != len(plans) or t.size == 0:
            return 0
        strips = [p.path for p in plans if p.path.shape[0]]
        self.log_static(f"{ACTIVE_PLAN}/path", rr.LineStrips2D.from_fields(colors=[PLAN_PATH_COLOR], radii=[-2.0], draw_order=_DRAW_PATH + 1))
        if strips:
            self.send(f"{ACTIVE_PLAN}/path", t, rr.LineStrips2D.columns(strips=strips).partition([1 if p.path.shape[0] else 0 for p in plans]))
        bn = [p.path[p.bounce] for p in plans]
        self.log_static(f"{ACTIVE_PLAN}/bounce_nodes", rr.Points2D.from_fields(colors=[BOUNCE_SAMPLE_COLOR], radii=[-5.0], draw_order=_DRAW_POSE))
        if sum(b.shape[0] for b in bn):
            self.send(f"{ACTIVE_PLAN}/bounce_nodes", t,
                      rr.Points2D.columns(positions=np.concatenate(bn, axis=0).reshape(-1, 2)).partition([b.shape[0] for b in bn]))
        rings = []
        for p in plans:
            if p.path.shape[0] and (p.covs is not None or p.uncertainty is not None):
                cov = p.covs if p.covs is not None else (p.uncertainty**2)[:, None, None] * np.eye(2)[None]
                rings.append(ellipse_polylines(p.path, cov, N_SIGMA, 48))
            else:
                rings.append(np.zeros((0, 48, 2)))
        self.log_static(f"{ACTIVE_PLAN}/uncertainty", rr.LineStrips2D.from_fields(colors=[PLAN_UNCERTAINTY_COLOR], radii=[-1.0], draw_order=_DRAW_ELLIPSE))
        if sum(r.shape[0] for r in rings):
            self.send(f"{ACTIVE_PLAN}/uncertainty", t,
                      rr.LineStrips2D.columns(strips=np.concatenate(rings, axis=0)).partition([r.shape[0] for r in rings]))
        return int(t.size)

    def send_blueprint(self, blueprint: rrb.Blueprint) -> None:
        """Make ``blueprint`` the recording's default layout."""
        self.rec.send_blueprint(blueprint, make_active=True, make_default=True)


# --- blueprints ------------------------------------------------------------------------------------


def _accumulate() -> rrb.VisibleTimeRanges:
    """Show everything logged from the start up to the time cursor (paths so far, contacts so far)."""
    return rrb.VisibleTimeRanges(
        [rrb.VisibleTimeRange(TIMELINE, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative())]
    )


def map_view(
    methods: Sequence[str] = (),
    bounds: tuple[float, float, float, float] | None = None,
    name: str = "map (metres, +y up)",
    show_esdf: bool = False,
) -> rrb.Spatial2DView:
    """The 2D map view: everything under :data:`WORLD`, paths and contacts accumulated up to the cursor.

    Args:
        methods: method names whose paths/keyframes accumulate (besides every name in METHOD_COLORS).
        bounds: (xmin, ymin, xmax, ymax) map-frame region to show first (m), or None for all.
        show_esdf: show the ESDF layer (hidden by default; toggle it in the blueprint panel).
    """
    acc = _accumulate()
    recent = rrb.VisibleTimeRanges(
        [rrb.VisibleTimeRange(TIMELINE, start=rrb.TimeRangeBoundary.cursor_relative(seconds=-PARTICLE_WINDOW_S),
                              end=rrb.TimeRangeBoundary.cursor_relative())]
    )
    overrides: dict[str, Any] = {f"{GROUND_TRUTH}/path": acc}
    for part in ("points", "force", "normal"):
        overrides[f"{CONTACTS}/{part}"] = acc
    # every known method too: rerun keeps one blueprint per application, shared by all its open recordings
    for m in dict.fromkeys([*methods, *METHOD_COLORS]):
        base = estimate_entity(m)
        overrides[f"{base}/path"] = acc
        overrides[f"{base}/keyframes"] = acc
        for part in ("points", "force", "normal"):
            overrides[f"{base}/contacts/{part}"] = acc
        overrides[f"{base}/particles"] = recent
        overrides[f"{base}/particles_before"] = recent
    overrides[MAP_ESDF] = rrb.EntityBehavior(visible=show_esdf)
    vb = None
    if bounds is not None:
        xmin, ymin, xmax, ymax = bounds
        vb = rrb.VisualBounds2D(x_range=[xmin, xmax], y_range=[-ymax, -ymin])  # view space has y flipped
    return rrb.Spatial2DView(origin="/", contents=[f"+ /{WORLD}/**"], name=name, overrides=overrides, visual_bounds=vb)


def localization_blueprint(methods: Sequence[str], bounds: tuple[float, float, float, float] | None = None, collapse_panels: bool = True) -> rrb.Blueprint:
    """Default layout: the map view left; error and uncertainty plots and the readme right."""
    right = rrb.Vertical(
        rrb.TimeSeriesView(origin=f"/{ERROR_PLOTS}", name="position error vs ground truth (m)"),
        rrb.TimeSeriesView(origin=f"/{SIGMA_PLOTS}", name="1-sigma semi-major uncertainty (m)"),
        rrb.TextDocumentView(origin=f"/{DOC}", name="readme"),
        row_shares=[1, 1, 1],
    )
    return rrb.Blueprint(rrb.Horizontal(map_view(methods, bounds), right, column_shares=[3, 2]), collapse_panels=collapse_panels)


def plan_blueprint(bounds: tuple[float, float, float, float] | None = None) -> rrb.Blueprint:
    """Layout for plan recordings: the map view and the predicted-uncertainty plot and readme."""
    right = rrb.Vertical(
        rrb.TimeSeriesView(origin=f"/{PLAN_PLOTS}", name="predicted uncertainty per waypoint (m)"),
        rrb.TextDocumentView(origin=f"/{DOC}", name="readme"),
    )
    return rrb.Blueprint(rrb.Horizontal(map_view((), bounds), right, column_shares=[3, 1]), collapse_panels=True)


# --- high-level helpers --------------------------------------------------------------------------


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
    rec = Recorder.from_args(SimpleNamespace(rrd=None if target is None else str(target), connect=connect, url=url),
                             recording_id=recording_id, app_id=app_id)
    assert rec is not None
    return rec, True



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


def _extras_snapshots(extras: dict[str, Any], names_t: Sequence[str], names_v: Sequence[str]) -> tuple[np.ndarray, Any] | None:
    t = next((extras[n] for n in names_t if n in extras), None)
    v = next((extras[n] for n in names_v if n in extras), None)
    if t is None or v is None:
        return None
    return np.asarray(t, dtype=float).reshape(-1), v


def log_estimate(rec: Recorder, est: Estimate, ground_truth: Any | None = None, n_sigma: float = N_SIGMA) -> dict[str, int]:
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
    kf = _extras_snapshots(est.extras, ["keyframe_t", "keyframe_times", "keyframe_stamps"], ["keyframes", "keyframe_pose", "keyframe_poses"])
    if kf is None and "keyframe_t" in est.extras:
        kt = np.asarray(est.extras["keyframe_t"], dtype=float)
        kf = (kt, interpolate_poses(est.t, est.pose, kt))
    counts["keyframes"] = rec.log_keyframes(est.method, kf[0], np.asarray(kf[1], dtype=float)[:, :2]) if kf is not None else 0
    pf = _extras_snapshots(est.extras, ["particle_t", "particles_t", "particle_times"], ["particles", "particle_snapshots"])
    counts["particles"] = rec.log_particles(est.method, pf[0], pf[1]) if pf is not None else 0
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
    plan_result: Any,
    *,
    roadmap: Any = None,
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
    plans: Sequence[Any] = (),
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
            rec.log_plan(PlanArrays(arrays[0].samples, arrays[0].is_bounce, np.zeros((0, 2)), np.zeros(0, bool)), log_roadmap=True)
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


# --- reading back & viewing ------------------------------------------------------------------------


def rrd_entities(path: str | Path) -> dict[str, dict[str, int]]:
    """Entities of an .rrd with, per component column, the number of rows (temporal + static) logged.

    Returns:
        {entity_path: {component: rows}}; raises GraphBounceError if the file is missing or unreadable.
    """
    p = Path(path)
    if not p.is_file():
        raise GraphBounceError(f"{p}: recording not found")
    from rerun.chunk import RrdReader

    try:
        chunks = RrdReader(p).store().stream().to_chunks()
    except Exception as exc:  # rerun raises its own error types
        raise GraphBounceError(f"{p}: cannot read rerun recording ({exc})") from exc
    out: dict[str, dict[str, int]] = {}
    for ch in chunks:
        batch = ch.to_record_batch()
        ent = out.setdefault(_chunk_entity(ch, batch), {})
        for field in batch.schema:
            meta = field.metadata or {}
            comp = meta.get(b"rerun:component")
            if comp is None:
                continue
            ent[comp.decode()] = ent.get(comp.decode(), 0) + batch.num_rows
    return out


def _chunk_entity(ch: Any, batch: Any) -> str:
    ent = getattr(ch, "entity_path", None)
    if ent is None:
        meta = batch.schema.metadata or {}
        ent = meta.get(b"rerun:entity_path", b"?").decode()
    return str(ent).lstrip("/")


def viewer_executable() -> Path:
    """The rerun viewer binary bundled with the rerun-sdk wheel (not the Python wrapper script on PATH)."""
    import rerun_cli

    exe = Path(rerun_cli.__file__).with_name("rerun")
    if not exe.is_file():
        raise GraphBounceError(f"rerun viewer binary not found at {exe} (is rerun-sdk installed?)")
    return exe


def open_viewer(path: str | Path, web: bool = False, web_port: int = 9090, extra_args: Sequence[str] = ()) -> int:
    """Open ``path`` (.rrd) in the bundled rerun viewer and wait until it exits; returns its exit code.

    The viewer's gRPC server is bound to 127.0.0.1 (rerun listens on all interfaces by default).
    With ``web`` the web viewer is served on http://127.0.0.1:``web_port`` instead of a native window.

    Raises:
        GraphBounceError: if the file is missing or is not an .rrd, or there is no display for a window.
    """
    import subprocess

    p = Path(path)
    if not p.is_file():
        raise GraphBounceError(f"{p}: recording not found (write one with --rrd FILE.rrd)")
    if p.suffix not in (".rrd", ".rbl"):
        raise GraphBounceError(f"{p}: not a rerun recording (expected a .rrd file)")
    exe = str(viewer_executable())
    if web:
        cmd = [exe, "--web-viewer", "--bind", "127.0.0.1", "--port", str(_free_port()), "--web-viewer-port", str(int(web_port)), *extra_args, str(p)]
        print(f"serving {p} at http://127.0.0.1:{int(web_port)} (Ctrl-C to stop)", file=sys.stderr)
    else:
        if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise GraphBounceError(
                "no display (DISPLAY/WAYLAND_DISPLAY unset) for the viewer window: use --web (browser), "
                "--screenshot PNG (headless) or --summary"
            )
        cmd = [exe, "--bind", "127.0.0.1", "--port", "auto", *extra_args, str(p)]
    try:
        return subprocess.call(cmd)
    except KeyboardInterrupt:
        return 130


def merge_recordings(paths: Sequence[str | Path], out: str | Path) -> Path:
    """Merge .rrd files (e.g. a localization, a plan and a navigation recording) into one file ``out``.

    Uses the bundled ``rerun rrd merge``; each recording keeps its id and its application's blueprint,
    and the viewer lists them side by side. Writes ``out.part`` and renames it on success.

    Raises:
        GraphBounceError: if an input is missing or the merge fails (with rerun's message).
    """
    import subprocess

    srcs = [Path(p) for p in paths]
    missing = [str(p) for p in srcs if not p.is_file()]
    if missing:
        raise GraphBounceError(f"cannot merge: recording(s) not found: {', '.join(missing)}")
    target = Path(out)
    if target.suffix != ".rrd":
        raise GraphBounceError(f"{target}: a rerun recording must end in .rrd")
    target.parent.mkdir(parents=True, exist_ok=True)
    part = target.with_name(target.name + ".part.rrd")
    res = subprocess.run([str(viewer_executable()), "rrd", "merge", "-o", str(part), *map(str, srcs)], capture_output=True, text=True)
    if res.returncode != 0 or not part.is_file():
        part.unlink(missing_ok=True)
        raise GraphBounceError(f"rerun rrd merge failed ({res.returncode}): {res.stderr.strip()[-500:]}")
    os.replace(part, target)
    return target


def headless_viewer_unavailable() -> str | None:
    """Why the headless viewer cannot run here, or None if it can.

    The native viewer needs a Vulkan loader (``libvulkan1``) and a Vulkan driver; without a GPU that
    is Mesa's software rasterizer lavapipe (``mesa-vulkan-drivers``). The GL path panics headless.
    """
    import ctypes.util
    import glob

    try:
        viewer_executable()
    except GraphBounceError as exc:
        return str(exc)
    if ctypes.util.find_library("vulkan") is None and not glob.glob("/usr/lib/*/libvulkan.so.1"):
        return "no Vulkan loader (install the Debian package libvulkan1)"
    icds = glob.glob("/usr/share/vulkan/icd.d/*.json") + glob.glob("/etc/vulkan/icd.d/*.json")
    if not icds and not os.environ.get("VK_ICD_FILENAMES") and not os.environ.get("VK_DRIVER_FILES"):
        return "no Vulkan driver (install the Debian package mesa-vulkan-drivers for the lavapipe software rasterizer)"
    return None


def _free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class HeadlessViewer:
    """The real rerun viewer, headless (offscreen, software Vulkan is fine), driven by ``ViewerClient``.

    Starts the bundled viewer binary directly (not the ``rerun`` wrapper script) in its own process
    group with its gRPC server bound to 127.0.0.1 on a free port, and ends it by that process group.

    Example::

        with HeadlessViewer(window_size=(1600, 900)) as v:
            v.open("run.rrd")
            v.set_time(1005.0)
            v.screenshot("map.png", view="map")

    Args:
        window_size: (width, height) of the offscreen window in logical points.
        timeout_s: how long to wait for start-up and for a recording to load.
        log_path: file receiving the viewer's stdout/stderr (default: a temporary file).
    """

    def __init__(self, window_size: tuple[int, int] = (1600, 900), timeout_s: float = 60.0, log_path: str | Path | None = None) -> None:
        self.window_size = window_size
        self.timeout_s = timeout_s
        self.log_path = Path(log_path) if log_path is not None else None
        self.port = 0
        self.proc: Any = None
        self.client: Any = None
        self.store_id: str | None = None
        self.started_at = 0.0

    def __enter__(self) -> "HeadlessViewer":
        self.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    def start(self) -> None:
        """Start the viewer and wait until its control API answers.

        Raises:
            GraphBounceError: if the viewer exits or does not answer within ``timeout_s`` (the message
                includes the tail of its log).
        """
        import subprocess
        import tempfile
        import time

        from rerun.experimental import ViewerClient

        reason = headless_viewer_unavailable()
        if reason:
            raise GraphBounceError(f"headless rerun viewer unavailable: {reason}")
        if self.log_path is None:
            fd, name = tempfile.mkstemp(prefix="rerun-viewer-", suffix=".log")
            os.close(fd)
            self.log_path = Path(name)
        self.port = _free_port()
        env = dict(os.environ, RERUN_APP_ONLY="true")
        if not env.get("XDG_RUNTIME_DIR"):
            env["XDG_RUNTIME_DIR"] = tempfile.mkdtemp(prefix="rerun-xdg-")
        w, h = self.window_size
        cmd = [str(viewer_executable()), "--headless", "--bind", "127.0.0.1", "--port", str(self.port), "--hide-welcome-screen",
               "--window-size", f"{w}x{h}"]
        with open(self.log_path, "wb") as log:
            self.proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env, start_new_session=True)
        deadline = time.monotonic() + self.timeout_s
        last: Exception | None = None
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise GraphBounceError(f"rerun viewer exited with code {self.proc.returncode}: {self.log_tail()}")
            try:
                client = ViewerClient.connect(f"rerun+http://127.0.0.1:{self.port}/proxy")
                client.get_state()
                self.client = client
                self.started_at = time.monotonic()
                return
            except Exception as exc:  # not listening yet
                last = exc
                time.sleep(0.25)
        self.stop()
        raise GraphBounceError(f"rerun viewer did not answer within {self.timeout_s:.0f} s ({last}): {self.log_tail()}")

    def log_tail(self, chars: int = 2000) -> str:
        """The last ``chars`` characters of the viewer's log."""
        if self.log_path is None or not self.log_path.is_file():
            return ""
        return self.log_path.read_bytes()[-chars:].decode(errors="replace")

    def open(self, path: str | Path) -> str:
        """Open a recording and wait until it has loaded (timelines present, nothing loading); returns its store id."""
        import time

        p = Path(path).resolve()
        if not p.is_file():
            raise GraphBounceError(f"{p}: recording not found")
        res = self.client.open(str(p))
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            st = self.client.get_state()
            rec = next((r for r in st.recordings if r.store_id in res.store_ids), None)
            if not st.loading and rec is not None and rec.timelines:
                self.store_id = rec.store_id
                return rec.store_id
            time.sleep(0.2)
        raise GraphBounceError(f"{p}: viewer did not finish loading within {self.timeout_s:.0f} s")

    def timeline(self, name: str = TIMELINE) -> Any:
        """The loaded recording's time line ``name`` (``ViewerClient`` Timeline: time_type, start, end in ns or steps)."""
        st = self.client.get_state()
        rec = next((r for r in st.recordings if r.store_id == self.store_id), None)
        tl = None if rec is None else next((x for x in rec.timelines if x.name == name), None)
        if tl is None:
            raise GraphBounceError(f"the recording has no time line {name!r}")
        return tl

    def set_time(self, t: float | str, timeline: str = TIMELINE, kind: str = "auto") -> None:
        """Put the time cursor on ``timeline`` and pause.

        Args:
            t: the stamp in seconds (the run's own), or ``"+S"``: S seconds after the time line's first stamp.
            kind: ``duration``, ``timestamp``, ``sequence`` or ``auto`` (the time line's own type).
        """
        relative = isinstance(t, str) and t.strip().startswith("+")
        value = float(str(t).strip().lstrip("+")) if isinstance(t, str) else float(t)
        if kind == "auto" or relative:
            tl = self.timeline(timeline)
            kind = tl.time_type if kind == "auto" else kind
            if relative:
                value += (tl.start or 0) / (1.0 if kind == "sequence" else 1e9)
        t = value
        if kind == "sequence":
            self.client.set_time(timeline, sequence=int(t), play_state="paused", recording=self.store_id)
        elif kind == "timestamp":
            self.client.set_time(timeline, timestamp=float(t), play_state="paused", recording=self.store_id)
        else:
            self.client.set_time(timeline, duration=float(t), play_state="paused", recording=self.store_id)

    def views(self) -> list[Any]:
        """The views of the current blueprint (``ViewerClient`` View records: view_id, view_class, name, reports)."""
        return list(self.client.get_state().views)

    def screenshot(self, path: str | Path, view: str | None = None) -> Path:
        """Save a PNG of the whole window, or of the first view whose name starts with ``view``.

        Raises:
            GraphBounceError: if no such view exists or the view reports an error.
        """
        out = Path(path).resolve()
        out.parent.mkdir(parents=True, exist_ok=True)
        view_id = None
        if view is not None:
            match = [v for v in self.views() if v.name.startswith(view)]
            if not match:
                raise GraphBounceError(f"no view named {view!r}; views: {[v.name for v in self.views()]}")
            errors = [r.summary for r in match[0].reports if r.severity == "error"]
            if errors:
                raise GraphBounceError(f"view {match[0].name!r} reports errors: {errors}")
            view_id = match[0].view_id
        self.client.save_screenshot(str(out), view_id=view_id)
        return out

    def stop(self) -> None:
        """End the viewer by its process group (SIGTERM, then SIGKILL after 10 s)."""
        import signal
        import subprocess

        self.client = None
        if self.proc is None:
            return
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGTERM)
                self.proc.wait(10)
            except ProcessLookupError:
                pass
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(10)
        self.proc = None


NOTIFICATIONS_S = 16.0  # the viewer's start-up notifications (top right) are gone this long after start


def screenshot_recording(
    rrd: str | Path,
    png: str | Path,
    t: float | str | None = None,
    view: str | None = None,
    window_size: tuple[int, int] = (1600, 900),
    settle_s: float | None = None,
    kind: str = "auto",
) -> Path:
    """Open ``rrd`` in a headless viewer, set the time (see :meth:`HeadlessViewer.set_time`), and save a PNG of the window or one view.

    Args:
        view: screenshot only the view whose name starts with this (e.g. ``"map"``), else the window.
        settle_s: wait this long after start-up before the screenshot; default: for the whole window
            until the start-up notifications, drawn over the top right, have faded
            (:data:`NOTIFICATIONS_S`), for a view none (the map view sits on the left).
    """
    import time

    with HeadlessViewer(window_size=window_size) as v:
        v.open(rrd)
        if t is not None:
            v.set_time(t, kind=kind)
        wait = (NOTIFICATIONS_S if view is None else 0.0) if settle_s is None else settle_s
        remaining = v.started_at + wait - time.monotonic()
        if remaining > 0:
            time.sleep(remaining)
        return v.screenshot(png, view=view)


__all__ = [
    "HeadlessViewer",
    "merge_recordings",
    "headless_viewer_unavailable",
    "screenshot_recording",
    "APP_ID",
    "CONTACTS",
    "DOC",
    "ERROR_PLOTS",
    "ESTIMATES",
    "GROUND_TRUTH",
    "MAP",
    "MAP_ESDF",
    "MAP_OCCUPANCY",
    "METHOD_COLORS",
    "N_SIGMA",
    "ACTIVE_PLAN",
    "PLAN",
    "PLOTS",
    "SIGMA_PLOTS",
    "TIMELINE",
    "WORLD",
    "PlanArrays",
    "Recorder",
    "contacts_in_map",
    "ellipse_polylines",
    "estimate_entity",
    "localization_blueprint",
    "log_estimate",
    "log_localization",
    "log_navigation",
    "log_plan",
    "map_view",
    "method_color",
    "open_viewer",
    "plan_arrays",
    "rrd_entities",
    "semi_major_sigma",
    "viewer_executable",
]

