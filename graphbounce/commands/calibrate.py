"""``graphbounce calibrate RUN... --map MAP [--params FILE] --out PROFILE.yaml``: fit a robot profile from recorded runs.

Each run is read with the profile's topics and localized with the batch smoother (noise
self-calibration on); the fit (:mod:`graphbounce.smoother.calibrate`) sets in the written profile:
``smoother.calibrated_noise`` (the white residual odometry noise), ``smoother.contact_distance_sigma``,
``contact_normal_sigma`` (contacts without their own sigma) and ``contact_normal_gain`` (IMU contacts under
``contact_normal_model="detector"``), ``smoother.impact_window`` (the slip window), ``smoother.heading_source``
and, when the runs have ground truth, ``odometry_noise`` (the drift the filters, planner and
navigation use). The detector's thresholds adapt to each run's IMU noise by themselves and are
kept from the input profile. ``--json`` prints the fit.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from typing import Any

from graphbounce.core.esdf import build_esdf
from graphbounce.core.maps import load_map
from graphbounce.core.noise import OdometryNoise
from graphbounce.errors import ConfigError, RunError
from graphbounce.io.atomic import dumps, write_text
from graphbounce.io.bags import read_run


def run(args: argparse.Namespace) -> int:
    """Fit the profile of ``args.params`` to ``args.runs`` and write it to ``args.out``."""
    from graphbounce.commands.common import check_output_file
    from graphbounce.checks import RADIUS_FROM_RUN, robot_radius_for
    from graphbounce.commands.common import note
    from graphbounce.commands.io_args import resolve_profile
    from graphbounce.params import dump_yaml, load_profile
    from graphbounce.smoother.calibrate import combine, fit_run

    out = check_output_file(args.out, "--out", ".yaml")
    profile = resolve_profile(args)
    occ = load_map(args.map)
    runs = []
    for path in args.runs:
        r = read_run(path, odom_topic=args.odom_topic, imu_topic=args.imu_topic, initialpose_topic=args.initialpose_topic,
                     ground_truth_topic=args.ground_truth_topic, bumper_topic=args.bumper_topic, initial_pose=args.initial_pose)
        if r.initial_pose is None:
            raise RunError(f"{path}: no initial pose (/initialpose topic or --initial-pose X Y YAW)")
        runs.append(r)
    chosen = {robot_radius_for(r, args.robot_radius if args.radius_given else None, args.robot_radius) for r in runs}
    if len(chosen) > 1:
        raise ConfigError(f"calibrate: the runs record different robot radii {sorted(r for r, _ in chosen)} m (meta.json); "
                          "calibrate one robot at a time or give --robot-radius")
    radius, source = chosen.pop()
    if source == RADIUS_FROM_RUN:
        note("calibrate", f"robot radius {radius:g} m from the runs' meta.json (written to the profile's robot.radius)")
    profile = replace(profile, robot=replace(profile.robot, radius=radius))
    esdf = build_esdf(occ, robot_radius=radius)
    fits = [fit_run(r, esdf, profile.smoother) for r in runs]
    cal = combine(fits)
    sm = profile.smoother
    a, b, c, d = cal.calibrated_noise
    sm = replace(sm, calibrated_noise=OdometryNoise(a, b, c, d), noise_measure_distance=1.0,
                 contact_distance_sigma=cal.contact_distance_sigma, contact_normal_sigma=cal.contact_normal_sigma,
                 contact_normal_gain=cal.contact_normal_gain,
                 impact_window=cal.impact_window, heading_source=cal.heading_source)
    odo = profile.odometry_noise if cal.odometry_noise is None else OdometryNoise(*cal.odometry_noise)
    fitted = replace(profile, smoother=sm, odometry_noise=odo)
    text = dump_yaml(fitted)
    write_text(out, text)
    check = load_profile(out)
    assert check.smoother.calibrated_noise == fitted.smoother.calibrated_noise
    result: dict[str, Any] = {
        "out": str(out), "runs": len(fits),
        "calibrated_noise": dict(zip(("xy_per_sqrt_m", "xy_per_sqrt_s", "yaw_per_sqrt_m", "yaw_per_sqrt_s"), cal.calibrated_noise)),
        "contact_distance_sigma": cal.contact_distance_sigma, "contact_normal_sigma": cal.contact_normal_sigma,
        "contact_normal_gain": cal.contact_normal_gain,
        "impact_window": cal.impact_window, "heading_source": cal.heading_source,
        "odometry_noise": None if cal.odometry_noise is None else dict(zip(("xy_per_sqrt_m", "xy_per_sqrt_s", "yaw_per_sqrt_m", "yaw_per_sqrt_s"),
                                                                          cal.odometry_noise)),
        "per_run": [{"run": f.source, "contacts_used": f.contacts_used, "contacts_detected": f.contacts_detected,
                     "odom_vel_sigma": f.noise.get("odom_vel_sigma"), "odom_yaw_rate_sigma": f.noise.get("odom_yaw_rate_sigma"),
                     "impact_windows": len(f.impact_windows), "heading_source": f.heading_source, "truth_drift": f.truth_drift}
                    for f in fits],
    }
    if args.json:
        print(dumps(result))
        return 0
    print(f"profile     {out} ({len(fits)} runs)")
    n = result["calibrated_noise"]
    print(f"white noise xy {n['xy_per_sqrt_m']:.4g} m/sqrt(m) + {n['xy_per_sqrt_s']:.4g} m/sqrt(s); "
          f"yaw {n['yaw_per_sqrt_m']:.4g} rad/sqrt(m) + {n['yaw_per_sqrt_s']:.4g} rad/sqrt(s)")
    print(f"contacts    distance sigma {cal.contact_distance_sigma:.4g} m, normal sigma {cal.contact_normal_sigma:.4g}, "
          f"normal gain {cal.contact_normal_gain:.4g}")
    print(f"slip window {cal.impact_window:.3f} s; heading from {cal.heading_source}")
    if cal.odometry_noise is not None:
        o = cal.odometry_noise
        print(f"drift (gt)  xy {o[0]:.4g} m/sqrt(m), {o[1]:.4g} m/sqrt(s); yaw {o[2]:.4g} rad/sqrt(m), {o[3]:.4g} rad/sqrt(s)")
    sys.stdout.flush()
    return 0
