"""Global localization by contacts, Monte Carlo: convergence, honesty, kidnaps, speed on five maps.

For each map (the bundled room, depot, warehouse, willow, stata_basement) and seed: simulate a bump
tour (``run_scenario("bump-tour", seed, map_path=..., robot=...)``) with a robot of the zoo (the
named profiles in turn, seed by seed), localize it with an unknown start
(:func:`graphbounce.globalloc.localize_global`, the robot profile's odometry noise, contacts from the
IMU detector: never the ground truth), and score it against the ground truth:

* converged within 8 contacts: at one of the first 8 contacts the filter was converged (top mode
  >= 0.95, small covariance) and its top mode < 0.10 m from the truth ("first": already at the
  contact of the first convergence);
* contacts to converge (median over the converged runs);
* wrong-confident: runs in which, at any contact, the filter reported convergence while its top
  mode was > 0.5 m wrong; "wrong top >= 0.95": runs in which a top mode held >= 0.95 while > 0.5 m
  and > 3 of its own sigmas from the truth (a broad mode holding the truth inside is not counted);
* false kidnaps: kidnap detections in these runs (none was kidnapped);
* kidnapped runs: the run spliced (:func:`graphbounce.globalloc.splice_runs`) 5 s after its first
  convergence with the tour of seed + 4 (same robot), the robot teleported, localized again with
  another filter seed; detected within 3 contacts of the teleport (over the runs whose filter was
  tracking at the teleport: the kidnap test runs while it tracks; one that had not converged yet
  handles the teleport by its resets); re-converged: converged with the top mode < 0.10 m from the
  truth at some contact after the teleport (and after the detection, if any), over all kidnapped runs;
* speed: filter wall time over run duration (real-time factor; < 1 is faster than real time).

Each finished job is appended to a JSON-lines cache so an interrupted evaluation resumes. Every job
is written with its per-contact trace (``global_runs.json``: the top mode's true error, probability
and 1-sigma, and, from an observer that only the evaluation runs, the particle weight near the truth
and the rank of the mode holding it; columns in ``trace_columns``).

Usage:
    python scripts/eval_global.py [--seeds 20] [--maps room,depot,warehouse,willow,stata]
        [--particles 20000] [--workers 1] [--out-dir docs] [--cache out/global-cache.jsonl]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402
from concurrent.futures import ProcessPoolExecutor, as_completed  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
ROBOTS = ("default", "turtlebot3", "create3", "omni-large")
MAPS = {
    "room": "graphbounce/data/maps/paper_room.yaml",
    "depot": "graphbounce/data/maps/depot/depot.yaml",
    "warehouse": "graphbounce/data/maps/warehouse/warehouse.yaml",
    "willow": "maps/willow/willow-2010-02-18-0.10.yaml",
    "stata": "maps/stata_basement/stata_basement.yaml",
}
WITHIN = 8  # contacts
GOOD = 0.10  # m
WRONG = 0.5  # m


def _err(run: Any, t: float, pose: np.ndarray) -> float:
    gt = run.ground_truth
    i = int(np.argmin(np.abs(gt.t - t)))
    return float(math.hypot(pose[0] - gt.pose[i, 0], pose[1] - gt.pose[i, 1]))


def _wrong_top(run: Any, o: Any) -> bool:
    """Top mode >= 0.95, > 0.5 m from the truth, and the truth beyond 3 sigma of it (a confident wrong mode)."""
    if o.top_probability < 0.95 or o.top_pose is None:
        return False
    e = _err(run, o.t, o.top_pose)
    return e > WRONG and e > 3.0 * o.top_sigma_xy


_ESDF: dict[tuple[str, float], Any] = {}


def _esdf(path: str, radius: float) -> Any:
    from graphbounce.core.esdf import build_esdf
    from graphbounce.core.maps import load_map

    key = (path, round(radius, 4))
    if key not in _ESDF:
        _ESDF[key] = build_esdf(load_map(REPO / path), robot_radius=radius)
    return _ESDF[key]


TRACE_COLUMNS = ["t_s", "top_error_m", "top_probability", "top_sigma_xy_m", "converged", "weight_near_truth",
                 "truth_mode_rank", "n_modes", "chi2_top_mean", "reset", "kidnap", "elsewhere", "outside", "outside_upper",
                 "outside_unjudged"]


def _truth_probe(run: Any, rows: list[list[Any]]) -> Any:
    """An observer for :func:`localize_global` (ground truth read by the evaluation only): per contact,
    the particle mass within 0.5 m / 0.3 rad of the truth, the rank of the mode holding most of it
    (-1: none), the number of modes, the chi-square under
    the top mode, reset / kidnap flags, the elsewhere mass and the outside probability (its estimate,
    its upper bound, unjudged)."""
    gt = run.ground_truth

    def probe(gl: Any, o: Any) -> None:
        i = int(np.argmin(np.abs(gt.t - o.t)))
        p = gt.pose[i]
        xy, yaw, w = gl.particles()
        near = (np.hypot(xy[:, 0] - p[0], xy[:, 1] - p[1]) < 0.5) & (np.abs((yaw - p[2] + math.pi) % (2 * math.pi) - math.pi) < 0.3)
        mass = float(w[near].sum())
        rank = -1
        if np.any(near):
            lab = gl.mode_labels[near]
            lab = lab[lab >= 0]
            if lab.size:
                rank = int(np.bincount(lab, weights=w[near][gl.mode_labels[near] >= 0]).argmax())
        f = gl.outcomes[-1]
        rows.append([round(mass, 4), rank, f.n_modes, None if not math.isfinite(f.chi2_top) else round(f.chi2_top, 2), bool(f.reset), bool(f.kidnap),
                     round(float(gl.elsewhere), 4), round(float(gl.outside), 4), round(float(gl.outside_upper), 4),
                     bool(gl.outside_unjudged)])
    return probe


def robot_of(seed: int) -> str:
    """The zoo robot of a seed (the named profiles in turn)."""
    return ROBOTS[seed % len(ROBOTS)]


def build_job(map_name: str, seed: int, n_seeds: int, particles: int) -> dict[str, Any]:
    """Simulate, localize with an unknown start, splice a kidnap, localize again; return the scores."""
    from graphbounce.globalloc import GlobalConfig, localize_global, splice_runs
    from graphbounce.params import load_profile
    from graphbounce.sim.scenarios import run_scenario

    path = MAPS[map_name]
    robot = robot_of(seed)
    t0 = time.perf_counter()
    run = run_scenario("bump-tour", seed, map_path=REPO / path, robot=robot)
    esdf = _esdf(path, float(run.meta["robot_radius"]))
    cfg = GlobalConfig(n_particles=particles, noise=load_profile(robot).odometry_noise)
    det = load_profile(robot).detection
    from graphbounce.globalloc import GlobalLocalizer

    ti = time.perf_counter()
    GlobalLocalizer(esdf, cfg, np.random.default_rng(seed))  # the uniform initialisation alone
    init_s = time.perf_counter() - ti
    probe: list[list[Any]] = []
    res = localize_global(run, esdf, cfg, np.random.default_rng(seed), detection=det, handoff="none", on_contact=_truth_probe(run, probe))
    out: dict[str, Any] = {"map": map_name, "seed": seed, "robot": robot, "duration_s": run.duration, "runtime_s": res.runtime_s, "init_s": init_s,
                           "contacts": len(res.outcomes), "contact_source": res.contact_report["source"],
                           "converged_ever": res.converged_at_s is not None, "contacts_to_converge": res.contacts_to_converge,
                           "false_kidnaps": len(res.kidnaps), "final_modes": len(res.modes),
                           "final_top_probability": res.modes[0].probability if res.modes else 0.0}
    err_conv = None
    if res.contacts_to_converge is not None:
        o = res.outcomes[res.contacts_to_converge - 1]
        err_conv = _err(run, o.t, o.top_pose)
    out["error_at_convergence"] = err_conv
    out["converged_within_first"] = bool(res.contacts_to_converge is not None and res.contacts_to_converge <= WITHIN and err_conv is not None and err_conv < GOOD)
    # converged (the filter confident: top mode >= 0.95, small covariance) and < 0.10 m from the truth at some contact <= 8
    good = [k + 1 for k, o in enumerate(res.outcomes[:WITHIN]) if o.converged and _err(run, o.t, o.top_pose) < GOOD]
    out["converged_within"] = bool(good)
    out["contacts_to_good"] = good[0] if good else None
    wrong = [o for o in res.outcomes if o.converged and _err(run, o.t, o.top_pose) > WRONG]
    out["wrong_confident"] = len(wrong) > 0
    out["wrong_confident_errors"] = [round(_err(run, o.t, o.top_pose), 3) for o in wrong]
    out["wrong_top95"] = any(_wrong_top(run, o) for o in res.outcomes)
    # per contact: seconds since the start, true error of the top mode, its probability and 1-sigma, converged
    out["trace"] = [[round(o.t - run.t0, 2), round(_err(run, o.t, o.top_pose), 4), round(o.top_probability, 4),
                     round(min(o.top_sigma_xy, 99.0), 4), bool(o.converged)] + q for o, q in zip(res.outcomes, probe)]
    # kidnapped run: 5 s after the first convergence, continue with the tour of seed + 4 (same robot)
    out["kidnap"] = None
    if res.converged_at_s is not None and res.converged_at_s - run.t0 + 5.0 < run.duration - 10.0:
        partner = (seed + len(ROBOTS)) % max(n_seeds, len(ROBOTS) + 1)
        if robot_of(partner) != robot:
            partner = seed + len(ROBOTS)
        b = run_scenario("bump-tour", partner, map_path=REPO / path, robot=robot)
        kr = splice_runs(run, b, t_cut=res.converged_at_s - run.t0 + 5.0, b_from=2.0)
        t_cut = kr.meta["kidnap"]["t"]
        kprobe: list[list[Any]] = []
        kres = localize_global(kr, esdf, cfg, np.random.default_rng(seed + 1000), detection=det, handoff="none",
                               on_contact=_truth_probe(kr, kprobe))
        after = [o.t for o in kres.outcomes if o.t > t_cut]
        det_k = [k for k in kres.kidnaps if k > t_cut]
        detected = bool(det_k) and det_k[0] in after[:3]
        within = after.index(det_k[0]) + 1 if det_k and det_k[0] in after else None
        # the kidnap test runs while the filter tracks: was it tracking at the teleport?
        conv_before = [t for t, _ in kres.convergences if t <= t_cut]
        resets_before = [t for t in kres.extras["resets"] if t <= t_cut]
        tracking_at_cut = bool(conv_before) and max(conv_before) >= max(resets_before, default=-math.inf)
        # re-converged: after the teleport (and after the detection, if any) the filter is converged
        # with its top mode < 0.10 m from the truth at some contact
        t_from = det_k[0] if det_k else t_cut
        re_good = [i for i, o in enumerate(kres.outcomes) if o.t > t_from - 1e-9 and o.t > t_cut and o.converged
                   and _err(kr, o.t, o.top_pose) < GOOD]
        re_ok = bool(re_good)
        re = [(o.t, after.index(o.t) + 1) for o in (kres.outcomes[i] for i in re_good[:1])]
        jump = float(np.hypot(*(np.asarray(kr.meta["kidnap"]["after"][:2]) - kr.meta["kidnap"]["before"][:2])))
        out["kidnap"] = {"partner": partner, "jump_m": jump, "contacts_after": len(after), "detected_within_3": detected,
                         "tracking_at_cut": tracking_at_cut,
                         "detected_after_contacts": within, "early_detections": len([k for k in kres.kidnaps if k <= t_cut]),
                         "reconverged": re_ok, "reconverge_contacts": re[0][1] if re else None,
                         "wrong_confident": any(o.converged and o.t > t_cut and (not det_k or o.t > det_k[0])
                                                and _err(kr, o.t, o.top_pose) > WRONG for o in kres.outcomes),
                         "wrong_top95": any(o.t > t_cut and (not det_k or o.t > det_k[0]) and _wrong_top(kr, o) for o in kres.outcomes),
                         "runtime_s": kres.runtime_s, "duration_s": kr.duration, "t_cut": round(t_cut - kr.t0, 2),
                         "trace": [[round(o.t - kr.t0, 2), round(_err(kr, o.t, o.top_pose), 4), round(o.top_probability, 4),
                                    round(min(o.top_sigma_xy, 99.0), 4), bool(o.converged)] + q for o, q in zip(kres.outcomes, kprobe)]}
    out["job_s"] = time.perf_counter() - t0
    return out


_PLANNERS: dict[str, Any] = {}


def active_job(map_name: str, seed: int, particles: int) -> dict[str, Any]:
    """``navigate --start unknown`` in the simulator (default robot): a random start and goal 8-25 m
    apart; contacts until the filter is confident, its error then, and whether the goal is reached;
    plus the same start and goal navigated with the start known (the usual rate)."""
    from graphbounce.globalloc import GlobalConfig
    from graphbounce.globalloc.active import navigate_unknown_sim
    from graphbounce.nav.sim_robot import navigate_sim, pick_start_goal
    from graphbounce.params import load_profile
    from planner.api import BouncePlanner

    prof = load_profile("default")
    esdf = _esdf(MAPS[map_name], float(prof.robot.radius))
    if map_name not in _PLANNERS:
        _PLANNERS[map_name] = BouncePlanner(esdf, replace(prof.planner, progress=False))
    pl = _PLANNERS[map_name]
    start, goal = pick_start_goal(esdf, np.random.default_rng(10_000 + seed), min_dist=8.0, max_dist=25.0)
    t0 = time.perf_counter()
    tr = navigate_unknown_sim(esdf, start, goal, prof.nav, seed=seed, planner=pl,
                              global_config=GlobalConfig(n_particles=particles, noise=prof.odometry_noise), drive=prof.robot.drive,
                              smoother_config=prof.smoother, detection=prof.detection)
    t_active = time.perf_counter() - t0
    t0 = time.perf_counter()
    known = navigate_sim(esdf, start, goal, prof.nav, seed=seed, planner=pl, drive=prof.robot.drive, smoother_config=prof.smoother,
                         detection=prof.detection)
    loc = tr.localization
    return {"map": map_name, "seed": seed, "mode": "active", "start": start.tolist(), "goal": goal.tolist(),
            "converged": bool(loc.converged), "contacts_to_converge": tr.contacts_to_converge, "misses": loc.misses,
            "error_at_convergence": tr.error_at_convergence_m,
            "good": bool(loc.converged and tr.error_at_convergence_m is not None and tr.error_at_convergence_m < GOOD),
            "wrong_confident": bool(loc.converged and tr.error_at_convergence_m is not None and tr.error_at_convergence_m > WRONG),
            "localize_s": loc.duration_s, "reached": bool(tr.reached), "final_error_m": tr.final_error_m,
            "nav_reason": None if tr.navigation is None else tr.navigation.reason, "job_s": t_active,
            "known_reached": bool(known.reached), "known_final_error_m": known.final_error_m, "known_job_s": time.perf_counter() - t0,
            "decisions": [d.as_dict() for d in loc.decisions]}


def _median_censored(values: list[float | None]) -> float | None:
    """Median with None (never) counted as larger than every number; None if that median is None."""
    v = sorted(x if x is not None else math.inf for x in values)
    if not v:
        return None
    m = v[len(v) // 2] if len(v) % 2 else 0.5 * (v[len(v) // 2 - 1] + v[len(v) // 2])
    return None if not math.isfinite(m) else float(m)


def active_markdown(rows: list[dict[str, Any]], tour_rows: list[dict[str, Any]], maps: list[str]) -> tuple[str, list[dict[str, Any]]]:
    """Active disambiguation against the fixed bump tours of the same maps (Markdown, table rows)."""
    lines = ["| map | runs | confident (< 0.10 m) | median contacts, active | median contacts, fixed tour (runs) | ratio | "
             "fixed tour, default robot only (runs) | wrong-confident | reached, unknown start | reached, known start |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    table = []
    for m in maps:
        r = [x for x in rows if x["map"] == m]
        if not r:
            continue
        t = [x for x in tour_rows if x.get("map") == m and "error" not in x]
        act = _median_censored([x["contacts_to_converge"] if x["good"] else None for x in r])
        fix = _median_censored([x.get("contacts_to_good") for x in t]) if t else None
        td = [x for x in t if x.get("robot") == "default"]
        fix_d = _median_censored([x.get("contacts_to_good") for x in td]) if td else None
        row = {"map": m, "runs": len(r), "good": sum(x["good"] for x in r) / len(r), "median_active": act, "median_tour": fix,
               "tour_runs": len(t), "median_tour_default_robot": fix_d, "tour_runs_default_robot": len(td), "ratio": (act / fix) if (act is not None and fix) else None,
               "wrong_confident": sum(x["wrong_confident"] for x in r), "reached": sum(x["reached"] for x in r) / len(r),
               "known_reached": sum(x["known_reached"] for x in r) / len(r)}
        table.append(row)
        f = lambda v: "n/a" if v is None else f"{v:.3g}"  # noqa: E731
        lines.append(f"| {m} | {row['runs']} | {100 * row['good']:.0f} % | {f(act)} | {f(fix)} ({len(t)}) | {f(row['ratio'])} | "
                     f"{f(fix_d)} ({len(td)}) | {row['wrong_confident']} | {100 * row['reached']:.0f} % | {100 * row['known_reached']:.0f} % |")
    return "\n".join(lines) + "\n", table


def _run_job(args: tuple[str, int, int, int]) -> dict[str, Any]:
    try:
        return build_job(*args)
    except Exception as exc:  # noqa: BLE001 - one failed job is reported, the evaluation goes on
        return {"map": args[0], "seed": args[1], "error": f"{type(exc).__name__}: {exc}", "trace": traceback.format_exc(limit=3)}


def summarize(rows: list[dict[str, Any]], maps: list[str]) -> list[dict[str, Any]]:
    """Per map: fraction converged within 8 contacts (< 0.10 m), median contacts, wrong-confident, kidnaps, speed."""
    table = []
    for m in maps:
        r = [x for x in rows if x.get("map") == m and "error" not in x]
        if not r:
            continue
        conv = [x["contacts_to_converge"] for x in r if x["contacts_to_converge"] is not None]
        kid = [x["kidnap"] for x in r if x.get("kidnap")]
        rtf = [x["runtime_s"] / x["duration_s"] for x in r]
        table.append({
            "map": m, "runs": len(r), "errors": len([x for x in rows if x.get("map") == m and "error" in x]),
            "converged_within_8": sum(x["converged_within"] for x in r) / len(r),
            "converged_within_8_first": sum(x.get("converged_within_first", False) for x in r) / len(r),
            "converged_ever": sum(x["converged_ever"] for x in r) / len(r),
            "median_contacts_to_converge": float(np.median(conv)) if conv else None,
            "median_error_at_convergence": float(np.median([x["error_at_convergence"] for x in r if x["error_at_convergence"] is not None])) if conv else None,
            "wrong_confident": sum(x["wrong_confident"] for x in r),
            "wrong_top95": sum(x["wrong_top95"] for x in r),
            "false_kidnaps": sum(x["false_kidnaps"] for x in r),
            # per contact after the first convergence (the kidnap test's stated rate: 0.7 %)
            "tracked_contacts": sum(x["contacts"] - x["contacts_to_converge"] for x in r if x["contacts_to_converge"] is not None),
            "kidnap_runs": len(kid),
            "kidnap_tracking_runs": len([k for k in kid if k["tracking_at_cut"]]),
            "kidnap_detected_within_3": (sum(k["detected_within_3"] for k in kid if k["tracking_at_cut"])
                                         / max(len([k for k in kid if k["tracking_at_cut"]]), 1)) if kid else None,
            "kidnap_reconverged": (sum(k["reconverged"] for k in kid) / len(kid)) if kid else None,
            "kidnap_wrong_confident": sum(k["wrong_confident"] or k["wrong_top95"] for k in kid),
            "median_realtime_factor": float(np.median(rtf)), "max_realtime_factor": float(np.max(rtf)),
            "median_init_s": float(np.median([x["init_s"] for x in r])),
            "robots": sorted({x["robot"] for x in r}),
        })
    return table


def markdown(table: list[dict[str, Any]], seeds: int, particles: int) -> str:
    """The per-map table as Markdown."""
    def f(v: Any, pct: bool = False) -> str:
        if v is None:
            return "n/a"
        return f"{100 * v:.0f} %" if pct else (f"{v:.3g}" if isinstance(v, float) else str(v))
    lines = [f"{seeds} seeds per map, {particles} particles, contacts from the IMU detector, robots of the zoo in turn.", "",
             "| map | runs | converged <= 8 contacts, < 0.10 m | (< 0.10 m at the first convergence) | converged at all | median contacts | median error at convergence (m) "
             "| wrong-confident (converged, > 0.5 m) | wrong top >= 0.95 (> 0.5 m, > 3 sigma) | false kidnaps | kidnap runs (tracking at the teleport) | kidnap detected <= 3 contacts (of those tracking) "
             "| re-converged | kidnap runs wrong-confident | real-time factor median / max | uniform init (s, median) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    tracked = sum(t["tracked_contacts"] for t in table)
    false_k = sum(t["false_kidnaps"] for t in table)
    for t in table:
        lines.append(f"| {t['map']} | {t['runs']} | {f(t['converged_within_8'], True)} | {f(t['converged_within_8_first'], True)} | {f(t['converged_ever'], True)} | "
                     f"{f(t['median_contacts_to_converge'])} | {f(t['median_error_at_convergence'])} | {t['wrong_confident']} | {t['wrong_top95']} | "
                     f"{t['false_kidnaps']} | {t['kidnap_runs']} ({t['kidnap_tracking_runs']}) | {f(t['kidnap_detected_within_3'], True)} | {f(t['kidnap_reconverged'], True)} | "
                     f"{t['kidnap_wrong_confident']} | "
                     f"{t['median_realtime_factor']:.3f} / {t['max_realtime_factor']:.3f} | {t['median_init_s']:.3f} |")
    if tracked:
        lines += ["", f"False kidnaps: {false_k} in {tracked} contacts after the first convergence of the un-kidnapped runs "
                      f"({100 * false_k / tracked:.1f} % per contact; stated rate of the test under the model: <= 0.7 %, 2.8 % with 5 % false detections)."]
    return "\n".join(lines) + "\n"


def figure(rows: list[dict[str, Any]], maps: list[str], path: Path) -> None:
    """Cumulative fraction of runs converged and < 0.10 m from the truth against the number of contacts (first 8), per map."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=120)
    ks = np.arange(1, WITHIN + 1)
    for m in maps:
        r = [x for x in rows if x.get("map") == m and "error" not in x]
        if not r:
            continue
        c = np.array([x["contacts_to_good"] if x.get("contacts_to_good") is not None else 10**6 for x in r])
        ax.step(ks, [(c <= k).mean() for k in ks], where="post", label=f"{m} ({len(r)} runs)")
    ax.axvline(WITHIN, color="0.6", lw=0.8, ls="--")
    ax.set_xlabel("contacts")
    ax.set_ylabel("fraction converged (< 0.10 m)")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title("Global localization by contacts: bump tours, unknown start")
    fig.tight_layout()
    from graphbounce.io.atomic import atomic_path

    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Run the evaluation (see the module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--maps", default=",".join(MAPS))
    p.add_argument("--particles", type=int, default=20000)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--out-dir", default="docs")
    p.add_argument("--cache", default="out/global-cache.jsonl")
    p.add_argument("--active-seeds", type=int, default=0, help="also run navigate --start unknown on --active-maps (seeds per map)")
    p.add_argument("--active-maps", default="room,depot")
    a = p.parse_args(argv)
    if a.active_seeds > 0:
        return main_active(a)
    maps = [m for m in a.maps.split(",") if m]
    cache = Path(a.cache)
    cache.parent.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    done: set[tuple[str, int]] = set()
    if cache.exists():
        for line in cache.read_text().splitlines():
            r = json.loads(line)
            if r.get("particles") == a.particles and "error" not in r:
                rows.append(r)
                done.add((r["map"], r["seed"]))
    jobs = [(m, s, a.seeds, a.particles) for s in range(a.seeds) for m in maps if (m, s) not in done]  # seed-major: every map gets its seeds
    print(f"{len(jobs)} jobs ({len(done)} cached)", flush=True)

    def record(r: dict[str, Any]) -> None:
        r["particles"] = a.particles
        rows.append(r)
        with cache.open("a") as fh:
            fh.write(json.dumps(r) + "\n")
        if "error" in r:
            print(f"{r['map']} seed {r['seed']}: ERROR {r['error']}", flush=True)
        else:
            k = r["kidnap"]
            print(f"{r['map']:9s} seed {r['seed']:2d} {r['robot']:10s} contacts {r['contacts']:2d} converge {r['contacts_to_converge']} "
                  f"err {r['error_at_convergence']} wrong {r['wrong_confident']} false-kid {r['false_kidnaps']} "
                  f"kidnap {None if k is None else (k['detected_after_contacts'], k['reconverged'])} rtf {r['runtime_s'] / r['duration_s']:.3f} "
                  f"job {r['job_s']:.0f}s", flush=True)

    if a.workers <= 1:
        for j in jobs:
            record(_run_job(j))
    else:
        with ProcessPoolExecutor(a.workers) as ex:
            for fut in as_completed([ex.submit(_run_job, j) for j in jobs]):
                record(fut.result())
    rows = [r for r in rows if r.get("map") in maps and r.get("seed", 10**9) < a.seeds]
    table = summarize(rows, maps)
    out = Path(a.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    from graphbounce.io.atomic import write_json, write_text

    write_json(out / "global_eval.json", {"seeds": a.seeds, "particles": a.particles, "table": table})
    # every job with its per-contact traces (the diagnosis reads these; see _truth_probe for the columns)
    write_json(out / "global_runs.json", {"trace_columns": TRACE_COLUMNS, "runs": sorted(rows, key=lambda r: (r["map"], r["seed"]))})
    write_text(out / "global_table.md", markdown(table, a.seeds, a.particles))
    figure(rows, maps, out / "global_convergence.png")
    print(markdown(table, a.seeds, a.particles))
    return 0


def main_active(a: argparse.Namespace) -> int:
    """The active-disambiguation evaluation (its own cache next to ``--cache``), against the tours' cache."""
    from graphbounce.io.atomic import write_json, write_text

    maps = [m for m in a.active_maps.split(",") if m]
    cache = Path(a.cache).with_name(Path(a.cache).stem + "-active.jsonl")
    rows: list[dict[str, Any]] = []
    if cache.exists():
        rows = [r for r in (json.loads(x) for x in cache.read_text().splitlines()) if r.get("particles") == a.particles and "error" not in r]
    done = {(r["map"], r["seed"]) for r in rows}
    tour_rows = []
    if Path(a.cache).exists():
        tour_rows = [r for r in (json.loads(x) for x in Path(a.cache).read_text().splitlines()) if r.get("particles") == a.particles]
    for s in range(a.active_seeds):
        for m in maps:
            if (m, s) in done:
                continue
            try:
                r = active_job(m, s, a.particles)
            except Exception as exc:  # noqa: BLE001 - one failed job is reported, the evaluation goes on
                r = {"map": m, "seed": s, "error": f"{type(exc).__name__}: {exc}", "trace": traceback.format_exc(limit=3)}
            r["particles"] = a.particles
            with cache.open("a") as fh:
                fh.write(json.dumps(r) + "\n")
            if "error" in r:
                print(f"active {m} seed {s}: ERROR {r['error']}", flush=True)
                continue
            rows.append(r)
            print(f"active {m:6s} seed {s:2d} confident {r['converged']} contacts {r['contacts_to_converge']} misses {r['misses']} "
                  f"err {r['error_at_convergence']} reached {r['reached']} (known start {r['known_reached']}) job {r['job_s']:.0f}+{r['known_job_s']:.0f}s",
                  flush=True)
    rows = [r for r in rows if r["map"] in maps and r["seed"] < a.active_seeds]
    md, table = active_markdown(rows, [r for r in tour_rows if r.get("seed", 10**9) < a.seeds], maps)
    out = Path(a.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "global_active.json", {"seeds": a.active_seeds, "particles": a.particles, "table": table})
    write_text(out / "global_active.md", md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
