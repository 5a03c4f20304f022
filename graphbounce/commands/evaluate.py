"""``graphbounce evaluate EST.tum REF.tum``: absolute position error, no alignment (as ``evo_ape -r trans_part``)."""

from __future__ import annotations

import argparse

from graphbounce.io.atomic import dumps


def run(args: argparse.Namespace) -> int:
    """Evaluate ``args.est`` against ``args.ref`` and print the statistics (JSON with ``--json``)."""
    from graphbounce.evaluation import evaluate_files

    res = evaluate_files(args.est, args.ref, max_dt=args.max_dt)
    if args.json:
        print(dumps({"est": args.est, "ref": args.ref, "max_dt": args.max_dt, **res.to_dict()}))
        return 0
    s = res.stats
    print(f"APE w.r.t. translation part (m), no alignment; {s['matched']} pairs within {args.max_dt} s")
    for k in ("max", "mean", "median", "min", "rmse", "sse", "std"):
        print(f"{k:>10} {s[k]:.6f}")
    h = res.heading
    print(f"heading error (deg): rmse {h['rmse'] * 57.29577951308232:.3f}, mean {h['mean'] * 57.29577951308232:.3f}, max {h['max'] * 57.29577951308232:.3f}")
    return 0
