"""``graphbounce view FILE.rrd``: open a recording in the bundled rerun viewer (or screenshot it headless).

Without options this starts the viewer binary shipped in the rerun-sdk wheel on FILE.rrd, its local
server bound to 127.0.0.1, and waits until the window is closed. ``--web`` serves the web viewer on
http://127.0.0.1:PORT instead (no display needed); ``--screenshot PNG`` renders headless (``--time``
sets the cursor, ``--view`` picks one view); ``--summary`` prints the entities with their row counts.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from graphbounce.commands.common import check_output_file, warn
from graphbounce.errors import ConfigError, GraphBounceError


def _window_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ConfigError(f"--window-size must look like 1600x900, got {text!r}") from None
    if not (200 <= w <= 8000 and 200 <= h <= 8000):
        raise ConfigError(f"--window-size must be between 200x200 and 8000x8000, got {text!r}")
    return w, h


def parse_time(text: str) -> tuple[float, bool]:
    """``--time`` as (seconds, relative): ``T`` is a stamp in s, ``+S`` S seconds after the start."""
    t = text.strip()
    try:
        return float(t.lstrip("+")), t.startswith("+")
    except ValueError:
        raise ConfigError(f"--time must be a number of seconds T or +S, got {text!r}") from None


def warn_time_outside(path: Path, text: str) -> None:
    """Warn (one line) when ``--time`` lies outside the recording's time range, where the viewer shows nothing.

    Raises:
        ConfigError: if the recording has no time line at all (a plan's recording is static): no cursor to set.
    """
    from graphbounce.viz.rerun_log import TIMELINE, rrd_time_range

    value, relative = parse_time(text)
    span = rrd_time_range(path, TIMELINE)
    if span is None:
        raise ConfigError(f"--time {text}: {path} has no '{TIMELINE}' time line (nothing in it is logged over time); drop --time")
    lo, hi = span
    t = lo + value if relative else value
    if not (lo - 1e-6 <= t <= hi + 1e-6):
        warn("view", f"--time {text} is outside the recording ({lo:.3f} .. {hi:.3f} s, i.e. +0 .. +{hi - lo:.3f}); "
                     "the views will show nothing that is logged over time")


def run(args: argparse.Namespace) -> int:
    """Open, screenshot or summarise ``args.rrd``; raises GraphBounceError (exit 1) if the file is missing or unreadable."""
    path = Path(args.rrd)
    if not path.is_file():
        raise GraphBounceError(f"{path}: recording not found (write one with --rrd FILE.rrd on localize, plan or navigate)")
    if path.suffix != ".rrd":
        raise GraphBounceError(f"{path}: not a rerun recording (expected a .rrd file)")
    from graphbounce.viz import rerun_log as rl

    if args.summary:
        for entity, comps in sorted(rl.rrd_entities(path).items()):
            counts = ", ".join(f"{c}={n}" for c, n in sorted(comps.items()))
            print(f"{entity}: {counts}")
        return 0
    check_output_file(args.screenshot, "--screenshot", suffix=".png")
    if args.time is not None:
        if not args.screenshot:
            warn("view", "--time only applies with --screenshot; ignored")
        else:
            warn_time_outside(path, args.time)
    if args.screenshot:
        size = _window_size(args.window_size)
        reason = rl.headless_viewer_unavailable()
        if reason:
            raise GraphBounceError(f"cannot render headless: {reason}")
        t0 = time.perf_counter()
        out = rl.screenshot_recording(path, args.screenshot, t=args.time, view=args.view, window_size=size)
        print(f"screenshot {out} ({time.perf_counter() - t0:.1f} s)")
        return 0
    if args.web:
        return rl.open_viewer(path, web=True, web_port=args.web_port)
    print(f"opening {path} in the rerun viewer (close the window to return)")
    return rl.open_viewer(path)
