"""``graphbounce localize RUN --map MAP.yaml --method M``: localize one recorded run.

Reads the run (``graphbounce.io.bags.read_run``), builds the ESDF, dispatches through
:func:`graphbounce.methods.localize`, writes the trajectory as a TUM file (atomic), prints a
summary or one JSON object (``method``, ``poses``, ``keyframes``, ``contacts_detected``,
``contacts_used``, ``runtime_s``, ``out``, and ``ape`` when the run has ground truth), and with
``--rrd`` logs a rerun recording through ``graphbounce.viz.rerun_log.log_localization``.
``--start unknown`` runs global localization instead (:mod:`graphbounce.commands.localize_global`).
"""

from __future__ import annotations

import argparse
import time
from typing import Any

from graphbounce.checks import run_problems
from graphbounce.commands.common import check_output_file, warn_run_problems
from graphbounce.commands.io_args import connect_to_viewer, read_run_from_args, recorder_from_args, resolve_profile, take_recorded_radius
from graphbounce.core.esdf import build_esdf
from graphbounce.core.maps import load_map
from graphbounce.evaluation import ape_summary, evaluate_estimate
from graphbounce.contacts import resolve_contacts
from graphbounce.errors import ConfigError
from graphbounce.io.atomic import dumps
from graphbounce.io.tum import write_tum
from graphbounce.methods import LocalizeOptions, localize
from graphbounce.params import Profile


def options_from_args(args: argparse.Namespace, profile: Profile | None = None) -> LocalizeOptions:
    """:class:`graphbounce.methods.LocalizeOptions` from the CLI arguments and the robot profile (CLI flags win;
    ``--contacts auto``: the filters' default)."""
    configs = profile.localize_configs() if profile is not None else {}
    return LocalizeOptions(seed=args.seed, pf_state=args.pf_state, particles=args.particles,
                           contact_source=None if args.contacts == "auto" else args.contacts, **configs)


def run(args: argparse.Namespace) -> int:
    """Localize ``args.run`` with ``args.method``; see the module docstring."""
    profile = resolve_profile(args)  # --params/--set; fills --robot-radius and topics left unset
    check_output_file(args.out, "--out")
    check_output_file(args.rrd, "--rrd", suffix=".rrd")
    if args.start == "unknown":
        if args.method_given:
            raise ConfigError(f"--method {args.method}: not used with --start unknown (global localization runs its own "
                              "particle filter; see --handoff); drop --method")
        from graphbounce.commands.localize_global import run_global

        return run_global(args, profile)
    if args.start_region is not None:
        raise ConfigError("--start-region: only with --start unknown")
    t_all = time.perf_counter()
    run_ = read_run_from_args(args)
    radius_source = take_recorded_radius(args, run_, "localize")
    esdf = build_esdf(load_map(args.map), robot_radius=args.robot_radius)
    warn_run_problems("localize", run_problems(args.map, esdf, run_, args.initial_pose, args.initialpose_topic))
    connect = connect_to_viewer(args, "localize")  # before the long work
    est = localize(run_, esdf, args.method, options_from_args(args, profile))
    out = None
    if args.out:
        out = str(write_tum(args.out, est.t, est.pose))
    result: dict[str, Any] = {
        "method": args.method,
        "poses": int(len(est.t)),
        "keyframes": int(est.keyframes),
        "contacts_detected": int(est.contacts_detected),
        "contacts_used": int(est.contacts_used),
        "contact_report": est.extras.get("contact_report"),
        "runtime_s": float(est.runtime_s),
        "total_s": 0.0,
        "out": out,
        "profile": profile.robot.name,
        "robot_radius": float(args.robot_radius),
        "robot_radius_source": radius_source,
    }
    if args.method == "pf":
        result["pf_state"] = est.extras.get("state")
        result["particles"] = est.extras.get("n_particles")
    if "process_noise" in est.extras:  # filters: the process noise used (measured from the run) and the EKF's error states
        result["process_noise"] = est.extras["process_noise"]
        if "odometry_errors" in est.extras:
            result["odometry_errors"] = est.extras["odometry_errors"]
    if "noise" in est.extras:  # smoother methods: fitted noise, heading source, rejected contacts by reason
        result["noise"] = est.extras["noise"]
        result["heading_source"] = est.extras.get("heading_source")
        result["contacts_rejected"] = est.extras.get("rejection_reasons", {})
        result["impact_windows"] = len(est.extras.get("impact_windows", []))
    if run_.ground_truth is not None and len(run_.ground_truth) > 0:
        ape = evaluate_estimate(est, run_.ground_truth, max_dt=args.max_dt)
        result["ape"] = ape_summary(ape)
        result["ape"]["matched"] = ape.stats["matched"]
        result["heading_rmse_rad"] = ape.heading["rmse"]
        if ape.nees is not None:
            result["nees_mean"] = ape.nees["mean"]
    rec = recorder_from_args(args, "localize", connect=connect, recording_id="localization")
    if rec is not None:
        from graphbounce.viz.rerun_log import log_localization

        contacts = resolve_contacts(run_, args.contacts, detection=profile.detection).contacts if args.method in ("ekf", "pf") else None
        log_localization(rec, run_, esdf, estimate=est, contacts=contacts)
        rec.close()
        result["rrd"] = args.rrd
    result["total_s"] = time.perf_counter() - t_all
    if args.json:
        print(dumps(result))
        return 0
    print(f"method      {args.method}" + (f" ({result['pf_state']}, {result['particles']} particles)" if args.method == "pf" else ""))
    print(f"poses       {result['poses']}   keyframes {result['keyframes']}")
    print(f"contacts    {result['contacts_used']} used of {result['contacts_detected']} detected")
    print(f"runtime     {result['runtime_s']:.3f} s (total {result['total_s']:.3f} s)")
    if out:
        print(f"trajectory  {out}")
    if "ape" in result:
        a = result["ape"]
        print(f"APE (m)     rmse {a['rmse']:.3f}  mean {a['mean']:.3f}  median {a['median']:.3f}  std {a['std']:.3f}  min {a['min']:.3f}  max {a['max']:.3f}")
    return 0
