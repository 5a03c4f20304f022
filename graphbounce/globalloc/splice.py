"""Kidnapped-robot runs for evaluation: two runs on one map spliced into one, the robot teleported.

:func:`splice_runs` keeps run ``a`` up to ``t_cut`` (s after its first odometry) and continues with
run ``b`` from ``b_from`` (s after its first odometry), shifted in time. The wheel odometry stays
continuous (``b``'s increments are appended to ``a``'s last odometry pose: the wheels do not see
the teleport), the IMU continues with ``b``'s samples, and the ground truth jumps from ``a``'s pose to
``b``'s: a kidnapping. Contacts (``truth`` in ``meta["contacts"]``, and the bumper) are spliced the
same way; ``meta["kidnap"]`` records the cut (stamp, poses before and after).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from graphbounce.core.geometry import between, compose
from graphbounce.errors import RunError
from graphbounce.run import Contacts, ImuSeries, OdomSeries, PoseSeries, Run


def _cut_contacts(c: Contacts | None, lo: float, hi: float, shift: float) -> Contacts | None:
    if c is None:
        return None
    t = np.asarray(c.t, float)
    return c.select((t >= lo) & (t < hi)).shifted(shift)


def splice_runs(a: Run, b: Run, t_cut: float, b_from: float = 0.0) -> Run:
    """Run ``a`` until ``a.t0 + t_cut``, then run ``b`` from ``b.t0 + b_from`` (see the module docstring).

    Raises:
        RunError: a cut outside either run, or runs without ground truth.
    """
    if a.ground_truth is None or b.ground_truth is None:
        raise RunError("splice_runs: both runs need ground truth (simulated runs)")
    ta = a.t0 + float(t_cut)
    tb = b.t0 + float(b_from)
    if not (a.t0 < ta < float(a.odom.t[-1])) or not (b.t0 <= tb < float(b.odom.t[-1])):
        raise RunError(f"splice_runs: cut at +{t_cut} s of {a.source} or +{b_from} s of {b.source} lies outside the run")
    ka = np.asarray(a.odom.t) <= ta
    kb = np.asarray(b.odom.t) > tb
    shift = ta - tb  # b's stamp s maps to s + shift
    pa = np.asarray(a.odom.pose)[ka]
    pb = np.asarray(b.odom.pose)
    # b's odometry relative to its pose at the cut, appended to a's last odometry pose
    i_b = int(np.searchsorted(np.asarray(b.odom.t), tb, side="right")) - 1
    i_b = max(i_b, 0)
    rel = between(np.broadcast_to(pb[i_b], pb[kb].shape), pb[kb])
    cont = compose(np.broadcast_to(pa[-1], rel.shape), rel)
    odom = OdomSeries(t=np.concatenate([np.asarray(a.odom.t)[ka], np.asarray(b.odom.t)[kb] + shift]),
                      pose=np.concatenate([pa, cont]),
                      twist=np.concatenate([np.asarray(a.odom.twist)[ka], np.asarray(b.odom.twist)[kb]]))
    ia = np.asarray(a.imu.t) <= ta
    ib = np.asarray(b.imu.t) > tb
    imu = ImuSeries(t=np.concatenate([np.asarray(a.imu.t)[ia], np.asarray(b.imu.t)[ib] + shift]),
                    acc=np.concatenate([np.asarray(a.imu.acc)[ia], np.asarray(b.imu.acc)[ib]]),
                    gyro=np.concatenate([np.asarray(a.imu.gyro)[ia], np.asarray(b.imu.gyro)[ib]]))
    ga, gb = a.ground_truth, b.ground_truth
    gka = np.asarray(ga.t) <= ta
    gkb = np.asarray(gb.t) > tb
    gt = PoseSeries(t=np.concatenate([np.asarray(ga.t)[gka], np.asarray(gb.t)[gkb] + shift]),
                    pose=np.concatenate([np.asarray(ga.pose)[gka], np.asarray(gb.pose)[gkb]]))
    meta: dict[str, Any] = dict(a.meta)
    ca = [dict(c) for c in a.meta.get("contacts", []) if float(c.get("t", c.get("time", -1e18))) <= ta]
    cb = []
    for c in b.meta.get("contacts", []):
        t = float(c.get("t", c.get("time", -1e18)))
        if t > tb:
            c = dict(c)
            c["t"] = t + shift
            c.pop("time", None)
            cb.append(c)
    meta["contacts"] = ca + cb
    meta["kidnap"] = {"t": ta, "before": np.asarray(ga.pose)[gka][-1].tolist(), "after": np.asarray(gb.pose)[gkb][0].tolist(),
                      "a": a.source, "b": b.source, "b_from": float(b_from)}
    bumper = None
    if a.bumper is not None or b.bumper is not None:
        parts = [p for p in (_cut_contacts(a.bumper, -np.inf, ta + 1e-12, 0.0), _cut_contacts(b.bumper, tb + 1e-12, np.inf, shift)) if p is not None]
        bumper = Contacts(t=np.concatenate([p.t for p in parts]), direction=np.concatenate([p.direction for p in parts]),
                          magnitude=np.concatenate([p.magnitude for p in parts]), source="bumper")
    return replace(a, odom=odom, imu=imu, ground_truth=gt, meta=meta, bumper=bumper, initial_pose=a.initial_pose,
                   source=f"{a.source}+{b.source}")
