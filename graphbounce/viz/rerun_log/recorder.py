"""The :class:`Recorder`: one ``rerun.RecordingStream`` with graphbounce's sinks, time line and archetypes.

A recorder has a fixed application and recording id, log time and log tick disabled, and the single
time line :data:`~graphbounce.viz.rerun_log.entities.TIMELINE` holding the run's own stamps, so the
same inputs give the same recording. Bulk data is sent column-wise (one ``send_columns`` per entity).
The class holds one method per kind of content (map, paths, poses, ellipses, contacts, particles,
keyframes, scalars, plans); it is one concept, hence one module even though it is long.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from graphbounce.core.esdf import ESDF
from graphbounce.core.geometry import semi_major_sigma, unit_rows
from graphbounce.errors import GraphBounceError
from graphbounce.estimate import Estimate
from graphbounce.run import PoseSeries
from graphbounce.viz.common import (
    BOUNCE_SAMPLE_COLOR,
    CONTACT_ARROW_M,
    CONTACT_COLOR,
    COVARIANCE_PERIOD_S,
    FORCE_COLOR,
    FREE_SAMPLE_COLOR,
    GROUND_TRUTH_COLOR,
    HEADING_LENGTH_M,
    MAX_PARTICLES,
    N_SIGMA,
    NORMAL_COLOR,
    PARTICLE_COLOR,
    PLAN_PATH_COLOR,
    PLAN_UNCERTAINTY_COLOR,
    RGB,
    PlanArrays,
    ellipse_polylines,
    esdf_raster,
    interpolate_positions,
    map_raster,
    method_color,
    plan_arrays,
    safe_name,
    subsample_times,
)
from graphbounce.viz.rerun_log.entities import (
    _DRAW_CONTACT,
    _DRAW_ELLIPSE,
    _DRAW_MAP,
    _DRAW_PATH,
    _DRAW_PLAN,
    _DRAW_POSE,
    _ELLIPSE_PT,
    _GT_LINE_PT,
    _LINE_PT,
    _PARTICLE_PT,
    _POSE_PT,
    _SAMPLE_PT,
    ACTIVE_PLAN,
    APP_ID,
    CONTACTS,
    DEFAULT_RECORDING_ID,
    DOC,
    ERROR_PLOTS,
    GROUND_TRUTH,
    MAP,
    MAP_ESDF,
    MAP_OCCUPANCY,
    PLAN,
    PLAN_PLOTS,
    ROADMAP_BOUNCE,
    ROADMAP_FREE,
    SIGMA_PLOTS,
    TIMELINE,
    WAYPOINT_TIMELINE,
    WORLD,
    estimate_entity,
)

if TYPE_CHECKING:
    from planner.api import PlanResult
    from planner.roadmap import Roadmap


class Recorder:
    """One rerun recording of graphbounce data (map frame, the run's own time line).

    Create with :meth:`to_file`, :meth:`open` or ``Recorder(stream=...)``; use as a context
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
    def open(cls, path: str | Path | None = None, *, connect: bool = False, url: str | None = None, **kwargs: Any) -> "Recorder":
        """A recorder writing to ``path`` (.rrd, via ``FILE.rrd.part``) and/or streaming to a running viewer.

        Args:
            path: the file, or None for no file.
            connect: stream to the viewer at ``url`` (default ``rerun+http://127.0.0.1:9876/proxy``);
                may be combined with ``path``.
            **kwargs: :class:`Recorder` arguments (``app_id``, ``recording_id``, ``time_kind``).
        """
        if path:
            return cls.to_file(path, connect_url=(url if url else True) if connect else False, **kwargs)
        r = cls(**kwargs)
        if connect:
            r.rec.connect_grpc(url)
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

    def log_error_and_sigma(self, est: Estimate, ground_truth: PoseSeries | None) -> dict[str, int]:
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

    def log_plan(self, plan: "PlanResult | PlanArrays", label: str | None = None, roadmap: "Roadmap | None" = None, log_roadmap: bool = True) -> PlanArrays:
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

