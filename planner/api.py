"""Public API of the bounce planner: configuration, result, and a reusable planner object.

    from planner import BouncePlanner, PlannerConfig
    bp = BouncePlanner(esdf, PlannerConfig())          # roadmap built once per map
    res = bp.plan(start=(-5, 1), goal=(4, -3), threshold=0.2, start_cov=0.05**2 * np.eye(2))
    res.found, res.reason, res.waypoints[k].bounce, res.goal_uncertainty

All positions are in the ``map`` frame (m); covariances are 2x2 position covariances (m^2) in the
map frame (rotate a smoother's body-frame Pose2 marginal first). Uncertainty is the square root
of the largest eigenvalue (m). The roadmap (all edges checked) is built once per map and robot
radius and cached in memory and on disk (:mod:`planner.cache`); queries and replans only attach
the start and goal and search.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from graphbounce.core import checks
from graphbounce.core.esdf import ESDF
from graphbounce.core.noise import OdometryNoise
from graphbounce.core.types import FloatArray
from graphbounce.errors import ConfigError, QueryError
from planner.cache import Progress
from planner.roadmap import BOUNCE, Roadmap, RoadmapConfig, build_roadmap
from planner.outcome import SearchOutcome, empty_outcome
from planner.query import QueryGraph
from planner.rawgrid import DEFAULT_CONTACT_ZONE
from planner.search import search_alg1, search_bottleneck, search_pareto, shortest_outcome
from planner.uncertainty import cov_to_vec, process_var_per_metre, uncertainty, vec_to_cov

REASON_OK = "ok"
REASON_START_COLLISION = "start_in_collision"
REASON_GOAL_COLLISION = "goal_in_collision"
REASON_UNREACHABLE = "unreachable"
REASON_INFEASIBLE = "threshold_infeasible"
REASON_ALG1_PRUNED = "alg1_pruned_feasible"
REASON_NOT_FOUND = "not_found"


def _depth(d: float) -> str:
    """The ESDF value (m) at a point in collision, as a user reads it (no ``-inf`` where the field has no finite value)."""
    return f"ESDF {d:.3f} m" if np.isfinite(d) else "deep inside an obstacle or unknown space (no finite ESDF there)"


@dataclass(frozen=True)
class PlannerConfig:
    """Bounce-planner configuration (units in the attribute names' docs).

    Attributes:
        roadmap: sampling and pruning (:class:`~planner.roadmap.RoadmapConfig`).
        noise: odometry process noise, shared with the estimators (Eq. 6b's Q).
        speed: constant driving speed along edges (m/s).
        contact_sigma: contact-distance standard deviation (m); R = contact_sigma^2 in Eq. 7.
        max_labels: label-set bound per node of the Pareto search.
        dominance_rel_tol: relative covariance epsilon of the label dominance (0 = exact).
        search: ``"pareto"`` (default) or ``"alg1"``.
        use_heuristic: A* ordering (with the heuristic of ``geodesic_heuristic``) instead of plain best-first.
        start_contact_tolerance: a start this far inside the inflated obstacle (m) is still
            accepted as "at contact" (the robot just bounced); deeper is a collision.
        diagnose_failures: on failure, run the bottleneck (min-max uncertainty) search for the reason and the smallest feasible
            threshold (and return its path when it is feasible).
        geodesic_heuristic: A* heuristic = the exact shortest roadmap distance to the goal (one
            scipy Dijkstra per goal on the reversed roadmap, kept for replans to the same goal;
            admissible and consistent) instead of the Euclidean distance.
        diagnose_labels: label-set bound of that search (a full set takes a less uncertain candidate in place of its most similar label).
        band: largest batch width (m) of the label search: labels whose length + heuristic is
            within the width of the smallest are expanded together (0 = exact A* order; the result
            is at most the width longer, see :func:`planner.search.search_pareto`).
        band_rel: the batch width is ``min(band, band_rel * d)``, ``d`` the shortest roadmap
            distance from the start to the goal (m), so the bound is relative on short queries.
        bottleneck_band: uncertainty bucket (m) of the failure diagnosis, > 0: the reported smallest
            feasible threshold is at most this much above the search's exact value.
        progress: print progress lines on stderr for calls running longer than 2 s.
        cache: use the roadmap cache (memory and disk, :mod:`planner.cache`).
        raw_check: keep only edges that pass the exact clearance check on the raw occupancy grid
            (:mod:`planner.rawgrid`): at least the robot radius from every occupied square, except within
            ``contact_zone`` of an endpoint at contact, where at least the radius minus one cell. The roadmap's edges
            are filtered once when it is built (cached with it), the start's and goal's edges when they are attached,
            so the searches see only edges that pass. The ESDF edge checks alone cannot promise it: the interpolated
            field may exceed the true distance to the squares by more than ``edge_clearance``, by an amount that grows
            with the cell size. Every returned path is checked again; an edge failing there (not expected: the same
            test) is removed from the query graph and the search runs again.
        contact_zone: length (m) of the edge ends next to a contact where the raw check allows touching.
    """

    roadmap: RoadmapConfig = field(default_factory=RoadmapConfig)
    noise: OdometryNoise = field(default_factory=OdometryNoise)
    speed: float = 0.3
    contact_sigma: float = 0.02
    max_labels: int = 4
    dominance_rel_tol: float = 0.03
    search: str = "pareto"
    use_heuristic: bool = True
    start_contact_tolerance: float = 0.05
    diagnose_failures: bool = True
    geodesic_heuristic: bool = True
    diagnose_labels: int = 5
    band: float = 0.3
    band_rel: float = 0.005
    bottleneck_band: float = 0.001
    progress: bool = True
    cache: bool = True
    raw_check: bool = True
    contact_zone: float = DEFAULT_CONTACT_ZONE

    def __post_init__(self) -> None:
        checks.instance(self, "roadmap", RoadmapConfig)
        checks.instance(self, "noise", OdometryNoise)
        checks.integer(self, "max_labels", "diagnose_labels", minimum=1)
        checks.nonnegative(self, "dominance_rel_tol")
        checks.nonnegative(self, "start_contact_tolerance", unit="m")
        checks.flag(self, "use_heuristic", "diagnose_failures", "geodesic_heuristic", "raw_check")
        checks.nonnegative(self, "contact_zone", unit="m")
        self.validate()

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first out-of-range field."""
        if not (math.isfinite(self.speed) and self.speed > 0):
            raise ConfigError(f"PlannerConfig.speed must be > 0 m/s, got {self.speed}")
        if not (math.isfinite(self.contact_sigma) and self.contact_sigma > 0):
            raise ConfigError(f"PlannerConfig.contact_sigma must be > 0 m, got {self.contact_sigma}")
        if int(self.max_labels) < 1:
            raise ConfigError(f"PlannerConfig.max_labels must be >= 1, got {self.max_labels}")
        if not (math.isfinite(self.band) and self.band >= 0):
            raise ConfigError(f"PlannerConfig.band must be >= 0 m, got {self.band}")
        if not (math.isfinite(self.band_rel) and self.band_rel >= 0):
            raise ConfigError(f"PlannerConfig.band_rel must be >= 0, got {self.band_rel}")
        if not (math.isfinite(self.bottleneck_band) and self.bottleneck_band > 0):
            raise ConfigError(f"PlannerConfig.bottleneck_band must be > 0 m, got {self.bottleneck_band}")
        if self.search not in ("pareto", "alg1"):
            raise ConfigError(f"PlannerConfig.search must be 'pareto' or 'alg1', got {self.search!r}")
        self.roadmap.validate()


@dataclass(frozen=True)
class Waypoint:
    """One node of a plan.

    Attributes:
        x, y: map-frame position (m); at a bounce, the robot centre at contact.
        bounce: True if the robot drives into the obstacle here until contact.
        uncertainty: predicted uncertainty after arriving (and after the contact update) (m).
        uncertainty_before: predicted uncertainty on arrival, before any contact update (m).
        cov: (2, 2) predicted position covariance after arrival/update (m^2, map frame).
        normal: (2,) unit outward contact normal at a bounce (map frame), else None.
        approach: (2,) unit direction of the edge into a bounce (drive along it until contact), else None.
    """

    x: float
    y: float
    bounce: bool
    uncertainty: float
    uncertainty_before: float
    cov: np.ndarray
    normal: np.ndarray | None = None
    approach: np.ndarray | None = None


@dataclass
class PlanResult:
    """Result of one planning query.

    Attributes:
        found: whether a path under the threshold was found.
        reason: ``ok``, ``start_in_collision``, ``goal_in_collision``, ``unreachable``,
            ``threshold_infeasible``, (Alg. 1 only) ``alg1_pruned_feasible``, or ``not_found``
            (no diagnosis requested).
        message: human-readable explanation.
        min_feasible_threshold: smallest threshold (m) for which a path exists on this roadmap
            (known after a threshold failure; None otherwise).
        waypoints: start, intermediate nodes and goal.
        length: path length (m); bounces: number of bounce nodes.
        goal_uncertainty, max_uncertainty: predicted uncertainty at the goal / its maximum along
            the path before contact updates, including the start (m).
        plan_time_s: wall time of the query (s), excluding the roadmap build.
        threshold: the threshold (m); search: ``pareto`` or ``alg1``, or ``bottleneck`` when the
            Pareto search hit its label bound and the min-max-uncertainty path was returned.
        expansions, labels, evicted: search statistics (summed over the searches run, diagnosis included).
        repaired_edges: edges the raw-grid check removed from the query graph before the path passed it.
        roadmap: the roadmap used (samples, normals, kinds) for visualisation.
    """

    found: bool
    reason: str
    message: str
    threshold: float
    search: str
    waypoints: list[Waypoint] = field(default_factory=list)
    length: float = math.nan
    bounces: int = 0
    goal_uncertainty: float = math.nan
    max_uncertainty: float = math.nan
    plan_time_s: float = 0.0
    min_feasible_threshold: float | None = None
    expansions: int = 0
    labels: int = 0
    evicted: int = 0
    repaired_edges: int = 0
    roadmap: Roadmap | None = field(default=None, repr=False)

    def path_xy(self) -> np.ndarray:
        """(K, 2) waypoint positions (m)."""
        return np.array([[w.x, w.y] for w in self.waypoints]).reshape(-1, 2)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict with the CLI keys (``found``, ``reason``, ``length_m``, ``bounces``,
        ``goal_uncertainty_m``, ``max_uncertainty_m``, ``plan_time_s``, ``waypoints``) and extras."""

        def num(v: float | None) -> float | None:
            return None if v is None or not math.isfinite(v) else float(v)

        return {
            "found": self.found,
            "reason": self.reason,
            "message": self.message,
            "threshold_m": float(self.threshold),
            "search": self.search,
            "length_m": num(self.length),
            "bounces": int(self.bounces),
            "goal_uncertainty_m": num(self.goal_uncertainty),
            "max_uncertainty_m": num(self.max_uncertainty),
            "plan_time_s": float(self.plan_time_s),
            "min_feasible_threshold_m": num(self.min_feasible_threshold),
            "expansions": self.expansions,
            "labels": self.labels,
            "evicted_labels": self.evicted,
            "repaired_edges": self.repaired_edges,
            "waypoints": [
                {
                    "x": w.x,
                    "y": w.y,
                    "bounce": w.bounce,
                    "uncertainty_m": w.uncertainty,
                    "uncertainty_before_m": w.uncertainty_before,
                    "cov": w.cov.tolist(),
                    **({"normal": w.normal.tolist()} if w.normal is not None else {}),
                    **({"approach": w.approach.tolist()} if w.approach is not None else {}),
                }
                for w in self.waypoints
            ],
        }


class BouncePlanner:
    """Bounce planner bound to one map: builds the roadmap once, answers many queries.

    Args:
        esdf: the map's ESDF (with the robot radius).
        config: planner configuration.
        roadmap: an existing roadmap of the same ESDF to reuse (else built here).
    """

    def __init__(self, esdf: ESDF, config: PlannerConfig | None = None, roadmap: Roadmap | None = None) -> None:
        self.config = config or PlannerConfig()
        self.config.validate()
        self.esdf = esdf
        zone = self.config.contact_zone if self.config.raw_check else None
        if roadmap is not None and (roadmap.esdf is not esdf or roadmap.config != self.config.roadmap or roadmap.contact_zone != zone):
            raise ConfigError("BouncePlanner: the given roadmap was built on another ESDF, with another RoadmapConfig or another "
                              f"raw-grid contact zone (roadmap {roadmap.contact_zone}, planner {zone})")
        self.roadmap = roadmap or build_roadmap(esdf, self.config.roadmap, cache=self.config.cache, contact_zone=zone)
        q = np.asarray(self.config.noise.position_cov(1.0, 1.0 / self.config.speed), dtype=float)
        if q.shape != (2, 2) or not np.allclose(q, q[0, 0] * np.eye(2), rtol=1e-12, atol=0.0):
            raise ConfigError(f"BouncePlanner: the odometry position noise must be isotropic (a multiple of I), got {q.tolist()} per metre")
        self.q_per_m = process_var_per_metre(self.config.noise, self.config.speed)

    def query_graph(self, start: FloatArray, goal: FloatArray) -> QueryGraph:
        """The roadmap with ``start``/``goal`` attached (raises QueryError on non-finite points)."""
        s = np.asarray(start, dtype=float).reshape(2)
        g = np.asarray(goal, dtype=float).reshape(2)
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(g))):
            raise QueryError(f"plan: start {s.tolist()} and goal {g.tolist()} must be finite map-frame points (m)")
        clear = self.config.roadmap.edge_clearance
        ds = float(self.roadmap.values_at(s[None])[0])
        dg = float(self.roadmap.values_at(g[None])[0])
        graph = QueryGraph(self.roadmap, s, g, min(ds, clear), min(dg, clear))
        if not self.config.geodesic_heuristic:
            graph.use_euclidean_heuristic()
        return graph

    def plan(
        self,
        start: FloatArray,
        goal: FloatArray,
        threshold: float,
        start_cov: FloatArray | None = None,
        start_sigma: float | None = None,
        search: str | None = None,
        progress: Progress | None = None,
    ) -> PlanResult:
        """Plan from ``start`` to ``goal`` (map frame, m) keeping the uncertainty below ``threshold`` (m).

        Args:
            start, goal: (2,) map-frame points (m).
            threshold: uncertainty threshold (m); every edge ends with uncertainty < threshold.
            start_cov: (2, 2) start position covariance (m^2, map frame), e.g. the smoother's marginal.
            start_sigma: isotropic start sigma (m), used when ``start_cov`` is None (default 0.05).
            search: override ``config.search`` (``pareto`` or ``alg1``).
            progress: the stderr reporter to use (e.g. a command's, so its 2 s count from the command's start); default a
                new ``graphbounce plan`` reporter when ``config.progress``.

        Returns:
            A :class:`PlanResult` (``found`` False with a reason when no plan exists).

        Raises:
            QueryError: for non-finite inputs or a non-positive-definite start covariance.
        """
        t0 = time.perf_counter()
        cfg = self.config
        method = search or cfg.search
        if method not in ("pareto", "alg1"):
            raise ConfigError(f"plan: search must be 'pareto' or 'alg1', got {method!r}")
        if not (isinstance(threshold, (int, float)) and math.isfinite(threshold) and threshold > 0):
            raise QueryError(f"plan: threshold must be a positive number of metres, got {threshold!r}")
        if start_cov is None:
            sig = 0.05 if start_sigma is None else float(start_sigma)
            if not (math.isfinite(sig) and sig >= 0):
                raise QueryError(f"plan: start sigma must be >= 0 m, got {start_sigma!r}")
            start_cov = sig * sig * np.eye(2)
        P0 = np.asarray(start_cov, dtype=float)
        if P0.shape != (2, 2) or not np.all(np.isfinite(P0)) or np.linalg.eigvalsh(0.5 * (P0 + P0.T)).min() < -1e-12:
            raise QueryError(f"plan: start covariance must be a finite 2x2 PSD matrix (m^2), got {P0.tolist()}")
        c0 = cov_to_vec(P0)
        res = PlanResult(found=False, reason="", message="", threshold=float(threshold), search=method, roadmap=self.roadmap)
        s = np.asarray(start, dtype=float).reshape(2)
        g = np.asarray(goal, dtype=float).reshape(2)
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(g))):
            raise QueryError(f"plan: start {s.tolist()} and goal {g.tolist()} must be finite map-frame points (m)")
        ds = float(self.roadmap.values_at(s[None])[0])
        dg = float(self.roadmap.values_at(g[None])[0])
        if ds < -cfg.start_contact_tolerance:
            res.reason = REASON_START_COLLISION
            res.message = f"start ({s[0]:.3f}, {s[1]:.3f}) is in collision: {_depth(ds)} (robot radius {self.esdf.robot_radius} m)"
        elif dg <= 0.0:
            res.reason = REASON_GOAL_COLLISION
            res.message = f"goal ({g[0]:.3f}, {g[1]:.3f}) is in collision: {_depth(dg)} (robot radius {self.esdf.robot_radius} m)"
        if res.reason:
            res.plan_time_s = time.perf_counter() - t0
            return res
        if progress is None and cfg.progress:
            progress = Progress("graphbounce plan")
        graph = self.query_graph(s, g)
        out, bn = self._search(graph, c0, float(threshold), method, progress)
        while True:
            res.expansions += out.expansions + (bn.expansions if bn else 0)
            res.labels += out.labels + (bn.labels if bn else 0)
            res.evicted += out.evicted + (bn.evicted if bn else 0)
            path = out if out.found else bn
            bad = self._unsafe_edges(graph, path.nodes) if path is not None and path.found else []
            if not bad:
                break
            self._drop(graph, bad)
            res.repaired_edges += len(bad)
            if out.found:
                out, bn = self._search(graph, c0, float(threshold), method, progress)
            else:  # no plan on the larger graph, none on this one: only the diagnosis reruns
                out, bn = empty_outcome(0, 0), self._bottleneck(graph, c0, progress)
        if not out.found and bn is None and method != "alg1" and not math.isfinite(graph.heuristic()[graph.start]):
            res.reason = REASON_UNREACHABLE
            res.message = "goal unreachable from start on the roadmap (no collision-free path)"
            res.plan_time_s = time.perf_counter() - t0
            return res
        if out.found:
            self._fill(res, graph, out)
            res.reason = REASON_OK
            res.message = f"path of {res.length:.2f} m with {res.bounces} bounce(s), goal uncertainty {res.goal_uncertainty:.3f} m < {threshold} m"
        elif bn is not None:
            if not bn.found:
                res.reason = REASON_UNREACHABLE
                res.message = "goal unreachable from start on the roadmap (no collision-free path)"
            else:
                res.min_feasible_threshold = bn.bottleneck
                if bn.bottleneck < threshold and method != "alg1":
                    # the label bound cut the length search; the bottleneck path is feasible
                    self._fill(res, graph, bn)
                    res.search = "bottleneck"
                    res.reason = REASON_OK
                    res.message = (f"path of {res.length:.2f} m with {res.bounces} bounce(s) from the min-max-uncertainty search "
                                   f"(the length search hit its label bound; this path need not be the shortest)")
                elif bn.bottleneck < threshold:
                    res.reason = REASON_ALG1_PRUNED
                    res.message = (f"Alg. 1 pruned every path under {threshold} m (one uncertainty per node), but a path exists for "
                                   f"thresholds above {bn.bottleneck:.4f} m: use the Pareto search")
                else:
                    res.reason = REASON_INFEASIBLE
                    res.message = f"threshold {threshold} m infeasible: the smallest feasible threshold is just above {bn.bottleneck:.4f} m"
        else:
            res.reason = REASON_NOT_FOUND
            res.message = f"no path under {threshold} m found by {method} (failure diagnosis disabled)"
        res.plan_time_s = time.perf_counter() - t0
        if progress is not None:
            progress.done(f"{res.reason} after {res.expansions} expansions")
        return res

    def _search(self, graph: QueryGraph, c0: np.ndarray, threshold: float, method: str,
                progress: Progress | None) -> tuple[SearchOutcome, SearchOutcome | None]:
        """The plan's searches on ``graph``: the plan's outcome, and the failure diagnosis's when it failed and
        diagnosis is on (None otherwise, or when the goal is unreachable)."""
        cfg = self.config
        if method == "alg1":
            out = search_alg1(graph, c0, threshold, self.q_per_m, cfg.contact_sigma, cfg.use_heuristic)
        else:
            # exact shortcut: if the unconstrained shortest path already satisfies the threshold it
            # is the shortest feasible path (its uncertainty is checked with the same rule)
            out = shortest_outcome(graph, c0, self.q_per_m, cfg.contact_sigma)
            if not out.found:
                return out, None
            u_edge_ends = uncertainty(out.cov_pre[1:])
            if not (u_edge_ends.size and u_edge_ends.max() < threshold):
                n0 = out.expansions
                out = search_pareto(graph, c0, threshold, self.q_per_m, cfg.contact_sigma, cfg.max_labels, cfg.use_heuristic,
                                    rel_tol=cfg.dominance_rel_tol, band=min(cfg.band, cfg.band_rel * out.length), progress=progress)
                out.expansions += n0
        bn = self._bottleneck(graph, c0, progress) if not out.found and cfg.diagnose_failures else None
        return out, bn

    def _unsafe_edges(self, graph: QueryGraph, nodes: list[int]) -> list[tuple[int, int]]:
        """Edges of the node path that fail the exact raw-grid clearance check (:mod:`planner.rawgrid`); [] when
        ``raw_check`` is off. Endpoints at contact: bounce samples, and a start or goal whose ESDF is below the
        edge clearance (its cone base)."""
        cfg = self.config
        if not cfg.raw_check:
            return []
        clear = cfg.roadmap.edge_clearance
        contact = graph.is_bounce.copy()
        contact[graph.start] |= graph.start_base < clear
        contact[graph.goal] |= graph.goal_base < clear
        ok = self.roadmap.raw_clearance().path_clear(graph.points[nodes], contact[nodes], self.esdf.robot_radius, cfg.contact_zone)
        return [(u, v) for u, v, good in zip(nodes[:-1], nodes[1:], ok) if not good]

    def _drop(self, graph: QueryGraph, edges: list[tuple[int, int]]) -> None:
        """Remove ``edges`` from the query graph (its distances to the goal recomputed; the Euclidean ordering kept when
        the geodesic heuristic is off)."""
        graph.drop_edges(edges)

    def _bottleneck(self, graph: QueryGraph, c0: np.ndarray, progress: Progress | None) -> SearchOutcome:
        """Min-max-uncertainty search from the start (failure diagnosis): one streaming search, no caps or restarts."""
        cfg = self.config
        return search_bottleneck(graph, c0, self.q_per_m, cfg.contact_sigma, cfg.diagnose_labels, rel_tol=cfg.dominance_rel_tol,
                                 band=cfg.bottleneck_band, progress=progress)

    def shortest_path(self, start: FloatArray, goal: FloatArray) -> PlanResult:
        """Plain shortest path on the same roadmap (no uncertainty constraint): the length lower bound.

        Uncertainties are still predicted (from a 0.05 m start sigma) but not constrained. With ``raw_check`` the
        path's edges pass the raw-grid check (failing edges are removed and the path recomputed).
        """
        t0 = time.perf_counter()
        graph = self.query_graph(start, goal)
        c0 = cov_to_vec(0.05**2 * np.eye(2))
        repaired = 0
        while True:
            out = shortest_outcome(graph, c0, self.q_per_m, self.config.contact_sigma)
            bad = self._unsafe_edges(graph, out.nodes) if out.found else []
            if not bad:
                break
            self._drop(graph, bad)
            repaired += len(bad)
        res = PlanResult(repaired_edges=repaired, found=out.found, reason=REASON_OK if out.found else REASON_UNREACHABLE, message="", threshold=math.inf,
                         search="shortest", roadmap=self.roadmap, expansions=out.expansions, labels=out.labels)
        if out.found:
            self._fill(res, graph, out)
        res.plan_time_s = time.perf_counter() - t0
        return res

    def _fill(self, res: PlanResult, graph: QueryGraph, out: SearchOutcome) -> None:
        pts = graph.points[out.nodes]
        u_pre = uncertainty(out.cov_pre)
        u_post = uncertainty(out.cov_post)
        wps = []
        for k, node in enumerate(out.nodes):
            b = bool(graph.is_bounce[node])
            appr = None
            if b and k > 0:
                d = pts[k] - pts[k - 1]
                appr = d / max(float(np.hypot(d[0], d[1])), 1e-12)
            wps.append(Waypoint(x=float(pts[k, 0]), y=float(pts[k, 1]), bounce=b, uncertainty=float(u_post[k]),
                                uncertainty_before=float(u_pre[k]), cov=vec_to_cov(out.cov_post[k]),
                                normal=graph.normals[node].copy() if b else None, approach=appr))
        res.found = True
        res.waypoints = wps
        res.length = out.length
        res.bounces = int(sum(w.bounce for w in wps))
        res.goal_uncertainty = float(u_post[-1])
        res.max_uncertainty = float(u_pre.max())


def plan(
    esdf: ESDF,
    start: FloatArray,
    goal: FloatArray,
    threshold: float,
    start_cov: FloatArray | None = None,
    config: PlannerConfig | None = None,
) -> PlanResult:
    """One-shot convenience: build the roadmap and plan (use :class:`BouncePlanner` to replan)."""
    return BouncePlanner(esdf, config).plan(start, goal, threshold, start_cov=start_cov)


__all__ = ["BOUNCE", "BouncePlanner", "PlanResult", "PlannerConfig", "RoadmapConfig", "Waypoint", "plan"]
