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

from graphbounce.errors import ConfigError, GraphBounceError


def _window_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ConfigError(f"--window-size must look like 1600x900, got {text!r}") from None
    if not (200 <= w <= 8000 and 200 <= h <= 8000):
        raise ConfigError(f"--window-size must be between 200x200 and 8000x8000, got {text!r}")
    return w, h


def run(args: argparse.Namespace) -> int:
    """Open, screenshot or summarise ``args.rrd``; raises GraphBounceError (exit 1) if the file is missing or unreadable."""
    path = Path(args.rrd)
    if not path.is_file():
        raise GraphBounceError(f"{path}: recording not found (write one with --rrd FILE.rrd on localize, plan or navigate)")
    if path.suffix != ".rrd":
        raise GraphBounceError(f"{path}: not a rerun recording (expected a .rrd file)")
    from graphbounce.viz import rerun_log as rl

    if getattr(args, "summary", False):
        for entity, comps in sorted(rl.rrd_entities(path).items()):
            counts = ", ".join(f"{c}={n}" for c, n in sorted(comps.items()))
            print(f"{entity}: {counts}")
        return 0
    png = getattr(args, "screenshot", None)
    if png:
        size = _window_size(getattr(args, "window_size", "1600x900"))
        reason = rl.headless_viewer_unavailable()
        if reason:
            raise GraphBounceError(f"cannot render headless: {reason}")
        t0 = time.perf_counter()
        out = rl.screenshot_recording(path, png, t=getattr(args, "time", None), view=getattr(args, "view", None), window_size=size)
        print(f"screenshot {out} ({time.perf_counter() - t0:.1f} s)")
        return 0
    if getattr(args, "web", False):
        return rl.open_viewer(path, web=True, web_port=getattr(args, "web_port", 9090))
    print(f"opening {path} in the rerun viewer (close the window to return)")
    return rl.open_viewer(path)
