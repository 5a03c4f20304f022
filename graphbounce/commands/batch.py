"""``graphbounce batch RUN... --map MAP.yaml --method M --out DIR``: localize many runs in parallel.

One TUM per run (``DIR/<run name>.tum``) and ``DIR/summary.csv`` + ``DIR/summary.json``; a failing
run is reported with its error and the others complete. Exit code 1 if any run failed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from graphbounce.commands.common import check_output_dir, warn
from graphbounce.commands.io_args import read_kwargs, resolve_profile
from graphbounce.commands.localize import options_from_args
from graphbounce.errors import EXIT_ERROR
from graphbounce.io.atomic import dumps
from graphbounce.runner import RunJob, localize_run_job, run_batch, write_summary


def job_names(paths: list[str]) -> list[str]:
    """Unique, file-system-safe names of the runs (bag folder or file stem; ``_2``, ``_3`` on clashes)."""
    names: list[str] = []
    seen: dict[str, int] = {}
    for p in paths:
        base = Path(p.rstrip("/")).name
        for ext in (".bag", ".mcap", ".db3"):
            if base.endswith(ext):
                base = base[: -len(ext)]
        base = "".join(c if (c.isalnum() or c in "-_.") else "_" for c in base) or "run"
        seen[base] = seen.get(base, 0) + 1
        names.append(base if seen[base] == 1 else f"{base}_{seen[base]}")
    return names


def run(args: argparse.Namespace) -> int:
    """Build one :class:`graphbounce.runner.RunJob` per run, run them, write the summary."""
    profile = resolve_profile(args)  # --params/--set; fills --robot-radius and topics left unset
    out_dir = check_output_dir(args.out, "--out")
    out_dir.mkdir(parents=True, exist_ok=True)
    opts = options_from_args(args)
    options = {"seed": opts.seed, "pf_state": opts.pf_state, "particles": opts.particles, "contact_source": opts.contact_source,
               **profile.localize_configs()}
    read = read_kwargs(args)
    jobs = [
        RunJob(name=n, run=str(p), map=str(args.map), method=args.method, out_dir=str(out_dir), robot_radius=args.robot_radius if args.radius_given else None, default_radius=float(args.robot_radius),
               options=options, read=read)
        for n, p in zip(job_names(list(args.runs)), args.runs)
    ]
    rows = run_batch(jobs, localize_run_job, scheduler=args.scheduler, workers=args.workers,
                     progress=not args.no_progress, desc=f"localize ({args.method})")
    csv_path, json_path = write_summary(rows, out_dir, meta={"method": args.method, "map": str(args.map)})
    failed = [r for r in rows if not r.get("ok")]
    for r in rows:
        for message in r.get("warnings") or ():
            warn("batch", f"{r['job']}: {message}")
    if args.json:
        print(dumps({"runs": len(rows), "ok": len(rows) - len(failed), "failed": len(failed), "summary_csv": str(csv_path),
                     "summary_json": str(json_path), "rows": [{k: v for k, v in r.items() if k != "traceback"} for r in rows]}))
    else:
        for r in rows:
            if r.get("ok"):
                extra = f"  rmse {r['rmse']:.3f} m" if "rmse" in r else ""
                print(f"ok     {r['job']}: {r['poses']} poses, {r['contacts_used']}/{r['contacts_detected']} contacts, {r['runtime_s']:.2f} s{extra}")
            else:
                print(f"FAILED {r['job']}: {r['error']}")
        print(f"{len(rows) - len(failed)} of {len(rows)} runs ok; summary {csv_path}, {json_path}")
    if failed:
        print(f"graphbounce batch: error: {len(failed)} of {len(rows)} runs failed (each run's error: {csv_path})", file=sys.stderr)
        return EXIT_ERROR
    return 0
