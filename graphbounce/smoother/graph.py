"""The keyframe graph both smoothers share: what entered the graph, and the one place that builds its factors.

Variables: ``Pose2`` keyframes ``X(k)`` in ``map`` and, with odometry calibration, the calibration
vector ``C(0)``. Factors: a prior on ``X(0)`` (and one on ``C(0)``); an odometry between factor
per consecutive keyframe pair (the preintegrated delta and its covariance components, scaled by
the running odometry variance scales); a contact-distance and a contact-normal factor per contact
(robust noise); one-sided free-space factors on keyframes known to be in free space.

:class:`KeyframeGraph` holds the bookkeeping (keyframe stamps, odometry poses and initial values,
betweens, contacts accepted and rejected, free-space observations, the variance scales) and the
factor builders; :class:`~graphbounce.smoother.online.OnlineSmoother` appends to it as messages
arrive and feeds the factors it builds to iSAM2 / the fixed-lag smoother;
:func:`~graphbounce.smoother.batch.batch_solve` rebuilds the whole graph from it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gtsam
import numpy as np

from factors.gtsam_factors import calibrated_between_factor, calibrated_between_linear, calibrated_between_linear_many, contact_distance_factor, contact_normal_factor, free_space_factor, robust_noise
from graphbounce.core.esdf import ESDF
from graphbounce.core.geometry import rot2
from graphbounce.core.types import FloatArray
from graphbounce.smoother.config import SmootherConfig
from graphbounce.smoother.faces import Face, contact_face, same_patch, shared_face_sigma
from graphbounce.smoother.hypotheses import Hypothesis
from graphbounce.smoother.preintegration import N_CALIB, corrected_delta

X = gtsam.symbol_shorthand.X
C = gtsam.symbol_shorthand.C  # C(0): odometry calibration vector
DEFAULT_INITIAL_COV = np.diag([0.02**2, 0.02**2, 0.01**2])


def body_to_map_cov(cov3: FloatArray, theta: float) -> FloatArray:
    """Rotate a Pose2 marginal's (body-frame) 2x2 position block into the map frame (m^2)."""
    r = rot2(theta)
    return r @ np.asarray(cov3)[:2, :2] @ r.T


def pose_array(p: gtsam.Pose2) -> np.ndarray:
    """(3,) x (m), y (m), yaw (rad) of a gtsam Pose2."""
    return np.array([p.x(), p.y(), p.theta()])


def keyframe_poses(values: gtsam.Values, ks: FloatArray) -> np.ndarray:
    """(len(ks), 3) x (m), y (m), yaw (rad) of the keyframes ``X(k)`` for ``k`` in ``ks`` (int array)
    in ``values``: one native extraction of every Pose2 (``gtsam.utilities.extractPose2``, the same
    numbers as :func:`pose_array` of each) when the poses of ``values`` are keyframes ``X(k0..k1)``
    without a gap (a whole graph or a window of it), else one read per keyframe."""
    ks = np.asarray(ks, dtype=int).reshape(-1)
    if ks.size == 0:
        return np.zeros((0, 3))
    rows = np.asarray(gtsam.utilities.extractPose2(values), float).reshape(-1, 3)
    m = rows.shape[0]
    keys = values.keys()  # sorted: the C(0) vector (if any) before the X(k) poses
    if m and len(keys) >= m:
        first, last = gtsam.Symbol(keys[-m]), gtsam.Symbol(keys[-1])
        k0 = int(first.index())
        if chr(first.chr()) == "x" and chr(last.chr()) == "x" and int(last.index()) == k0 + m - 1 and ks.min() >= k0 and ks.max() < k0 + m:
            return rows[ks - k0]
    return np.array([pose_array(values.atPose2(X(int(k)))) for k in ks]).reshape(-1, 3)


@dataclass
class ContactRecord:
    """A contact that entered the graph.

    Attributes:
        t: contact stamp (s); k: keyframe index; direction: (2,) base_link force direction.
        hypotheses: candidate poses found at insertion (best first); empty if not searched.
        predicted: (3,) predicted pose at insertion (map).
        normal_sigma: the contact's normal-factor sigma (rad), or None for ``contact_normal_sigma``;
            with ``face_shared_normal`` the share of its face's joint information (see ``faces``).
        face: the map face it touched (None: not found or face sharing off).
        own_sigma: its own normal sigma before face sharing (rad; None: face sharing off).
    """

    t: float
    k: int
    direction: np.ndarray
    hypotheses: list[Hypothesis] = field(default_factory=list)
    predicted: np.ndarray | None = None
    normal_sigma: float | None = None
    face: Face | None = None
    own_sigma: float | None = None


@dataclass(frozen=True)
class Between:
    """An odometry between factor's data: keyframes i -> j, preintegrated delta (3,), calibration
    Jacobian (3, 4) and the covariance components (translation, heading, impact; 3x3 each)."""

    i: int
    j: int
    delta: np.ndarray
    jac: np.ndarray
    cov_t: np.ndarray
    cov_y: np.ndarray
    cov_i: np.ndarray

    def cov(self, scale_t: float = 1.0, scale_y: float = 1.0) -> np.ndarray:
        """(3, 3) covariance with the odometry noise variance scales applied (m^2, rad^2)."""
        return scale_t * self.cov_t + scale_y * self.cov_y + self.cov_i + np.eye(3) * 1e-10


@dataclass
class RejectedContact:
    """A contact that did not enter the graph: stamp (s), best hypothesis cost (nan if not searched),
    keyframe (-1 if none), base_link direction (2,), and the reason ("before_odometry",
    "bad_direction", "no_approach", "gate", "unmatched", "outlier": dropped by a rescue's batch solve), and its own normal sigma (rad; None: ``contact_normal_sigma``)."""

    t: float
    cost: float
    k: int
    direction: np.ndarray
    reason: str
    normal_sigma: float | None = None


@dataclass(frozen=True)
class FactorTag:
    """What a factor of a :meth:`KeyframeGraph.build` graph is: its index in the graph, its kind
    ("between", "contact_d" or "contact_n") and the item it came from (between or contact index)."""

    index: int
    kind: str
    item: int


class FreeSpaceBlock:
    """The free-space factors of a built graph evaluated together: one vectorised ESDF lookup for
    all their poses instead of a Python callback each (the same error and linearization as
    :meth:`KeyframeGraph.free_space_factor`'s ``CustomFactor``: one-sided ``e = ESDF - margin < 0``,
    sigma ``free_space_sigma``, Gaussian).

    Args:
        esdf: the map's ESDF; sigma: the factors' sigma (m).
        index: (n,) their positions in the graph; keys: (n,) their Pose2 keys; margins: (n,) m.
    """

    def __init__(self, esdf: ESDF, sigma: float, index: list[int], keys: list[int], margins: list[float]) -> None:
        self.esdf = esdf
        self.sigma = float(sigma)
        self.index = list(index)
        self.keys = list(keys)
        self.frames = np.array([gtsam.Symbol(k).index() for k in self.keys], dtype=int)  # k of each X(k)
        self.margins = np.asarray(margins, float)

    def _eval(self, values: gtsam.Values) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Active mask (n,), whitened residual (n,) and whitened Jacobian rows (n, 3) at ``values``."""
        p = keyframe_poses(values, self.frames)
        d, grad = self.esdf.query(p[:, :2])
        active = d < self.margins
        c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
        a = np.stack([grad[:, 0] * c + grad[:, 1] * s, -grad[:, 0] * s + grad[:, 1] * c, np.zeros(len(p))], axis=1)
        return active, np.where(active, d - self.margins, 0.0) / self.sigma, a / self.sigma

    def error(self, values: gtsam.Values) -> float:
        """Their total error ``0.5 sum (e / sigma)^2`` at ``values``."""
        if not self.keys:
            return 0.0
        _, r, _ = self._eval(values)
        return float(0.5 * r @ r)

    def linearize(self, values: gtsam.Values) -> list[gtsam.JacobianFactor]:
        """The linearizations at ``values`` of the active ones (an inactive one's is zero)."""
        if not self.keys:
            return []
        active, r, a = self._eval(values)
        unit = gtsam.noiseModel.Unit.Create(1)
        return [gtsam.JacobianFactor(self.keys[i], a[i : i + 1], np.array([-r[i]]), unit) for i in np.nonzero(active)[0]]


class KeyframeGraph:
    """Keyframes, odometry betweens, contacts and free-space observations of one run, and the factor builders.

    Args:
        esdf: the map's ESDF (contact and free-space factors).
        config: :class:`SmootherConfig` (noise sigmas, robust kernel, calibration prior).
        initial_pose: (3,) start pose in ``map`` (x, y, yaw).
        initial_cov: (3, 3) its covariance (m^2, rad^2; body-frame tangent).
    """

    def __init__(self, esdf: ESDF, config: SmootherConfig, initial_pose: FloatArray, initial_cov: FloatArray) -> None:
        self.esdf = esdf
        self.cfg = config
        self.initial_pose = np.asarray(initial_pose, dtype=float).reshape(3)
        self.initial_cov = np.asarray(initial_cov, dtype=float)
        self.kf_t: list[float] = []  # keyframe stamps (s)
        self.kf_odom: list[np.ndarray] = []  # (3,) corrected odom-frame pose at each keyframe
        self.initial = gtsam.Values()  # the initial value of every variable, as inserted
        self.betweens: list[Between] = []
        self.contacts: list[ContactRecord] = []
        self.contacts_rejected: list[RejectedContact] = []
        # faces (with the own normal sigma of each contact on them) whose information the initial
        # prior already holds: a smoother restarted from an earlier one's posterior (face_normal_sigma)
        self.prior_faces: list[tuple[Face, float]] = []
        self.free_space_keys: list[int] = []
        self.free_space_margins: list[float] = []
        # running odometry variance scales (translation, heading) applied to new between factors
        self.noise_scale = np.ones(2)
        # factors built for a graph, reused by the next build with the same parameters (a batch
        # solve builds the whole graph a few dozen times): (kind, parameters) -> {item index: factor}
        self._built: dict[tuple, dict[int, Any]] = {}

    @property
    def num_keyframes(self) -> int:
        """Keyframes so far."""
        return len(self.kf_t)

    def default_scales(self) -> dict[str, float]:
        """Variance scales of every noise component: the running odometry scales, contacts 1."""
        return {"odom_t": float(self.noise_scale[0]), "odom_y": float(self.noise_scale[1]), "contact_d": 1.0, "contact_n": 1.0}

    def candidate_contacts(self) -> list[tuple[int, np.ndarray, float | None]]:
        """(keyframe, base_link direction, own normal sigma or None) of every accepted contact, then of
        every gate-rejected contact that has a keyframe (the batch solve re-tests those)."""
        return [(r.k, r.direction, r.normal_sigma) for r in self.contacts] + \
            [(r.k, r.direction, r.normal_sigma) for r in self.contacts_rejected if r.k >= 0]

    def keep_contacts(self, active: list[bool]) -> None:
        """Drop the accepted contacts whose flag in ``active`` (aligned with :meth:`candidate_contacts`) is False.

        A dropped contact is recorded as rejected ("outlier", with its keyframe): it is counted with a
        reason, and a later batch solve re-tests it like a gate-rejected contact."""
        n = len(self.contacts)
        dropped = [r for r, a in zip(self.contacts, active[:n]) if not a]
        self.contacts = [r for r, a in zip(self.contacts, active[:n]) if a]
        self.contacts_rejected.extend(RejectedContact(r.t, float("nan"), r.k, r.direction.copy(), "outlier", r.normal_sigma)
                                      for r in dropped)

    # --- recording ---------------------------------------------------------------------------------
    def add_keyframe(self, t: float, odom: np.ndarray, init: np.ndarray) -> int:
        """A new keyframe at stamp ``t`` (s) with odom-frame pose ``odom`` (3,) and initial value ``init`` (3,, map)."""
        k = len(self.kf_t)
        self.kf_t.append(float(t))
        self.kf_odom.append(np.asarray(odom, float).copy())
        self.initial.insert(X(k), gtsam.Pose2(float(init[0]), float(init[1]), float(init[2])))
        return k

    # --- factor builders ---------------------------------------------------------------------------
    def prior_factors(self, calibration: bool) -> list[Any]:
        """The prior on ``X(0)`` and, if ``calibration``, the prior on ``C(0)`` (mean ``calibration_prior_mean()``)."""
        out: list[Any] = [gtsam.PriorFactorPose2(X(0), gtsam.Pose2(*self.initial_pose), gtsam.noiseModel.Gaussian.Covariance(self.initial_cov))]
        if calibration:
            out.append(gtsam.PriorFactorVector(C(0), self.cfg.calibration_prior_mean(), gtsam.noiseModel.Diagonal.Sigmas(self.cfg.calibration_prior_sigmas())))
        return out

    def between_factor(self, b: Between, scale_t: float, scale_y: float, calibrated: bool, frozen_calib: np.ndarray | None = None) -> Any:
        """The odometry factor of ``b`` with variance scales ``scale_t``/``scale_y``: with
        ``calibrated`` a factor on ``X(i), X(j), C(0)``; otherwise a native ``BetweenFactorPose2``
        of the delta corrected by ``frozen_calib`` (or the raw delta when None)."""
        nm = gtsam.noiseModel.Gaussian.Covariance(b.cov(scale_t, scale_y))
        if calibrated:
            return calibrated_between_factor(X(b.i), X(b.j), C(0), b.delta, b.jac, nm)
        z = corrected_delta(b.delta, b.jac, frozen_calib) if frozen_calib is not None else b.delta
        return gtsam.BetweenFactorPose2(X(b.i), X(b.j), gtsam.Pose2(*z), nm)

    def linear_between_factor(self, b: Between, scale_t: float, scale_y: float, xi: gtsam.Pose2, calib: np.ndarray,
                              xj: gtsam.Pose2 | None = None, point: gtsam.Values | None = None) -> gtsam.LinearContainerFactor:
        """The calibrated odometry factor of ``b`` as a native ``LinearContainerFactor``: its exact
        linearization (whitened Jacobians on ``X(i), X(j), C(0)``) at ``X(i) = xi``, ``C(0) = calib``
        and ``X(j) = xj`` (default: the calibrated prediction ``xi * Z(calib)``, zero error).

        The Pose2 tangent is body-frame, so the linearization is exactly invariant to a rigid motion
        of the pair (a heading or position correction of the whole chain); what it freezes is the
        dependence on the pair's relative pose and on the calibration, whose changes are of the
        order of the odometry residual: the neglected terms are second order in them. Its
        relinearization inside iSAM2 is native (no Python callback, no copy of the Values).
        ``point``: Values holding (at least) that linearization point, shared by many factors."""
        nm = gtsam.noiseModel.Gaussian.Covariance(b.cov(scale_t, scale_y))
        return calibrated_between_linear(X(b.i), X(b.j), C(0), b.delta, b.jac, nm, xi, calib, xj, point)

    def linear_between_factors(self, items: list[int], scale_t: float | FloatArray, scale_y: float | FloatArray,
                               at: gtsam.Values) -> list[gtsam.LinearContainerFactor]:
        """:meth:`linear_between_factor` of the betweens ``items`` (indices into :attr:`betweens`),
        each linearized at ``at`` (its two poses and ``C(0)``), computed together
        (:func:`factors.gtsam_factors.calibrated_between_linear_many`: equal to the one-by-one
        factors to rounding). The variance scales are one for all or one per item ((N,) arrays)."""
        if not items:
            return []
        bw = [self.betweens[bi] for bi in items]
        pi = keyframe_poses(at, np.array([b.i for b in bw]))
        pj = keyframe_poses(at, np.array([b.j for b in bw]))
        st = np.asarray(scale_t, float).reshape(-1, 1, 1)
        sy = np.asarray(scale_y, float).reshape(-1, 1, 1)
        covs = (st * np.array([b.cov_t for b in bw]) + sy * np.array([b.cov_y for b in bw])
                + np.array([b.cov_i for b in bw]) + np.eye(3) * 1e-10)
        return calibrated_between_linear_many([X(b.i) for b in bw], [X(b.j) for b in bw], C(0), np.array([b.delta for b in bw]),
                                              np.array([b.jac for b in bw]), covs, pi, np.asarray(at.atVector(C(0))), pj, at)

    def contact_factors(self, k: int, direction: np.ndarray, widen: float = 1.0, var_d: float = 1.0, var_n: float = 1.0,
                        normal_sigma: float | None = None) -> list[Any]:
        """The contact-distance and contact-normal factors of a contact on ``X(k)`` with force
        direction ``direction`` (2,, base_link); sigmas widened by ``widen`` and variance scales ``var_d``/``var_n``;
        the normal sigma is the contact's own ``normal_sigma`` (rad) or, when None, ``contact_normal_sigma``."""
        c = self.cfg
        nd = robust_noise(c.contact_distance_sigma * widen * np.sqrt(var_d), 1, c.robust, c.robust_k)
        sn = c.contact_normal_sigma if normal_sigma is None else normal_sigma
        nn = robust_noise(sn * widen * np.sqrt(var_n), 2, c.robust, c.robust_k)
        return [contact_distance_factor(X(k), self.esdf, nd), contact_normal_factor(X(k), self.esdf, direction, nn)]

    def face_normal_sigma(self, position: FloatArray, own_sigma: float | None) -> tuple[Face | None, float | None]:
        """The face a new contact at map ``position`` (2,, m) touched and its normal-factor sigma (rad):
        ``own_sigma`` (None: ``contact_normal_sigma``) reduced to the information it adds to the
        accepted contacts on the same face patch (:func:`~graphbounce.smoother.faces.shared_face_sigma`).
        Returns ``(None, own_sigma)`` when ``face_shared_normal`` is off or no face is found, and
        ``own_sigma`` unchanged for the first contact of a face."""
        c = self.cfg
        if not c.face_shared_normal:
            return None, own_sigma
        face = contact_face(self.esdf, position)
        if face is None:
            return None, own_sigma
        own = c.contact_normal_sigma if own_sigma is None else float(own_sigma)
        earlier = [s for f, s in self.informed_faces() if same_patch(face, f, c.face_angle, c.face_length, c.face_offset)]
        return face, (own_sigma if not earlier else shared_face_sigma(own, earlier, c.contact_normal_floor))

    def informed_faces(self) -> list[tuple[Face, float]]:
        """Every face (with a contact's own normal sigma, rad) whose information the graph holds: the
        prior's (``prior_faces``) and the accepted contacts'. A smoother restarted from this one's
        posterior takes them as its ``prior_faces``."""
        return list(self.prior_faces) + [(r.face, float(r.own_sigma)) for r in self.contacts
                                         if r.face is not None and r.own_sigma is not None]

    def free_space_factor(self, k: int, margin: float = 0.0) -> Any:
        """The one-sided factor ESDF(X(k)) >= ``margin`` (m)."""
        return free_space_factor(X(k), self.esdf, robust_noise(self.cfg.free_space_sigma, 1, None), margin)

    def free_space_block(self, tags: list[FactorTag]) -> FreeSpaceBlock:
        """The free-space factors named by ``tags`` (of a :meth:`build` graph) as one :class:`FreeSpaceBlock`."""
        fs = [t for t in tags if t.kind == "free_space"]
        return FreeSpaceBlock(self.esdf, self.cfg.free_space_sigma, [t.index for t in fs],
                              [X(self.free_space_keys[t.item]) for t in fs], [self.free_space_margins[t.item] for t in fs])

    def _cached(self, key: tuple) -> dict[int, Any]:
        """The factors built so far for ``key`` (kind and parameters), by item index; a factor is
        a function of its item and the parameters only, so a later build reuses it. The items only
        grow (betweens, free-space observations), so an index keeps its factor. Few parameter sets
        are kept (the batch's and the noise fit's current ones)."""
        if key not in self._built and len(self._built) >= 6:
            self._built.pop(next(iter(self._built)))
        return self._built.setdefault(key, {})

    def build(
        self,
        scales: dict[str, float],
        active: list[bool],
        calib: np.ndarray | None,
        native: bool = False,
        widen: float = 1.0,
        window: tuple[int, int] | None = None,
        anchor: gtsam.Values | None = None,
        tags: list[FactorTag] | None = None,
        linear_at: gtsam.Values | None = None,
    ) -> gtsam.NonlinearFactorGraph:
        """The whole graph (or a window of it) from the bookkeeping.

        Args:
            scales: variance scales {"odom_t", "odom_y", "contact_d", "contact_n"}.
            active: per :meth:`candidate_contacts` entry, whether its factors are in the graph.
            calib: the calibration estimate, or None without a calibration variable.
            native: native between factors with the calibration frozen at ``calib`` (no ``C(0)``).
            widen: factor on the contact sigmas (wider basins for the hypothesis search).
            window: keyframes ``(ka, kb)`` inclusive (None: all); its inner ends are held by tight
                priors at ``anchor`` (except ``X(0)`` and the last keyframe).
            anchor: values of the window's end keyframes.
            tags: if given, filled with a :class:`FactorTag` per between, free-space and contact factor.
            linear_at: with calibration, the between factors are :meth:`linear_between_factor`
                linearized at these values (every ``X(k)`` and ``C(0)``) instead of Python factors.
        """
        ka, kb = window if window is not None else (0, self.num_keyframes - 1)
        inside = lambda k: ka <= k <= kb  # noqa: E731
        g = gtsam.NonlinearFactorGraph()
        priors = self.prior_factors(not native and calib is not None)
        if ka == 0:
            g.add(priors[0])
        for f in priors[1:]:
            g.add(f)
        calibrated = not native and calib is not None
        sel = [bi for bi, b in enumerate(self.betweens) if inside(b.i) and inside(b.j)]
        if calibrated and linear_at is not None:
            facs = self.linear_between_factors(sel, scales["odom_t"], scales["odom_y"], linear_at)
        else:
            st, sy = float(scales["odom_t"]), float(scales["odom_y"])
            frozen = None if calibrated or calib is None else tuple(np.asarray(calib, float).tolist())
            cache = self._cached(("between", st, sy, calibrated, frozen))
            facs = [cache[bi] if bi in cache else cache.setdefault(bi, self.between_factor(self.betweens[bi], st, sy, calibrated, calib))
                    for bi in sel]
        for bi, fac in zip(sel, facs):
            if tags is not None:
                tags.append(FactorTag(int(g.size()), "between", bi))
            g.add(fac)
        free = self._cached(("free_space",))
        for fi, (k, m) in enumerate(zip(self.free_space_keys, self.free_space_margins)):
            if inside(k):
                if tags is not None:
                    tags.append(FactorTag(int(g.size()), "free_space", fi))
                g.add(free[fi] if fi in free else free.setdefault(fi, self.free_space_factor(k, m)))
        if window is not None and anchor is not None:
            tight = gtsam.noiseModel.Diagonal.Sigmas(np.array([1e-3, 1e-3, 1e-3]))
            for k in {ka, kb}:
                if k > 0 and not (k == kb and kb == self.num_keyframes - 1):
                    g.add(gtsam.PriorFactorPose2(X(k), anchor.atPose2(X(k)), tight))
        for ci, ((k, f, sn), a) in enumerate(zip(self.candidate_contacts(), active)):
            if a and inside(k):
                for kind, fac in zip(("contact_d", "contact_n"), self.contact_factors(k, f, widen, scales["contact_d"], scales["contact_n"], sn)):
                    if tags is not None:
                        tags.append(FactorTag(int(g.size()), kind, ci))
                    g.add(fac)
        return g
