"""The contact-normal floor has one owner: ``SmootherConfig.contact_normal_floor`` (the profile's ``smoother``
section), read by the offline smoother and the navigation loop alike."""

from __future__ import annotations

import numpy as np
import pytest

from graphbounce.core.esdf import build_esdf
from graphbounce.core.maps import from_array
from graphbounce.errors import ConfigError
from graphbounce.nav.config import NavConfig
from graphbounce.smoother.config import SmootherConfig


def _corridor(width: float = 1.2, length: float = 6.0, pad: float = 1.0, res: float = 0.05):
    w, h = int(round((length + 2 * pad) / res)), int(round((width + 2 * pad) / res))
    x, y = (np.arange(w) + 0.5) * res - pad, (np.arange(h) + 0.5) * res - pad
    X, Y = np.meshgrid(x, y)
    inside = (X > 0) & (X < length) & (Y > 0) & (Y < width)
    walls = ~inside & (X > -0.2) & (X < length + 0.2) & (Y > -0.2) & (Y < width + 0.2)
    return build_esdf(from_array(walls, res, origin=(-pad, -pad, 0.0), unknown=~inside & ~walls))


def test_navigation_has_no_second_floor_field() -> None:
    """NavConfig no longer carries its own floor: a params file that sets ``nav.contact_normal_floor`` is an
    unknown key (one line naming it), and the smoother's field is the only one."""
    from graphbounce.params import Profile, apply_overrides

    with pytest.raises(TypeError):
        NavConfig(contact_normal_floor=0.03)  # type: ignore[call-arg]
    with pytest.raises(ConfigError, match="nav.contact_normal_floor"):
        apply_overrides(Profile(), ["nav.contact_normal_floor=0.03"])
    p = apply_overrides(Profile(), ["smoother.contact_normal_floor=0.02"])
    assert p.smoother.contact_normal_floor == 0.02


def test_navigation_loop_smoother_takes_the_profiles_floor(monkeypatch) -> None:
    """The online smoother the navigation loop builds carries the smoother section's floor unchanged, below and
    above the value navigation used to force (the old loop raised any floor to 0.03 rad)."""
    from graphbounce.nav.sim_robot import navigate_sim
    from graphbounce.smoother import online

    floors: list[float] = []
    init0 = online.OnlineSmoother.__init__

    def spy(self, esdf, pose, cov, cfg=None, *a, **k):  # type: ignore[no-untyped-def]
        floors.append(float(cfg.contact_normal_floor))
        init0(self, esdf, pose, cov, cfg, *a, **k)

    monkeypatch.setattr(online.OnlineSmoother, "__init__", spy)
    esdf = _corridor()
    for floor in (0.004, 0.05):
        sc = SmootherConfig(contact_normal_floor=floor)
        navigate_sim(esdf, (0.8, 0.6, 0.0), (1.6, 0.6), NavConfig(threshold=0.3, max_duration=2.0, adapt_noise=False),
                     seed=1, estimator="isam2", smoother_config=sc)
    assert floors == [0.004, 0.05], floors


def test_normal_sigma_of_a_contact_uses_the_one_floor() -> None:
    """A clean impact's normal sigma is the floor (not the detector's tiny white-noise sigma), and the floor
    adds in quadrature to a noisy one."""
    c = SmootherConfig(contact_normal_floor=0.02, contact_normal_gain=1.0)
    assert abs(c.contact_normal_sigma_of(1e-5) - 0.02) < 1e-6
    assert abs(c.contact_normal_sigma_of(0.05) - float(np.hypot(0.05, 0.02))) < 1e-12
    with pytest.raises(ConfigError, match="contact_normal_floor"):
        SmootherConfig(contact_normal_floor=0.0)
