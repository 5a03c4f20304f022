"""Before/after table of the filter baselines (pose-PF, EKF) from two ``scripts/eval_zoo.py`` JSON files.

Per profile: median and worst ratio to dead reckoning and ANEES (with the 95 % band for the runs
counted), of the runs both files share (same profile, map and seed) and, for the after file, of
all its runs. Prints Markdown.

    python scripts/compare_zoo_filters.py BEFORE.json AFTER.json
"""

from __future__ import annotations

import json
import sys
from typing import Any, Sequence

import numpy as np
from scipy.stats import chi2

TARGETS = {"pf": 0.45, "ekf": 0.80}
LABELS = {"pf": "pose-PF", "ekf": "EKF"}


def _cells(runs: list[dict[str, Any]], method: str) -> dict[str, Any] | None:
    ok = [r["methods"][method] for r in runs if "ratio" in r["methods"].get(method, {})]
    if not ok:
        return None
    ratios = np.array([x["ratio"] for x in ok])
    nees = np.array([x["nees"] for x in ok if x.get("nees") is not None])
    m = len(nees)
    lo, hi = chi2.ppf(0.025, 2 * m) / m, chi2.ppf(0.975, 2 * m) / m
    anees = float(nees.mean()) if m else float("nan")
    return {"n": len(ok), "median": float(np.median(ratios)), "worst": float(ratios.max()), "anees": anees,
            "in_band": bool(lo <= anees <= hi)}


def _fmt(c: dict[str, Any] | None, method: str) -> str:
    if c is None:
        return "-"
    mark = " ✗" if c["median"] > TARGETS[method] else ""
    return f"{c['median']:.2f} / {c['worst']:.2f}{mark} | {c['anees']:.2f} {'✓' if c['in_band'] else '✗'}"


def main(argv: Sequence[str] | None = None) -> int:
    """Print the before/after Markdown tables."""
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 2:
        print(__doc__, file=sys.stderr)
        return 1
    before, after = (json.load(open(p)) for p in args)
    key = lambda r: (r["profile"], r["map"], r["seed"])  # noqa: E731
    bk = {key(r): r for r in before["runs"] if "error" not in r}
    ak = {key(r): r for r in after["runs"] if "error" not in r}
    shared = sorted(set(bk) & set(ak))
    profiles = list(dict.fromkeys(r["profile"] for r in after["runs"]))
    for method in ("pf", "ekf"):
        print(f"\n**{LABELS[method]}** (target median <= {TARGETS[method]}): median / worst ratio | ANEES (✓ in the 95 % band)\n")
        print("| profile | runs shared / all | before ratio (shared) | before ANEES | after ratio (shared) | after ANEES | after ratio (all) | after ANEES (all) |")
        print("|---|---|---|---|---|---|---|---|")
        meet = [0, 0, 0]
        band = [0, 0, 0]
        for p in profiles:
            cs = [_cells([bk[k] for k in shared if k[0] == p], method), _cells([ak[k] for k in shared if k[0] == p], method),
                  _cells([r for k, r in ak.items() if k[0] == p], method)]
            for i, c in enumerate(cs):
                if c:
                    meet[i] += c["median"] <= TARGETS[method]
                    band[i] += c["in_band"]
            n_sh = cs[1]["n"] if cs[1] else 0
            n_all = cs[2]["n"] if cs[2] else 0
            print(f"| {p} | {n_sh} / {n_all} | {_fmt(cs[0], method)} | {_fmt(cs[1], method)} | {_fmt(cs[2], method)} |")
        n = len(profiles)
        print(f"| **profiles meeting the target / ANEES in band** | | {meet[0]}/{n} | {band[0]}/{n} | {meet[1]}/{n} | {band[1]}/{n} | "
              f"{meet[2]}/{n} | {band[2]}/{n} |")
    print(f"\nshared runs: {len(shared)}; after runs: {len(ak)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
