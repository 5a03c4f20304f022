"""``graphbounce demo``: one command writes the run, trajectories, figures, summary and ONE .rrd with three recordings."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from graphbounce.cli import main
from graphbounce.io.tum import read_tum
from graphbounce.viz import rerun_log as rl


@pytest.mark.slow
def test_demo_writes_one_recording_file_with_three_recordings(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from rerun.chunk import RrdReader

    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--seed", "0", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert sorted(p.name for p in out.glob("*.rrd")) == ["demo.rrd"]
    assert not list(out.glob(".recordings-*")) and not list(out.glob("*.part*"))  # no temporaries left
    assert summary["files"]["rrd"] == str(out / "demo.rrd")
    reader = RrdReader(out / "demo.rrd")
    recs = {(r.application_id, r.recording_id) for r in reader.recordings()}
    assert recs == {(rl.LOCALIZATION_APP_ID, "localization"), (rl.PLAN_APP_ID, "plan"), (rl.NAVIGATION_APP_ID, "navigation")}
    assert {b.application_id for b in reader.blueprints()} == {rl.LOCALIZATION_APP_ID, rl.PLAN_APP_ID, rl.NAVIGATION_APP_ID}
    loc, plan, nav = (rl.rrd_entities(out / "demo.rrd", rid) for rid in ("localization", "plan", "navigation"))
    for m in ("odom", "ekf", "pf", "batch", "isam2"):
        assert f"{rl.estimate_entity(m)}/pose" in loc, m
        assert len(read_tum(out / "trajectories" / f"{m}.tum").t) > 100
    assert any(e.startswith(f"{rl.PLAN}/lambda_") and e.endswith("/path") for e in plan) and f"{rl.ACTIVE_PLAN}/path" not in plan
    assert f"{rl.ACTIVE_PLAN}/path" in nav and f"{rl.GROUND_TRUTH}/path" in nav and f"{rl.estimate_entity('pf')}/pose" not in nav
    assert set(rl.rrd_entities(out / "demo.rrd")) == set(loc) | set(plan) | set(nav)
    rows = {r["method"]: r for r in summary["localization"]}
    assert rows["batch"]["ape"]["rmse"] < rows["odom"]["ape"]["rmse"]
    for key in ("fig_trajectories", "fig_error", "fig_plans", "fig_navigation", "summary", "run"):
        assert Path(summary["files"][key]).exists(), key
    assert summary["profile"] == "default" and summary["robot"]["radius"] == 0.2


def test_demo_params_too_large_robot_is_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A profile whose robot does not fit the demo's start is refused before any work, naming the radius."""
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--set", "robot.radius=1.5", "--json"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "robot radius 1.5 m" in err[0] and "start" in err[0], err
    assert not (out / "run").exists()  # nothing simulated


def test_demo_params_simulates_the_profile_robot(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """``demo --params create3``: the simulated robot and the localization configs are the profile's."""
    import graphbounce.commands.demo as demo
    from graphbounce.params import load_profile

    seen: dict[str, object] = {}

    class Stop(Exception):
        pass

    def fake_run_scenario(name: str, seed: int = 0, **kw: object) -> None:
        seen.update(kw, name=name)
        raise Stop

    import graphbounce.sim as sim

    monkeypatch.setattr(sim, "run_scenario", fake_run_scenario)
    with pytest.raises(Stop):
        main(["demo", "--out", str(tmp_path / "d"), "--params", "create3", "--json"])
    prof = load_profile("create3")
    robot = seen["robot"]
    assert seen["name"] == "paper-localization" and seen["robot_radius"] == prof.robot.radius
    assert robot.radius == prof.robot.radius and robot.odom_rate_hz == prof.robot.odom_rate_hz  # type: ignore[attr-defined]
    assert robot.heading_source == prof.robot.heading_source and robot.bumper  # type: ignore[attr-defined]
