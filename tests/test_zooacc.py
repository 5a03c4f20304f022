"""The two contact-normal floors: ``SmootherConfig.contact_normal_floor`` (an independent per-contact map-normal
error, every smoother) and ``NavConfig.contact_normal_floor`` (the navigation loop's bound for repeated contacts on
one face), each set from its own profile section, and how the loop combines them."""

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


def test_each_floor_is_set_from_its_own_section() -> None:
    """``--set smoother.contact_normal_floor`` and ``--set nav.contact_normal_floor`` reach their own fields only;
    the navigation floor may be switched off (None) and must otherwise be positive."""
    from graphbounce.params import Profile, apply_overrides

    p = apply_overrides(Profile(), ["smoother.contact_normal_floor=0.004", "nav.contact_normal_floor=0.05"])
    assert p.smoother.contact_normal_floor == 0.004 and p.nav.contact_normal_floor == 0.05
    assert Profile().smoother.contact_normal_floor != Profile().nav.contact_normal_floor
    assert NavConfig(contact_normal_floor=None).contact_normal_floor is None
    with pytest.raises(ConfigError, match="contact_normal_floor"):
        NavConfig(contact_normal_floor=-0.01)


def test_navigation_loop_raises_the_smoothers_floor_to_its_own(monkeypatch) -> None:
    """The online smoother the navigation loop builds carries max(smoother floor, navigation floor); with the
    navigation floor off, the smoother's unchanged. The offline smoother is not touched by NavConfig."""
    from graphbounce.nav.sim_robot import navigate_sim
    from graphbounce.smoother import online

    floors: list[float] = []
    init0 = online.OnlineSmoother.__init__

    def spy(self, esdf, pose, cov, cfg=None, *a, **k):  # type: ignore[no-untyped-def]
        floors.append(float(cfg.contact_normal_floor))
        init0(self, esdf, pose, cov, cfg, *a, **k)

    monkeypatch.setattr(online.OnlineSmoother, "__init__", spy)
    esdf = _corridor()
    for smoother_floor, nav_floor in ((0.004, 0.03), (0.05, 0.03), (0.004, None)):
        sc = SmootherConfig(contact_normal_floor=smoother_floor)
        nav = NavConfig(threshold=0.3, max_duration=2.0, adapt_noise=False, contact_normal_floor=nav_floor)
        navigate_sim(esdf, (0.8, 0.6, 0.0), (1.6, 0.6), nav, seed=1, estimator="isam2", smoother_config=sc)
    assert floors == [0.03, 0.05, 0.004], floors


def test_normal_sigma_of_a_contact_takes_the_smoothers_floor() -> None:
    """A clean impact's normal sigma is the floor (not the detector's tiny white-noise sigma), and the floor
    adds in quadrature to a noisy one."""
    c = SmootherConfig(contact_normal_floor=0.02, contact_normal_gain=1.0)
    assert abs(c.contact_normal_sigma_of(1e-5) - 0.02) < 1e-6
    assert abs(c.contact_normal_sigma_of(0.05) - float(np.hypot(0.05, 0.02))) < 1e-12
    with pytest.raises(ConfigError, match="contact_normal_floor"):
        SmootherConfig(contact_normal_floor=0.0)
