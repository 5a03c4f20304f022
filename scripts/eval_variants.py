"""Accuracy on the variant robots: what the impact shapes, IMU stamps and IMU mount cost the smoother.

The variant draws ``random-K`` (``random_robot(K)``, K >= ``VARIANT_FIRST_SEED``) differ from the
zoo's earlier draws by the fields of ``VARIANT_RANGES`` (impact shape and restitution, IMU clock
offset and stamp jitter, IMU lever arm; topic names, storage and odometry covariance only change
how a run is written, not what it holds). Each is run twice through ``scripts/eval_zoo.py``'s job
(bump tours, estimators in-process, contacts from the IMU detector or the bumper): as drawn
(``random-K``) and with every variant field at its default (``random-K-base``: the same robot
otherwise), so the difference is what the variant fields cost. ``--before`` adds the medians of
an earlier evaluation (an ``eval_zoo.py`` or ``eval_variants.py`` JSON) as a "before" column.

Usage::

    python scripts/eval_variants.py [--variants 9-16] [--maps room,depot,warehouse] [--seeds 2]
        [--methods batch,isam2] [--before out/zoo-before/zoo.json] [--json docs/zoo-variants.json]
        [--markdown docs/zoo-variants-table.md] [--cache out/zoo-variants-after.jsonl] [--no-base]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import shlex  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import fields, replace  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

from eval_zoo import code_version, make_job, read_cache, run_jobs, summarize, zoo_maps  # noqa: E402

from graphbounce.io.atomic import write_json, write_text  # noqa: E402
from graphbounce.sim.robots import VARIANT_RANGES, RobotModel, random_robot  # noqa: E402

#: the RobotModel fields a variant draw adds (VARIANT_RANGES' keys, the lever arm as its two fields)
VARIANT_FIELDS = tuple(f.name for f in fields(RobotModel) if f.name in VARIANT_RANGES or f.name.startswith("imu_lever"))


def base_of(robot: RobotModel) -> RobotModel:
    """``robot`` with every variant field at its default (half-sine impacts, IMU on the odometry clock, at the centre)."""
    d = RobotModel()
    return replace(robot, **{f: getattr(d, f) for f in VARIANT_FIELDS})


def _cell(summary: dict[str, Any], profile: str, method: str) -> str:
    c = summary.get(profile, {}).get("methods", {}).get(method, {})
    if "median_ratio" not in c:
        return "-"
    return f"{c['median_ratio']:.2f} / {c['worst_ratio']:.2f}"


def markdown(summary: dict[str, Any], before: dict[str, Any] | None, robots: dict[str, RobotModel], methods: list[str],
             meta: dict[str, Any]) -> str:
    """The before/after table per variant: median / worst ratio to dead reckoning per method."""
    cols = []
    with_base = any(n.endswith("-base") for n in robots)
    for m in methods:
        if before is not None:
            cols.append((f"{m} before", before, m, ""))
        cols.append((f"{m} after", summary, m, ""))
        if with_base:
            cols.append((f"{m} base (variant fields off)", summary, m, "-base"))
    out = [f"Produced by `{meta['command']}` ({meta['date']}, code version {meta['code_version']}; wall {meta['wall_s'] / 60:.1f} min, "
           f"load average {meta['load']}). Bump tours on {', '.join(meta['maps'])} x {meta['seeds']} seeds per profile; ratio = APE RMSE / "
           "dead-reckoning APE RMSE, median / worst run.", "",
           "| variant | shape | IMU offset ms | jitter ms | lever arm m | bumper | " + " | ".join(c[0] for c in cols) + " |",
           "|---|---|---|---|---|---|" + "---|" * len(cols)]
    for name, r in robots.items():
        if name.endswith("-base"):
            continue
        shape = r.impact_shape + (f" e={r.restitution:g}" if r.impact_shape == "spring-damper" else "")
        arm = (r.imu_lever_x ** 2 + r.imu_lever_y ** 2) ** 0.5
        cells = [_cell(src, name + suffix, m) for _, src, m, suffix in cols]
        out.append(f"| {name} | {shape} | {r.imu_time_offset * 1e3:.1f} | {r.imu_stamp_jitter * 1e3:.2f} | {arm:.3f} | "
                   f"{'yes' if r.bumper else 'no'} | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Run the variant robots (and their bases) and write the table."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--variants", default="9-16", help="range K0-K1 of the variant draws random-K (default 9-16)")
    ap.add_argument("--maps", default="room,depot,warehouse")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--methods", default="batch,isam2")
    ap.add_argument("--no-base", action="store_true", help="skip the random-K-base runs")
    ap.add_argument("--only-base", action="store_true", help="run only the random-K-base runs")
    ap.add_argument("--before", default=None, help="an earlier eval_zoo/eval_variants JSON: its medians as the 'before' columns")
    ap.add_argument("--cache", default="out/zoo-variants-after.jsonl")
    ap.add_argument("--reuse-version", default=None,
                    help="also take cached runs of this code version (one whose changes cannot touch the runs, e.g. an edit of eval-only code)")
    ap.add_argument("--json", default=None, help="write the summary JSON here")
    ap.add_argument("--markdown", default=None, help="write the table here")
    args = ap.parse_args(argv)
    k0, k1 = (int(x) for x in args.variants.split("-"))
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    maps_all = zoo_maps()
    names = [m.strip() for m in args.maps.split(",") if m.strip()]
    robots: dict[str, RobotModel] = {}
    for k in range(k0, k1 + 1):
        r = replace(random_robot(k), name=f"random-{k}")
        if not args.only_base:
            robots[r.name] = r
        if not args.no_base:
            robots[r.name + "-base"] = replace(base_of(r), name=r.name + "-base")
    version = code_version()
    cache = Path(args.cache)
    done = read_cache(cache)
    if args.reuse_version:
        for rec in list(done.values()):
            k = json.loads(rec["key"])
            if k[0] == args.reuse_version:
                done.setdefault(json.dumps([version, *k[1:]], sort_keys=True), rec)
    jobs = [make_job(version, p, r, mname, maps_all[mname], s, methods) for p, r in robots.items() for mname in names
            for s in range(args.first_seed, args.first_seed + args.seeds)]
    todo = [j for j in jobs if j["key"] not in done]
    print(f"{len(jobs)} runs, {len(jobs) - len(todo)} cached", flush=True)
    wall = run_jobs(todo, cache, done, 1)
    results = [done[j["key"]] for j in jobs]
    summary = summarize(results, list(robots))
    before = None
    if args.before:
        b = json.loads(Path(args.before).read_text())
        before = b.get("summary", b)
    meta = {"command": shlex.join(["python", "scripts/eval_variants.py", *(argv if argv is not None else sys.argv[1:])]),
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "code_version": version, "wall_s": wall,
            "load": " ".join(f"{x:.1f}" for x in os.getloadavg()), "maps": names, "seeds": args.seeds, "methods": methods}
    md = markdown(summary, before, robots, methods, meta)
    if args.json:
        write_json(args.json, {"meta": meta, "summary": summary, "before": before, "robots": {k: v.to_meta() for k, v in robots.items()},
                               "runs": results})
    if args.markdown:
        write_text(args.markdown, md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
