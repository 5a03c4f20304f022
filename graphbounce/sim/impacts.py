"""Impact pulse shapes of the simulator: how the normal velocity falls to zero at a contact.

An impact at approach speed ``v0`` (m/s, along the inward normal) lasting ``T = stop_time`` (s)
prescribes the normal velocity ``v0 * f(tau / T)`` for ``tau`` in ``[0, T)``; ``f`` is the
remaining fraction of the approach speed and ``-v0 / T * f'`` the deceleration the IMU sees.

* ``half-sine``: ``f = (1 + cos(pi u)) / 2``; peak ``pi/2 v0 / T`` mid-pulse (the paper's Fig. 5).
* ``triangular``: deceleration rising linearly to ``2 v0 / T`` at mid-pulse and back to zero.
* ``sawtooth``: deceleration jumps to ``2 v0 / T`` at the first touch and decays linearly to zero
  (a hard hit: sharp onset, no rise).
* ``two-stage``: a soft bumper first (``BUMPER_TIME`` of the pulse removing ``BUMPER_SHARE`` of
  the speed, half-sine), then the chassis (the rest of the speed in the rest of the time,
  half-sine): two lobes, the first about 0.29 of the second's height, with a zero between them.
* ``spring-damper``: a linear spring-damper with restitution ``e``: ``f = exp(-k pi u) (cos pi u
  - k sin pi u)`` with ``k = -ln(e) / pi`` (damping ratio ``k / sqrt(1 + k^2)``), so the robot
  leaves the bumper at ``-e v0`` (bouncing back off the wall) after the half period ``T``; the
  deceleration jumps to ``2 k pi v0 / T`` at the touch (the damper); the speed away from the wall
  peaks a little above ``e v0`` just before ``T``. The drive then pushes the
  robot back at its acceleration limit and it meets the wall a second time, stopped by a
  half-sine pulse of the same length: both are one contact (the simulator logs the first touch
  only). ``e`` below ``MIN_RESTITUTION`` is taken as ``MIN_RESTITUTION``.

:func:`stop_fraction` is the distance travelled until the normal velocity first reaches zero,
per ``v0 * T``: the simulator starts the impact that far from the surface, so the robot's centre
comes to ESDF 0 without penetrating.
"""

from __future__ import annotations

import math

IMPACT_SHAPES = ("half-sine", "triangular", "sawtooth", "two-stage", "spring-damper")
#: two-stage pulse: fraction of the pulse time the bumper stage lasts, and of the speed it removes
BUMPER_TIME = 0.6
BUMPER_SHARE = 0.3
#: smallest restitution the spring-damper model uses (an exactly inelastic spring-damper never lets go)
MIN_RESTITUTION = 0.01


def _k(restitution: float) -> float:
    return -math.log(max(restitution, MIN_RESTITUTION)) / math.pi


def speed_fraction(shape: str, u: float, restitution: float = 0.0) -> float:
    """Remaining fraction of the approach speed at pulse phase ``u`` = tau / T in [0, 1]
    (negative for a spring-damper's rebound)."""
    if shape == "half-sine":
        return 0.5 * (1.0 + math.cos(math.pi * u))
    if shape == "triangular":
        return 1.0 - 2.0 * u * u if u < 0.5 else 2.0 * (1.0 - u) ** 2
    if shape == "sawtooth":
        return (1.0 - u) ** 2
    if shape == "two-stage":
        if u < BUMPER_TIME:
            return 1.0 - BUMPER_SHARE * 0.5 * (1.0 - math.cos(math.pi * u / BUMPER_TIME))
        return (1.0 - BUMPER_SHARE) * 0.5 * (1.0 + math.cos(math.pi * (u - BUMPER_TIME) / (1.0 - BUMPER_TIME)))
    if shape == "spring-damper":
        k = _k(restitution)
        return math.exp(-k * math.pi * u) * (math.cos(math.pi * u) - k * math.sin(math.pi * u))
    raise ValueError(f"unknown impact shape {shape!r}")


def stop_fraction(shape: str, restitution: float = 0.0) -> float:
    """Distance travelled until the normal velocity first reaches zero, per ``v0 * T`` (dimensionless)."""
    if shape in ("half-sine", "triangular"):
        return 0.5
    if shape == "sawtooth":
        return 1.0 / 3.0
    if shape == "two-stage":
        return BUMPER_TIME * (1.0 - 0.5 * BUMPER_SHARE) + (1.0 - BUMPER_TIME) * (1.0 - BUMPER_SHARE) * 0.5
    if shape == "spring-damper":
        # displacement exp(-k pi u) sin(pi u) / pi, largest where tan(pi u) = 1 / k
        k = _k(restitution)
        pu = math.atan2(1.0, k)
        return math.exp(-k * pu) * math.sin(pu) / math.pi
    raise ValueError(f"unknown impact shape {shape!r}")


def peak_factor(shape: str, restitution: float = 0.0) -> float:
    """Largest deceleration of the pulse per ``v0 / T`` (dimensionless): pi/2 for a half-sine."""
    if shape == "half-sine":
        return 0.5 * math.pi
    if shape in ("triangular", "sawtooth"):
        return 2.0
    if shape == "two-stage":
        return 0.5 * math.pi * max(BUMPER_SHARE / BUMPER_TIME, (1.0 - BUMPER_SHARE) / (1.0 - BUMPER_TIME))
    if shape == "spring-damper":
        # deceleration pi exp(-k pi u) (2k cos pi u + (1 - k^2) sin pi u): largest on a fine grid
        k = _k(restitution)
        return max(math.pi * math.exp(-k * math.pi * u) * (2 * k * math.cos(math.pi * u) + (1 - k * k) * math.sin(math.pi * u))
                   for u in (i / 2000.0 for i in range(2001)))
    raise ValueError(f"unknown impact shape {shape!r}")
