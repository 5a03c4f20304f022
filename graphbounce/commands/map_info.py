"""``graphbounce map-info``: print a map's size, bounds, free fraction and ESDF range."""

from __future__ import annotations

import argparse

from graphbounce.core.esdf import build_esdf
from graphbounce.core.maps import load_map
from graphbounce.io.atomic import dumps


def run(args: argparse.Namespace) -> int:
    """Load ``args.map``, build its ESDF and print the summary (JSON with ``--json``)."""
    esdf = build_esdf(load_map(args.map), robot_radius=args.robot_radius)
    s = esdf.summary()
    if args.json:
        print(dumps(s))
        return 0
    print(f"map          {args.map}")
    print(f"size         {s['width_cells']} x {s['height_cells']} cells, {s['width_m']:.2f} x {s['height_m']:.2f} m")
    print(f"resolution   {s['resolution']} m/cell")
    print(f"origin       x={s['origin'][0]:.3f} m, y={s['origin'][1]:.3f} m, yaw={s['origin'][2]:.3f} rad")
    b = s["bounds"]
    print(f"bounds       x [{b[0]:.2f}, {b[2]:.2f}] m, y [{b[1]:.2f}, {b[3]:.2f}] m (map frame)")
    print(f"free         {100 * s['free_fraction']:.1f} % of cells for a robot of radius {s['robot_radius']} m")
    print(f"obstacle     {100 * s['obstacle_fraction']:.1f} % (occupied + unknown)")
    print(f"ESDF range   [{s['esdf_min']:.3f}, {s['esdf_max']:.3f}] m")
    return 0
