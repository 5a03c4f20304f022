"""A steppable blind-robot simulator: velocity commands in, odometry and IMU out, physical contacts.

The robot is a disc whose centre moves in the ESDF of a *physics* world (which may differ from the
map an estimator uses). Each physics step (default 1 kHz) the wheels track the commanded body
twist with bounded acceleration; omni drive follows (vx, vy, wz), diff drive (vx, 0, wz).

Contacts (paper Sec. V-B, Fig. 5). The robot centre never goes below ESDF 0: when the centre
approaching at normal speed ``v_n`` comes within ``v_n * stop_time / 2`` of the contact surface,
an impact starts: the normal velocity follows a half-sine deceleration to zero over ``stop_time``
(peak ``pi/2 * v_n / stop_time`` along the outward normal, e.g. 24 m/s^2 at 0.3 m/s), so the
robot comes to rest with its centre on ESDF 0; any residual overshoot is projected out along the
ESDF gradient. Other pulse shapes (``impact_shape``: triangular, sawtooth, two-stage, a
spring-damper that bounces the robot back off the wall; :mod:`graphbounce.sim.impacts`) start the
impact at their own stopping distance. The wall is frictionless by default (the paper's assumption): the tangential velocity is kept;
``wall_friction`` > 0 adds a Coulomb tangential impulse during the impact (tilting the spike by
up to atan(mu) from the normal).
While resting on a surface the inward component of the motion is blocked (the wheels stall).
A second surface met during an impact or while resting (sliding into a concave corner) blocks the
motion into it at once; if it is hit faster than 0.05 m/s at more than 30 degrees from the current
normal it is logged as a contact too (a hard hit: its IMU impulse lasts one physics step).
The IMU additionally sees a decaying chassis ringing after the pulse (``ring_*``; mount vibration
of sub-0.1 mm amplitude, not applied to the centre), and with ``wheel_slip`` the wheels keep
turning for ``slip_time`` after the impact (their normal speed decaying, or at full speed with
``slip_mode="full"``), so the odometry reports motion that did not happen.

Sensors (odometry, IMU, bumper) are modelled in :mod:`graphbounce.sim.sensors`, which reads the
per-step buffer this module writes (true pose and velocity, measured twist, dead-reckoned odom pose).

Fast path: while the robot is free, a constant command is integrated in closed form over up to
2000 steps at once (numpy), the ESDF is queried for all of them, and the chunk is cut at the first
step that starts an impact; contact phases run a tight scalar loop.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np

from graphbounce.core.esdf import ESDF
from graphbounce.errors import ConfigError
from graphbounce.run import Contacts, ImuSeries, OdomSeries, PoseSeries, Run, SensorBatch
from graphbounce.sim.config import SimConfig
from graphbounce.sim.impacts import MIN_RESTITUTION, peak_factor, speed_fraction, stop_fraction
from graphbounce.sim.sensors import (
    FLAG, MVX, MVY, MW, NCOL, OTH, OX, OY, PX, PY, TH, VX, VY, W, OdometryErrors, SensorModel,
)

Drive = Literal["omni", "diff"]

_CHUNK = 2000
_SECOND_HIT_SPEED = 0.05  # m/s: pressing into another surface faster than this is a new (hard) contact
_SECOND_HIT_COS = math.cos(math.radians(30.0))


class _Impact:
    """An impact in progress: onset step, approach speed, outward normal, its contact record and,
    for a spring-damper rebound, the phase after the first pulse ("pulse", "return", "settle")."""

    __slots__ = ("k0", "vn0", "nx", "ny", "record", "phase", "sub_k0", "sub_v")

    def __init__(self, k0: int, vn0: float, nx: float, ny: float, record: dict[str, Any] | None) -> None:
        self.k0 = k0
        self.vn0 = vn0
        self.nx = nx
        self.ny = ny
        self.record = record
        self.phase = "pulse"
        self.sub_k0 = k0  # onset step of the second (settling) pulse of a rebound
        self.sub_v = 0.0  # its approach speed (m/s)


class Simulator:
    """A robot driven by velocity commands in a physics-world ESDF.

    Args:
        esdf: the physics world (its robot radius is the robot's radius).
        config: simulator parameters.
        rng: randomness (a Generator or an int seed); per-run errors are drawn here.
        start_pose: true start (x, y, yaw) in ``map`` (m, rad); must be free (ESDF > 0).
        drive: "omni" (mecanum, holonomic) or "diff" (differential drive, no lateral command).

    Raises:
        ConfigError: bad drive name or a start pose that is not in free space.
    """

    def __init__(
        self,
        esdf: ESDF,
        config: SimConfig | None = None,
        rng: np.random.Generator | int | None = None,
        start_pose: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0),
        drive: Drive = "omni",
    ) -> None:
        if drive not in ("omni", "diff"):
            raise ConfigError(f"simulator drive must be 'omni' or 'diff', got {drive!r}")
        self.esdf = esdf
        self.config = cfg = config or SimConfig()
        self.drive: Drive = drive
        gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        g_err, g_odom, g_imu, g_ring = gen.spawn(4)
        start = np.asarray(start_pose, dtype=float).reshape(3)
        d0 = float(esdf.value(start[:2]))
        if not np.all(np.isfinite(start)) or d0 <= 0.0:
            raise ConfigError(
                f"simulator start pose {tuple(np.round(start, 3))} is not in free space of {esdf.map.source} "
                f"(ESDF {d0:.3f} m for robot radius {esdf.robot_radius} m; expected > 0)"
            )
        self.errors = OdometryErrors.draw(cfg, g_err)
        # the stamp-jitter stream is spawned only when used: the other streams stay those of a run without it
        g_jit = gen.spawn(1)[0] if cfg.imu_stamp_jitter > 0.0 else None
        self.sensors = SensorModel(cfg, self.errors, g_odom, g_imu, drive, g_jit)
        self._ring_rng = g_ring
        self._dt = 1.0 / cfg.physics_rate_hz
        # distance per approach speed and stop time over which an impact stops the robot
        self._stop_frac = 0.5 if cfg.impact_shape == "half-sine" else stop_fraction(cfg.impact_shape, cfg.restitution)
        self._gt_every = int(round(cfg.physics_rate_hz / cfg.gt_rate_hz))
        self.start_pose = start.copy()
        self._buf = np.zeros((4096, NCOL))
        self._buf[0, PX:TH + 1] = start
        self._buf[0, OX:OTH + 1] = cfg.odom_start
        self._k = 0
        # state (python floats for the scalar loop)
        self._p = [float(start[0]), float(start[1])]
        self._th = float(start[2])
        self._vb = [0.0, 0.0]  # wheel body velocity (m/s)
        self._w = 0.0
        self._v = [0.0, 0.0]  # actual world velocity during the last step
        self._impact: _Impact | None = None
        self._in_contact = False
        self._rest_normal = (0.0, 0.0)
        self.contacts: list[dict[str, Any]] = []
        self._odom_next = 0
        self._imu_next = 0

    # --- state ---------------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Current absolute time (s)."""
        return self.config.t0 + self._k * self._dt

    @property
    def steps(self) -> int:
        """Physics steps taken."""
        return self._k

    @property
    def pose(self) -> np.ndarray:
        """True pose (x, y, yaw) in ``map`` (m, rad)."""
        return np.array([self._p[0], self._p[1], self._th])

    @property
    def velocity(self) -> np.ndarray:
        """True world-frame velocity (vx, vy) (m/s) and yaw rate (rad/s) as (3,)."""
        return np.array([self._v[0], self._v[1], self._w])

    @property
    def contact_now(self) -> bool:
        """True while an impact is in progress or the robot rests against a surface (ground truth)."""
        return self._impact is not None or self._in_contact

    @property
    def clearance(self) -> float:
        """Physics-world ESDF (m) at the true centre."""
        return float(self.esdf.query_scalar(self._p[0], self._p[1])[0])

    # --- commands ------------------------------------------------------------------------------------
    def step_command(self, vx: float, vy: float, wz: float, duration: float) -> None:
        """Hold the body-frame velocity command for ``duration`` seconds (rounded to physics steps).

        Args:
            vx, vy: commanded body-frame linear velocity (m/s); ``vy`` is ignored for diff drive.
            wz: commanded yaw rate (rad/s).
            duration: seconds (>= 0).
        """
        if not (math.isfinite(vx) and math.isfinite(vy) and math.isfinite(wz) and math.isfinite(duration)) or duration < 0:
            raise ConfigError(f"step_command: finite command and duration >= 0 expected, got ({vx}, {vy}, {wz}, {duration})")
        if self.drive == "diff":
            vy = 0.0
        n = int(round(duration / self._dt))
        done = 0
        while done < n:
            if self._impact is not None or self._in_contact:
                self._scalar_step(vx, vy, wz)
                done += 1
                continue
            m = min(n - done, _CHUNK)
            acc = self._free_chunk(vx, vy, wz, m)
            done += acc
            if acc < m:
                self._scalar_step(vx, vy, wz)
                done += 1

    def stop(self, duration: float) -> None:
        """Command zero velocity for ``duration`` seconds."""
        self.step_command(0.0, 0.0, 0.0, duration)

    # --- integration -------------------------------------------------------------------------------
    def _free_chunk(self, ux: float, uy: float, wz: float, m: int) -> int:
        cfg = self.config
        dt = self._dt
        ks = np.arange(1, m + 1, dtype=float)
        vb0x, vb0y = self._vb
        dux, duy = ux - vb0x, uy - vb0y
        lin = math.hypot(dux, duy)
        frac = np.minimum(1.0, ks * (cfg.max_lin_acc * dt / lin)) if lin > 0 else np.ones(m)
        vbx = vb0x + dux * frac
        vby = vb0y + duy * frac
        dw = wz - self._w
        fw = np.minimum(1.0, ks * (cfg.max_yaw_acc * dt / abs(dw))) if dw != 0 else np.ones(m)
        w = self._w + dw * fw
        th = self._th + np.cumsum(w) * dt
        c, s = np.cos(th), np.sin(th)
        vx = c * vbx - s * vby
        vy = s * vbx + c * vby
        px = self._p[0] + np.cumsum(vx) * dt
        py = self._p[1] + np.cumsum(vy) * dt
        d, g = self.esdf.query(np.stack([px, py], axis=-1))
        gn = np.hypot(g[:, 0], g[:, 1])
        gn = np.where(gn > 1e-9, gn, 1.0)
        vn = -(vx * g[:, 0] + vy * g[:, 1]) / gn
        trig = (d <= np.maximum(vn, 0.0) * (self._stop_frac * cfg.stop_time) + 1e-9) | (d < 0.0)
        acc = int(np.argmax(trig)) if trig.any() else m
        if acc == 0:
            return 0
        sl = slice(0, acc)
        self._append(px[sl], py[sl], th[sl], vx[sl], vy[sl], w[sl], vbx[sl], vby[sl], np.zeros(acc))
        self._p = [float(px[acc - 1]), float(py[acc - 1])]
        self._th = float(th[acc - 1])
        self._vb = [float(vbx[acc - 1]), float(vby[acc - 1])]
        self._w = float(w[acc - 1])
        self._v = [float(vx[acc - 1]), float(vy[acc - 1])]
        return acc

    def _scalar_step(self, ux: float, uy: float, wz: float) -> None:
        cfg = self.config
        dt = self._dt
        k = self._k + 1
        vbx, vby = self._vb
        dx, dy = ux - vbx, uy - vby
        lim = cfg.max_lin_acc * dt
        lin = math.hypot(dx, dy)
        if lin > lim:
            dx *= lim / lin
            dy *= lim / lin
        vbx += dx
        vby += dy
        dw = wz - self._w
        lw = cfg.max_yaw_acc * dt
        dw = lw if dw > lw else (-lw if dw < -lw else dw)
        w = self._w + dw
        th = self._th + w * dt
        c, s = math.cos(th), math.sin(th)
        wx = c * vbx - s * vby  # wheel velocity in the world frame
        wy = s * vbx + c * vby
        px, py = self._p
        imp = self._impact
        flag = 0.0
        end_impact = False
        if imp is not None:
            flag = 1.0
            nx, ny = imp.nx, imp.ny
            tau = (k - imp.k0) * dt
            vdot = wx * nx + wy * ny
            tx, ty = wx - vdot * nx, wy - vdot * ny
            st = cfg.stop_time
            shape = cfg.impact_shape
            vn = self._rebound_speed(imp, k, st) if imp.phase != "pulse" else None
            if tau < st and shape == "half-sine":
                vn = imp.vn0 * 0.5 * (1.0 + math.cos(math.pi * tau / st))
                if cfg.wall_friction > 0.0:
                    # Coulomb friction while sliding: tangential impulse mu times the normal one
                    dvn = imp.vn0 * 0.5 * (math.cos(math.pi * max(tau - dt, 0.0) / st) - math.cos(math.pi * tau / st))
                    vt = math.hypot(tx, ty)
                    if vt > 0.0:
                        f = max(vt - cfg.wall_friction * dvn, 0.0) / vt
                        tx, ty = tx * f, ty * f
                ax, ay = tx - vn * nx, ty - vn * ny
            elif tau < st:
                e = cfg.restitution
                vn = imp.vn0 * speed_fraction(shape, tau / st, e)
                if cfg.wall_friction > 0.0:
                    dvn = imp.vn0 * (speed_fraction(shape, max(tau - dt, 0.0) / st, e) - speed_fraction(shape, tau / st, e))
                    vt = math.hypot(tx, ty)
                    if vt > 0.0 and dvn > 0.0:
                        f = max(vt - cfg.wall_friction * dvn, 0.0) / vt
                        tx, ty = tx * f, ty * f
                ax, ay = tx - vn * nx, ty - vn * ny
            elif shape == "spring-damper" and imp.vn0 > 0.0 and imp.phase != "done":
                if imp.phase == "pulse":
                    imp.phase = "return"
                    vn = self._rebound_speed(imp, k, st)
                ax, ay = tx - vn * nx, ty - vn * ny  # type: ignore[operator]
            elif vdot < 0.0:
                ax, ay = tx, ty
            else:
                ax, ay = wx, wy
            slip_end = cfg.slip_time if cfg.wheel_slip else 0.0
            if vdot < 0.0:
                if tau < slip_end:
                    keep = 1.0 if cfg.slip_mode == "full" else 1.0 - tau / slip_end
                    win = min(-vdot, imp.vn0 * keep)
                    wx, wy = tx - win * nx, ty - win * ny
                else:
                    wx, wy = ax, ay
            end_impact = tau >= max(st, slip_end) - 1e-12 and imp.phase in ("pulse", "done")
        elif self._in_contact:
            flag = 1.0
            # the smooth normal field, not the cell-wise bilinear gradient: sliding along a curved
            # surface must not jerk the velocity (that would show as IMU spikes)
            gx, gy = self.esdf.normal_scalar(px, py)[:2]
            gn = math.hypot(gx, gy)
            if gn < 0.5:
                _, gx, gy = self.esdf.query_scalar(px, py)
                gn = math.hypot(gx, gy)
            if gn > 1e-9:
                nx, ny = gx / gn, gy / gn
                vdot = wx * nx + wy * ny
                if vdot < 0.0:
                    wx -= vdot * nx
                    wy -= vdot * ny
            ax, ay = wx, wy
        else:
            ax, ay = wx, wy
        qx, qy = px + ax * dt, py + ay * dt
        d, gx, gy = self.esdf.query_scalar(qx, qy)
        if imp is not None and imp.phase == "return":
            # a rebound: the drive pushes the robot back to the wall; meeting it again starts the
            # settling pulse (part of the same contact)
            vr = self._rebound_speed(imp, k, cfg.stop_time)
            if vr > 0.0 and (d <= vr * 0.5 * cfg.stop_time + 1e-9 or d < 0.0):
                imp.phase, imp.sub_k0, imp.sub_v = "settle", k, vr
        if imp is None and not self._in_contact:
            gn = math.hypot(gx, gy)
            gn = gn if gn > 1e-9 else 1.0
            vn = -(ax * gx + ay * gy) / gn
            if d <= max(vn, 0.0) * self._stop_frac * cfg.stop_time + 1e-9 or d < 0.0:
                flag = 1.0
                self._start_impact(k, ax, ay, qx, qy, gx / gn, gy / gn)
        if d < 0.0:
            if imp is not None or self._in_contact:
                # pressed into a surface while hitting/resting on one (e.g. sliding into a concave
                # corner): block the motion into it; a different surface hit fast is a new contact
                gn = math.hypot(gx, gy)
                if gn > 1e-9:
                    nx2, ny2 = gx / gn, gy / gn
                    vin = -(ax * nx2 + ay * ny2)
                    ref = (imp.nx, imp.ny) if imp is not None else self._rest_normal
                    if vin > 0.0 and nx2 * ref[0] + ny2 * ref[1] < _SECOND_HIT_COS:
                        ax += vin * nx2
                        ay += vin * ny2
                        win = -(wx * nx2 + wy * ny2)
                        if win > 0.0:
                            wx += win * nx2
                            wy += win * ny2
                        if vin > _SECOND_HIT_SPEED:
                            self._record_contact(k, qx, qy, nx2, ny2, vin, cfg.t0 + k * dt)
                        if imp is None:
                            self._rest_normal = (nx2, ny2)
            qx, qy, d = self._project(qx, qy, d, gx, gy)
        if end_impact:
            assert imp is not None
            if imp.record is not None:
                imp.record["x"] = qx
                imp.record["y"] = qy
                imp.record["t_rest"] = self.config.t0 + k * dt
            self._impact = None
            self._in_contact = True
            self._rest_normal = (imp.nx, imp.ny)
        if self._in_contact and d > cfg.contact_release:
            self._in_contact = False
        vbx = c * wx + s * wy
        vby = -s * wx + c * wy
        self._append(
            np.array([qx]), np.array([qy]), np.array([th]), np.array([ax]), np.array([ay]), np.array([w]),
            np.array([vbx]), np.array([vby]), np.array([flag]),
        )
        self._p = [qx, qy]
        self._th = th
        self._vb = [vbx, vby]
        self._w = w
        self._v = [ax, ay]

    def _rebound_speed(self, imp: _Impact, k: int, st: float) -> float:
        """Normal speed (m/s, into the wall) after a spring-damper's first pulse at step ``k``:
        rising from ``-e v0`` at the drive's acceleration limit ("return"), then a half-sine stop
        of length ``st`` from the speed it meets the wall with ("settle")."""
        cfg = self.config
        if imp.phase == "return":
            e = max(cfg.restitution, MIN_RESTITUTION)
            return -e * imp.vn0 + cfg.max_lin_acc * ((k - imp.k0) * self._dt - st)
        if imp.phase == "settle":
            tau = (k - imp.sub_k0) * self._dt
            if tau >= st:
                imp.phase = "done"
                return 0.0
            return imp.sub_v * 0.5 * (1.0 + math.cos(math.pi * tau / st))
        return 0.0

    def _project(self, x: float, y: float, d: float, gx: float, gy: float) -> tuple[float, float, float]:
        """Move (x, y) out along the ESDF gradient until ESDF >= 0 (Newton steps on the bilinear field)."""
        for _ in range(6):
            g2 = gx * gx + gy * gy
            if g2 < 1e-12:
                break
            step = (d - 1e-9) / g2
            x -= step * gx
            y -= step * gy
            d, gx, gy = self.esdf.query_scalar(x, y)
            if d >= 0.0:
                return x, y, d
        # degenerate gradient (medial axis): fall back to the normal field
        n, _ = self.esdf.normal(np.array([x, y]))
        for _ in range(40):
            if d >= 0.0:
                break
            x += n[0] * max(-d, 1e-6)
            y += n[1] * max(-d, 1e-6)
            d = self.esdf.query_scalar(x, y)[0]
        return x, y, d

    def _start_impact(self, k: int, vx: float, vy: float, x: float, y: float, gx: float, gy: float) -> None:
        n, _ = self.esdf.normal(np.array([x, y]))
        nn = float(np.hypot(n[0], n[1]))
        nx, ny = (float(n[0]) / nn, float(n[1]) / nn) if nn > 0.5 else (gx, gy)
        vn0 = max(-(vx * nx + vy * ny), 0.0)  # approach speed along the contact normal
        cfg = self.config
        record: dict[str, Any] | None = None
        if vn0 > 1e-4:
            record = self._record_contact(k, x, y, nx, ny, vn0, cfg.t0 + k * self._dt + cfg.stop_time)
        self._impact = _Impact(k, vn0, nx, ny, record)

    def _record_contact(self, k: int, x: float, y: float, nx: float, ny: float, speed: float, t_rest: float) -> dict[str, Any]:
        """Log a true contact (onset step k) and schedule its IMU ringing."""
        cfg = self.config
        record = {"t": cfg.t0 + k * self._dt, "x": x, "y": y, "nx": nx, "ny": ny, "speed": speed, "t_rest": t_rest}
        self.contacts.append(record)
        if cfg.impact_shape == "half-sine":
            peak = 0.5 * math.pi * speed / cfg.stop_time
        else:
            peak = peak_factor(cfg.impact_shape, cfg.restitution) * speed / cfg.stop_time
        ang = math.atan2(ny, nx) + cfg.ring_angle_sigma * float(self._ring_rng.standard_normal())
        self.sensors.add_ring(k * self._dt + cfg.stop_time, cfg.ring_ratio * peak, math.cos(ang), math.sin(ang))
        return record

    def _append(
        self, px: np.ndarray, py: np.ndarray, th: np.ndarray, vx: np.ndarray, vy: np.ndarray, w: np.ndarray,
        vbx: np.ndarray, vby: np.ndarray, flag: np.ndarray,
    ) -> None:
        """Store m steps: truth, measured twist (errors applied) and the dead-reckoned odom pose."""
        m = px.shape[0]
        k0 = self._k
        need = k0 + 1 + m
        if need > self._buf.shape[0]:
            nb = np.zeros((max(need, 2 * self._buf.shape[0]), NCOL))
            nb[: k0 + 1] = self._buf[: k0 + 1]
            self._buf = nb
        dt = self._dt
        mvx, mvy, mw = self.sensors.measure_twist(k0, vbx, vby, w)
        prev = self._buf[k0]
        oth = prev[OTH] + np.cumsum(mw) * dt
        co, so = np.cos(oth), np.sin(oth)
        ox = prev[OX] + np.cumsum(co * mvx - so * mvy) * dt
        oy = prev[OY] + np.cumsum(so * mvx + co * mvy) * dt
        rows = self._buf[k0 + 1 : k0 + 1 + m]
        rows[:, PX] = px
        rows[:, PY] = py
        rows[:, TH] = th
        rows[:, VX] = vx
        rows[:, VY] = vy
        rows[:, W] = w
        rows[:, OX] = ox
        rows[:, OY] = oy
        rows[:, OTH] = oth
        rows[:, MVX] = mvx
        rows[:, MVY] = mvy
        rows[:, MW] = mw
        rows[:, FLAG] = flag
        self._k = k0 + m

    # --- sensor output ---------------------------------------------------------------------------
    def poll(self) -> SensorBatch:
        """Odometry messages and IMU samples produced since the previous call (the robot interface)."""
        n_odom, n_imu = self.sensors.available(self._k)
        batch = SensorBatch(self.sensors.odom_messages(self._buf, self._odom_next, n_odom),
                            self.sensors.imu_samples(self._buf, self._k, self._imu_next, n_imu))
        self._odom_next, self._imu_next = n_odom, n_imu
        return batch

    def odometry(self) -> OdomSeries:
        """All odometry messages so far."""
        return self.sensors.odom_messages(self._buf, 0, self.sensors.available(self._k)[0])

    def imu(self) -> ImuSeries:
        """All IMU samples so far."""
        return self.sensors.imu_samples(self._buf, self._k, 0, self.sensors.available(self._k)[1])

    def ground_truth(self) -> PoseSeries:
        """True poses in ``map`` at ``gt_rate_hz`` so far."""
        ks = np.arange(0, self._k + 1, self._gt_every)
        pose = self._buf[ks][:, [PX, PY, TH]].copy()
        pose[:, 2] = (pose[:, 2] + np.pi) % (2 * np.pi) - np.pi
        return PoseSeries(t=self.config.t0 + ks * self._dt, pose=pose)

    def truth_steps(self) -> dict[str, np.ndarray]:
        """Every physics step so far: t (s, absolute), pose (N,3) map, velocity (N,2) world m/s, yaw_rate, in_contact (bool)."""
        b = self._buf[: self._k + 1]
        return {
            "t": self.config.t0 + np.arange(self._k + 1) * self._dt,
            "pose": b[:, [PX, PY, TH]].copy(),
            "velocity": b[:, [VX, VY]].copy(),
            "yaw_rate": b[:, W].copy(),
            "in_contact": b[:, FLAG] > 0.5,
        }

    def bumper_contacts(self) -> Contacts:
        """The true contacts as a bumper reports them: onset stamps (s), unit outward normal in
        ``base_link`` at the onset (the force direction), magnitude NaN (a bumper measures no force)."""
        return self.sensors.bumper_contacts(self._buf, self._k, self.contacts)

    def initial_cov(self) -> np.ndarray:
        """Covariance (3x3; m^2, rad^2) reported with the known start."""
        cfg = self.config
        return np.diag([cfg.initial_sigma_xy**2, cfg.initial_sigma_xy**2, cfg.initial_sigma_yaw**2])

    def to_run(self, meta: dict[str, Any] | None = None) -> Run:
        """The whole run so far as a :class:`~graphbounce.run.Run` (odom, imu, start, ground truth, meta).

        ``meta`` entries are merged over the simulator's own (robot_radius, drive, contacts, errors).
        """
        contacts = [
            {k: float(c[k]) for k in ("t", "x", "y", "nx", "ny", "speed", "t_rest")} for c in self.contacts
        ]
        e = self.errors
        m: dict[str, Any] = {
            "robot_radius": float(self.esdf.robot_radius),
            "drive": self.drive,
            "map": str(self.esdf.map.source),
            "contacts": contacts,
            "odometry_errors": {
                "wheel_scale": e.wheel_scale, "lateral_scale": e.lateral_scale, "yaw_scale": e.yaw_scale,
                "gyro_bias": e.gyro_bias, "acc_bias": [e.acc_bias_x, e.acc_bias_y],
            },
            "sim_rates_hz": {"physics": self.config.physics_rate_hz, "odom": self.config.odom_rate_hz, "imu": self.config.imu_rate_hz},
        }
        m.update(meta or {})
        return Run(
            odom=self.odometry(),
            imu=self.imu(),
            initial_pose=self.start_pose.copy(),
            initial_cov=self.initial_cov(),
            ground_truth=self.ground_truth(),
            meta=m,
            source="<simulator>",
        )

