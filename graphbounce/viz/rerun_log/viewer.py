"""Reading recordings back and viewing them: entity counts, the bundled viewer, merging, headless screenshots."""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from graphbounce.errors import GraphBounceError
from graphbounce.viz.rerun_log.entities import TIMELINE


def rrd_entities(path: str | Path, recording_id: str | None = None) -> dict[str, dict[str, int]]:
    """Entities of an .rrd with, per component column, the number of rows (temporal + static) logged.

    Args:
        path: the recording file.
        recording_id: count only this recording of a file holding several (e.g. the demo's
            ``localization``, ``plan`` and ``navigation``); default: all of them together.

    Returns:
        {entity_path: {component: rows}}; raises GraphBounceError if the file is missing or unreadable,
        or holds no recording ``recording_id``.
    """
    p = Path(path)
    if not p.is_file():
        raise GraphBounceError(f"{p}: recording not found")
    from rerun.chunk import RrdReader

    try:
        reader = RrdReader(p)
        stores = [r for r in reader.recordings() if recording_id is None or r.recording_id == recording_id]
        chunks = [ch for r in stores for ch in reader.store(store=r).stream().to_chunks()]
    except Exception as exc:  # rerun raises its own error types
        raise GraphBounceError(f"{p}: cannot read rerun recording ({exc})") from exc
    if not stores and recording_id is not None:
        raise GraphBounceError(f"{p}: no recording {recording_id!r} (recordings: {[r.recording_id for r in reader.recordings()]})")
    out: dict[str, dict[str, int]] = {}
    for ch in chunks:
        batch = ch.to_record_batch()
        ent = out.setdefault(ch.entity_path.lstrip("/"), {})
        for field in batch.schema:
            meta = field.metadata or {}
            comp = meta.get(b"rerun:component")
            if comp is None:
                continue
            ent[comp.decode()] = ent.get(comp.decode(), 0) + batch.num_rows
    return out


def rrd_time_range(path: str | Path, timeline: str = TIMELINE) -> tuple[float, float] | None:
    """First and last stamp (s) on ``timeline`` over every chunk of an .rrd, or None if nothing is logged on it.

    Timestamps come back as Unix seconds and durations as seconds: the units of ``HeadlessViewer.set_time``.
    """
    from rerun.chunk import RrdReader

    lo, hi = float("inf"), float("-inf")
    for chunk in RrdReader(Path(path)).store().stream().to_chunks():
        batch = chunk.to_record_batch()
        for i, f in enumerate(batch.schema):
            meta = f.metadata or {}
            if batch.num_rows == 0 or meta.get(b"rerun:kind") != b"index" or meta.get(b"rerun:index_name", b"").decode() != timeline:
                continue
            ns = batch.column(i).cast("int64").to_numpy()
            lo, hi = min(lo, float(ns.min()) * 1e-9), max(hi, float(ns.max()) * 1e-9)
    return (lo, hi) if lo <= hi else None


def viewer_executable() -> Path:
    """The rerun viewer binary bundled with the rerun-sdk wheel (not the Python wrapper script on PATH)."""
    import rerun_cli

    exe = Path(rerun_cli.__file__).with_name("rerun")
    if not exe.is_file():
        raise GraphBounceError(f"rerun viewer binary not found at {exe} (is rerun-sdk installed?)")
    return exe


def open_viewer(path: str | Path, web: bool = False, web_port: int = 9090, extra_args: Sequence[str] = ()) -> int:
    """Open ``path`` (.rrd) in the bundled rerun viewer and wait until it exits; returns its exit code.

    The viewer's gRPC server is bound to 127.0.0.1 (rerun listens on all interfaces by default).
    With ``web`` the web viewer is served on http://127.0.0.1:``web_port`` instead of a native window.

    Raises:
        GraphBounceError: if the file is missing or is not an .rrd, or there is no display for a window.
    """
    import subprocess

    p = Path(path)
    if not p.is_file():
        raise GraphBounceError(f"{p}: recording not found (write one with --rrd FILE.rrd)")
    if p.suffix not in (".rrd", ".rbl"):
        raise GraphBounceError(f"{p}: not a rerun recording (expected a .rrd file)")
    exe = str(viewer_executable())
    if web:
        cmd = [exe, "--web-viewer", "--bind", "127.0.0.1", "--port", str(_free_port()), "--web-viewer-port", str(int(web_port)), *extra_args, str(p)]
        print(f"serving {p} at http://127.0.0.1:{int(web_port)} (Ctrl-C to stop)", file=sys.stderr)
    else:
        if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise GraphBounceError(
                "no display (DISPLAY/WAYLAND_DISPLAY unset) for the viewer window: use --web (browser), "
                "--screenshot PNG (headless) or --summary"
            )
        cmd = [exe, "--bind", "127.0.0.1", "--port", "auto", *extra_args, str(p)]
    try:
        return subprocess.call(cmd)
    except KeyboardInterrupt:
        return 130


def merge_recordings(paths: Sequence[str | Path], out: str | Path) -> Path:
    """Merge .rrd files (e.g. a localization, a plan and a navigation recording) into one file ``out``.

    Uses the bundled ``rerun rrd merge``; each recording keeps its id and its application's blueprint,
    and the viewer lists them side by side. Writes ``out.part`` and renames it on success.

    Raises:
        GraphBounceError: if an input is missing or the merge fails (with rerun's message).
    """
    import subprocess

    srcs = [Path(p) for p in paths]
    missing = [str(p) for p in srcs if not p.is_file()]
    if missing:
        raise GraphBounceError(f"cannot merge: recording(s) not found: {', '.join(missing)}")
    target = Path(out)
    if target.suffix != ".rrd":
        raise GraphBounceError(f"{target}: a rerun recording must end in .rrd")
    target.parent.mkdir(parents=True, exist_ok=True)
    part = target.with_name(target.name + ".part.rrd")
    res = subprocess.run([str(viewer_executable()), "rrd", "merge", "-o", str(part), *map(str, srcs)], capture_output=True, text=True)
    if res.returncode != 0 or not part.is_file():
        part.unlink(missing_ok=True)
        raise GraphBounceError(f"rerun rrd merge failed ({res.returncode}): {res.stderr.strip()[-500:]}")
    os.replace(part, target)
    return target


def headless_viewer_unavailable() -> str | None:
    """Why the headless viewer cannot run here, or None if it can.

    The native viewer needs a Vulkan loader (``libvulkan1``) and a Vulkan driver; without a GPU that
    is Mesa's software rasterizer lavapipe (``mesa-vulkan-drivers``). The GL path panics headless.
    """
    import ctypes.util
    import glob

    try:
        viewer_executable()
    except GraphBounceError as exc:
        return str(exc)
    if ctypes.util.find_library("vulkan") is None and not glob.glob("/usr/lib/*/libvulkan.so.1"):
        return "no Vulkan loader (install the Debian package libvulkan1)"
    icds = glob.glob("/usr/share/vulkan/icd.d/*.json") + glob.glob("/etc/vulkan/icd.d/*.json")
    if not icds and not os.environ.get("VK_ICD_FILENAMES") and not os.environ.get("VK_DRIVER_FILES"):
        return "no Vulkan driver (install the Debian package mesa-vulkan-drivers for the lavapipe software rasterizer)"
    return None


def _free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class HeadlessViewer:
    """The real rerun viewer, headless (offscreen, software Vulkan is fine), driven by ``ViewerClient``.

    Starts the bundled viewer binary directly (not the ``rerun`` wrapper script) in its own process
    group with its gRPC server bound to 127.0.0.1 on a free port, and ends it by that process group.

    Example::

        with HeadlessViewer(window_size=(1600, 900)) as v:
            v.open("run.rrd")
            v.set_time(1005.0)
            v.screenshot("map.png", view="map")

    Args:
        window_size: (width, height) of the offscreen window in logical points.
        timeout_s: how long to wait for start-up and for a recording to load.
        log_path: file receiving the viewer's stdout/stderr (default: a temporary file).
    """

    def __init__(self, window_size: tuple[int, int] = (1600, 900), timeout_s: float = 60.0, log_path: str | Path | None = None) -> None:
        self.window_size = window_size
        self.timeout_s = timeout_s
        self.log_path = Path(log_path) if log_path is not None else None
        self.port = 0
        self.proc: Any = None
        self.client: Any = None
        self.store_id: str | None = None
        self.started_at = 0.0

    def __enter__(self) -> "HeadlessViewer":
        self.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    def start(self) -> None:
        """Start the viewer and wait until its control API answers.

        Raises:
            GraphBounceError: if the viewer exits or does not answer within ``timeout_s`` (the message
                includes the tail of its log).
        """
        import subprocess
        import tempfile
        import time

        from rerun.experimental import ViewerClient

        reason = headless_viewer_unavailable()
        if reason:
            raise GraphBounceError(f"headless rerun viewer unavailable: {reason}")
        if self.log_path is None:
            fd, name = tempfile.mkstemp(prefix="rerun-viewer-", suffix=".log")
            os.close(fd)
            self.log_path = Path(name)
        self.port = _free_port()
        env = dict(os.environ, RERUN_APP_ONLY="true")
        if not env.get("XDG_RUNTIME_DIR"):
            env["XDG_RUNTIME_DIR"] = tempfile.mkdtemp(prefix="rerun-xdg-")
        w, h = self.window_size
        cmd = [str(viewer_executable()), "--headless", "--bind", "127.0.0.1", "--port", str(self.port), "--hide-welcome-screen",
               "--window-size", f"{w}x{h}"]
        with open(self.log_path, "wb") as log:
            self.proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env, start_new_session=True)
        deadline = time.monotonic() + self.timeout_s
        last: Exception | None = None
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise GraphBounceError(f"rerun viewer exited with code {self.proc.returncode}: {self.log_tail()}")
            try:
                client = ViewerClient.connect(f"rerun+http://127.0.0.1:{self.port}/proxy")
                client.get_state()
                self.client = client
                self.started_at = time.monotonic()
                return
            except Exception as exc:  # not listening yet
                last = exc
                time.sleep(0.25)
        self.stop()
        raise GraphBounceError(f"rerun viewer did not answer within {self.timeout_s:.0f} s ({last}): {self.log_tail()}")

    def log_tail(self, chars: int = 2000) -> str:
        """The last ``chars`` characters of the viewer's log."""
        if self.log_path is None or not self.log_path.is_file():
            return ""
        return self.log_path.read_bytes()[-chars:].decode(errors="replace")

    def open(self, path: str | Path) -> str:
        """Open a recording and wait until it has loaded (timelines present, nothing loading); returns its store id."""
        import time

        p = Path(path).resolve()
        if not p.is_file():
            raise GraphBounceError(f"{p}: recording not found")
        res = self.client.open(str(p))
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            st = self.client.get_state()
            rec = next((r for r in st.recordings if r.store_id in res.store_ids), None)
            if not st.loading and rec is not None and rec.timelines:
                self.store_id = rec.store_id
                return rec.store_id
            time.sleep(0.2)
        raise GraphBounceError(f"{p}: viewer did not finish loading within {self.timeout_s:.0f} s")

    def timeline(self, name: str = TIMELINE) -> Any:
        """The loaded recording's time line ``name`` (``ViewerClient`` Timeline: time_type, start, end in ns or steps)."""
        st = self.client.get_state()
        rec = next((r for r in st.recordings if r.store_id == self.store_id), None)
        tl = None if rec is None else next((x for x in rec.timelines if x.name == name), None)
        if tl is None:
            raise GraphBounceError(f"the recording has no time line {name!r}")
        return tl

    def set_time(self, t: float | str, timeline: str = TIMELINE, kind: str = "auto") -> None:
        """Put the time cursor on ``timeline`` and pause.

        Args:
            t: the stamp in seconds (the run's own), or ``"+S"``: S seconds after the time line's first stamp.
            kind: ``duration``, ``timestamp``, ``sequence`` or ``auto`` (the time line's own type).
        """
        relative = isinstance(t, str) and t.strip().startswith("+")
        value = float(str(t).strip().lstrip("+")) if isinstance(t, str) else float(t)
        if kind == "auto" or relative:
            tl = self.timeline(timeline)
            kind = tl.time_type if kind == "auto" else kind
            if relative:
                value += (tl.start or 0) / (1.0 if kind == "sequence" else 1e9)
        t = value
        if kind == "sequence":
            self.client.set_time(timeline, sequence=int(t), play_state="paused", recording=self.store_id)
        elif kind == "timestamp":
            self.client.set_time(timeline, timestamp=float(t), play_state="paused", recording=self.store_id)
        else:
            self.client.set_time(timeline, duration=float(t), play_state="paused", recording=self.store_id)

    def views(self) -> list[Any]:
        """The views of the current blueprint (``ViewerClient`` View records: view_id, view_class, name, reports)."""
        return list(self.client.get_state().views)

    def screenshot(self, path: str | Path, view: str | None = None) -> Path:
        """Save a PNG of the whole window, or of the first view whose name starts with ``view``.

        Raises:
            GraphBounceError: if no such view exists or the view reports an error.
        """
        out = Path(path).resolve()
        out.parent.mkdir(parents=True, exist_ok=True)
        view_id = None
        if view is not None:
            match = [v for v in self.views() if v.name.startswith(view)]
            if not match:
                raise GraphBounceError(f"no view named {view!r}; views: {[v.name for v in self.views()]}")
            errors = [r.summary for r in match[0].reports if r.severity == "error"]
            if errors:
                raise GraphBounceError(f"view {match[0].name!r} reports errors: {errors}")
            view_id = match[0].view_id
        self.client.save_screenshot(str(out), view_id=view_id)
        return out

    def stop(self) -> None:
        """End the viewer by its process group (SIGTERM, then SIGKILL after 10 s)."""
        import signal
        import subprocess

        self.client = None
        if self.proc is None:
            return
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGTERM)
                self.proc.wait(10)
            except ProcessLookupError:
                pass
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(10)
        self.proc = None


NOTIFICATIONS_S = 16.0  # the viewer's start-up notifications (top right) are gone this long after start


def screenshot_recording(
    rrd: str | Path,
    png: str | Path,
    t: float | str | None = None,
    view: str | None = None,
    window_size: tuple[int, int] = (1600, 900),
    settle_s: float | None = None,
    kind: str = "auto",
) -> Path:
    """Open ``rrd`` in a headless viewer, set the time (see :meth:`HeadlessViewer.set_time`), and save a PNG of the window or one view.

    Args:
        view: screenshot only the view whose name starts with this (e.g. ``"map"``), else the window.
        settle_s: wait this long after start-up before the screenshot; default: for the whole window
            until the start-up notifications, drawn over the top right, have faded
            (:data:`NOTIFICATIONS_S`), for a view none (the map view sits on the left).
    """
    import time

    with HeadlessViewer(window_size=window_size) as v:
        v.open(rrd)
        if t is not None:
            v.set_time(t, kind=kind)
        wait = (NOTIFICATIONS_S if view is None else 0.0) if settle_s is None else settle_s
        remaining = v.started_at + wait - time.monotonic()
        if remaining > 0:
            time.sleep(remaining)
        return v.screenshot(png, view=view)

