"""Global localization by contacts (graphbounce.globalloc): convergence, honest ambiguity, kidnaps, CLI."""

from __future__ import annotations

import contextlib
import io
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from graphbounce.cli import main
from graphbounce.core.esdf import build_esdf
from graphbounce.core.maps import load_map
from graphbounce.errors import ConfigError
from graphbounce.globalloc import GlobalConfig, GlobalLocalizer, extract_modes, localize_global, splice_runs
from graphbounce.globalloc.modes import cluster_modes
from graphbounce.io.bags import write_run
from graphbounce.io.tum import read_tum
from graphbounce.run import ImuSeries, OdomSeries, PoseSeries
from graphbounce.sim.scenarios import run_scenario

RES = 0.05
CFG = GlobalConfig(n_particles=10000)


def _write_map(d: Path, name: str, occ: np.ndarray) -> Path:
    """A trinary map (occ True = wall) as PGM + YAML, origin (0, 0), 5 cm cells; row 0 is the top of the image."""
    img = np.where(occ, 0, 254).astype(np.uint8)[::-1]
    h, w = img.shape
    (d / f"{name}.pgm").write_bytes(f"P5\n{w} {h}\n255\n".encode() + img.tobytes())
    y = d / f"{name}.yaml"
    y.write_text(f"image: {name}.pgm\nmode: trinary\nresolution: {RES}\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
                 "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    return y


def _room(w_m: float, h_m: float) -> np.ndarray:
    w, h = int(round(w_m / RES)), int(round(h_m / RES))
    occ = np.zeros((h, w), dtype=bool)
    occ[:4] = occ[-4:] = True
    occ[:, :4] = occ[:, -4:] = True
    return occ  # occ[row = y, col = x]


@pytest.fixture(scope="module")
def maps(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("global_maps")
    asym = _room(8.0, 6.0)
    asym[int(3.6 / RES):int(4.4 / RES), int(1.4 / RES):int(2.6 / RES)] = True  # a box, off-centre
    asym[:int(2.0 / RES), int(6.0 / RES):] = True  # a notch in one corner: an L-shaped room
    sym = _room(8.0, 4.0)  # a plain rectangle: the same from a pose and from its 180-degree turn about the centre
    return {"asym": _write_map(d, "asym", asym), "sym": _write_map(d, "sym", sym)}


@pytest.fixture(scope="module")
def asym_run(maps):
    return run_scenario("bump-tour", 0, map_path=maps["asym"])


@pytest.fixture(scope="module")
def asym_result(maps, asym_run):
    esdf = build_esdf(load_map(maps["asym"]), robot_radius=0.2)
    return localize_global(asym_run, esdf, CFG, np.random.default_rng(0), contact_source="imu", handoff="none")


def asym_pf_rmse(run, res) -> float:
    """APE RMSE of the filter's own tracking trajectory (no hand-off)."""
    gt = run.ground_truth
    i = np.clip(np.searchsorted(gt.t, res.t), 0, len(gt.t) - 1)
    e = np.hypot(*(res.pose[:, :2] - gt.pose[i, :2]).T)
    return float(np.sqrt(np.mean(e * e)))


def _err_at(run, t: float, pose: np.ndarray) -> float:
    gt = run.ground_truth
    i = int(np.argmin(np.abs(gt.t - t)))
    return float(math.hypot(pose[0] - gt.pose[i, 0], pose[1] - gt.pose[i, 1]))


def test_modes_of_two_clusters() -> None:
    rng = np.random.default_rng(0)
    a = rng.normal([1.0, 2.0], 0.05, (3000, 2))
    b = rng.normal([5.0, -1.0], 0.05, (1000, 2))
    xy = np.vstack([a, b])
    yaw = np.concatenate([rng.normal(3.1, 0.03, 3000), rng.normal(0.5, 0.03, 1000)])  # straddles +-pi
    modes = extract_modes(xy, yaw, np.ones(4000))
    assert len(modes) == 2
    assert modes[0].probability == pytest.approx(0.75)
    assert np.allclose(modes[0].pose[:2], [1.0, 2.0], atol=0.01)
    assert abs(((modes[0].pose[2] - 3.1 + math.pi) % (2 * math.pi)) - math.pi) < 0.01  # circular mean across the wrap
    assert modes[0].sigma_xy == pytest.approx(0.05, rel=0.15)
    assert modes[0].sigma_yaw == pytest.approx(0.03, rel=0.15)
    assert np.allclose(modes[1].pose, [5.0, -1.0, 0.5], atol=0.01)
    modes2, labels = cluster_modes(xy, yaw, np.ones(4000))  # each particle labelled with its mode's index
    assert len(modes2) == 2 and np.all(labels[:3000] == 0) and np.all(labels[3000:] == 1)


def test_uniform_initialisation_in_free_space_and_region(maps) -> None:
    esdf = build_esdf(load_map(maps["asym"]), robot_radius=0.2)
    gl = GlobalLocalizer(esdf, CFG, np.random.default_rng(0))
    xy, yaw, w = gl.particles()
    assert xy.shape == (CFG.n_particles, 2) and np.all(esdf.value(xy) > -RES)  # free cells (sub-cell jitter: half a cell)
    assert np.std(yaw) > 1.5 and not gl.converged and gl.modes[0].sigma_xy > 1.0  # one connected cloud, metres wide
    gl = GlobalLocalizer(esdf, CFG, np.random.default_rng(0), region=(1.0, 1.0, 2.0, 2.0))
    xy, _, _ = gl.particles()
    assert xy[:, 0].min() >= 1.0 and xy[:, 0].max() <= 2.0 and xy[:, 1].min() >= 1.0 and xy[:, 1].max() <= 2.0
    with pytest.raises(ConfigError, match="no free space"):
        GlobalLocalizer(esdf, CFG, np.random.default_rng(0), region=(1.5, 3.7, 2.5, 4.3))  # inside the box


def test_converges_on_asymmetric_map(asym_run, asym_result) -> None:
    run, res = asym_run, asym_result
    assert res.contact_report["source"] == "imu" and len(res.outcomes) >= 6  # detected contacts, not ground truth
    assert res.converged_at_s is not None, f"no convergence in {len(res.outcomes)} contacts"
    assert res.contacts_to_converge is not None and 2 <= res.contacts_to_converge <= 8
    top = res.outcomes[res.contacts_to_converge - 1]
    assert top.converged and top.top_probability >= 0.95 and top.t == res.converged_at_s
    assert not res.outcomes[0].converged  # one contact cannot localize: it only says "at some wall"
    assert _err_at(run, top.t, top.top_pose) < 0.10
    # the trajectory starts at convergence, not before
    assert res.t[0] >= res.converged_at_s - 0.05 and len(res.t) > 100
    assert _err_at(run, res.t[0], res.pose[0]) < 0.10
    assert not res.kidnaps and res.tracking
    # at the end it still tracks the truth; it calls itself converged only while its 1-sigma is small
    assert res.converged == (res.modes[0].sigma_xy <= CFG.keep_sigma_xy)
    assert res.modes[0].probability >= 0.95 and _err_at(run, float(run.odom.t[-1]), res.modes[0].pose) < 0.3


def test_kidnap_statistic_is_the_top_modes_share_that_explains_the_contact(maps) -> None:
    """The kidnap test judges the top mode by its particles: half of it touching the left wall (inflated
    boundary at x = 0.4 m), half 0.3 m off it, heading pi; the mode's mean (0.15 m off the wall) would
    fail a Gaussian test about the mean (chi2 ~ 9 > 5.99), the particles' share is ~0.5."""
    esdf = build_esdf(load_map(maps["asym"]), robot_radius=0.2)
    gl = GlobalLocalizer(esdf, replace(CFG, n_particles=3000), np.random.default_rng(0))
    rng = np.random.default_rng(1)
    n = 3000
    gl.xy = np.repeat([[0.40, 3.0], [0.70, 3.0], [4.0, 3.0]], 1000, axis=0)  # at the wall, 0.3 m off, mid-room
    gl.xy += np.array([0.003, 0.01]) * rng.standard_normal((n, 2))
    gl.yaw = np.full(n, math.pi) + 0.01 * rng.standard_normal(n)
    gl.w = np.full(n, 1.0 / n)
    gl._update_modes()
    assert len(gl.modes) == 2 and gl.modes[0].probability == pytest.approx(2 / 3, abs=0.01)
    into_wall = np.array([-1.0, 0.0])  # the wall pushes back along the body's -x: outward normal +x in map
    assert gl._explained_by_top(into_wall) == pytest.approx(0.5, abs=0.02)
    assert gl._explained_by_top(np.array([0.0, 1.0])) == 0.0  # a push from the side: no particle explains it


def test_dual_draw_carries_dual_weight(maps, asym_run) -> None:
    """Before convergence each contact re-draws dual_fraction of the particles from the contact manifold;
    together they carry dual_weight of the probability (not their particle share)."""
    esdf = build_esdf(load_map(maps["asym"]), robot_radius=0.2)
    cfg = replace(CFG, n_particles=4000)
    seen = []

    def probe(gl: GlobalLocalizer, o) -> None:
        if not o.reset and not gl.converged:
            w = gl.w
            small = np.isclose(w, w.min())
            seen.append((int(small.sum()), float(w[small].sum()), float(w.sum())))

    localize_global(asym_run, esdf, cfg, np.random.default_rng(0), contact_source="imu", handoff="none", on_contact=probe)
    assert seen, "no contact before convergence without a reset"
    for k, share, tot in seen:
        assert k == round(cfg.dual_fraction * cfg.n_particles) and share == pytest.approx(cfg.dual_weight, rel=1e-6) and tot == pytest.approx(1.0)


def test_symmetric_map_stays_multimodal(maps) -> None:
    run = run_scenario("bump-tour", 3, map_path=maps["sym"])
    esdf = build_esdf(load_map(maps["sym"]), robot_radius=0.2)
    res = localize_global(run, esdf, CFG, np.random.default_rng(3), contact_source="truth", handoff="none")
    assert len(res.outcomes) >= 6
    heavy = [m for m in res.modes if m.probability > 0.1]
    assert len(heavy) >= 2, [(m.probability, m.pose) for m in res.modes[:4]]
    assert res.modes[0].probability < 0.95 and not res.converged
    # the two heaviest are each other's image under the half turn about the room's centre (4 m, 2 m)
    a, b = heavy[0].pose, heavy[1].pose
    assert np.allclose(a[:2] + b[:2], [8.0, 4.0], atol=0.3)
    assert abs(((a[2] - b[2]) % (2 * math.pi)) - math.pi) < 0.2
    true_end = run.ground_truth.pose[-1]
    assert min(math.hypot(*(m.pose[:2] - true_end[:2])) for m in heavy[:2]) < 0.5  # the truth is one of them


def test_kidnap_detected_and_reconverged(maps, asym_run, asym_result) -> None:
    a = asym_run
    b = run_scenario("bump-tour", 7, map_path=maps["asym"])
    cut = asym_result.converged_at_s - a.t0 + 5.0  # teleported after the filter converged
    run = splice_runs(a, b, t_cut=cut, b_from=2.0)
    jump = np.hypot(*(np.asarray(run.meta["kidnap"]["after"][:2]) - run.meta["kidnap"]["before"][:2]))
    assert jump > 1.0  # a real teleport, invisible to the wheels
    esdf = build_esdf(load_map(maps["asym"]), robot_radius=0.2)
    res = localize_global(run, esdf, CFG, np.random.default_rng(0), contact_source="imu", handoff="none")
    t_cut = run.meta["kidnap"]["t"]
    assert res.converged_at_s is not None and res.converged_at_s < t_cut
    assert len(res.kidnaps) == 1
    after = [o.t for o in res.outcomes if o.t > t_cut]
    assert res.kidnaps[0] in after[:3]  # detected within 3 contacts of the teleport
    failed = [o for o in res.outcomes if t_cut < o.t and np.isfinite(o.explained_top) and o.explained_top < CFG.kidnap_mass]
    assert failed and not any(o.converged for o in failed)  # a contact the tracked mode fails: not confident
    re = [(t, c) for t, c in res.convergences if t > res.kidnaps[0]]
    assert re, "not re-converged after the kidnap"
    o = next(o for o in res.outcomes if o.t == re[0][0])
    assert _err_at(run, o.t, o.top_pose) < 0.15
    assert asym_result.kidnaps == []  # the same run without the teleport: no kidnap


def test_handoff_to_smoother(maps, asym_run, asym_result) -> None:
    """One smoother per surviving mode from the convergence on, the cheapest kept; it beats the filter's tracking."""
    t_end = asym_result.converged_at_s + 40.0
    o, i = asym_run.odom, asym_run.imu
    ko, ki = o.t <= t_end, i.t <= t_end
    gt = asym_run.ground_truth
    kg = gt.t <= t_end
    run = replace(asym_run, odom=OdomSeries(o.t[ko], o.pose[ko], o.twist[ko]), imu=ImuSeries(i.t[ki], i.acc[ki], i.gyro[ki]),
                  ground_truth=PoseSeries(gt.t[kg], gt.pose[kg]))
    esdf = build_esdf(load_map(maps["asym"]), robot_radius=0.2)
    res = localize_global(run, esdf, CFG, np.random.default_rng(0), contact_source="imu", handoff="smoother")
    pf = localize_global(run, esdf, CFG, np.random.default_rng(0), contact_source="imu", handoff="none")
    assert len(res.handoff) == 1
    ho = res.handoff[0]
    assert ho["kept"] is not None and ho["hypotheses"] == len(ho["costs"]) >= 1
    assert ho["costs"][ho["kept"]] == min(c for c in ho["costs"] if c is not None)
    assert ho["costs"][ho["kept"]] <= ho["filter_cost"]  # the smoothed trajectory explains the contacts at least as well
    assert np.array_equal(res.t, pf.t)  # same stamps: from convergence on
    assert asym_pf_rmse(run, res) < 0.05 and asym_pf_rmse(run, res) < asym_pf_rmse(run, pf)


def test_config_checks() -> None:
    with pytest.raises(ConfigError, match="kidnap_failures"):
        GlobalConfig(kidnap_window=2, kidnap_failures=3)
    with pytest.raises(ConfigError, match="converge_probability"):
        GlobalConfig(converge_probability=1.5)
    with pytest.raises(ConfigError):
        replace(CFG, n_particles=0)


def test_cli_start_unknown(maps, asym_run, asym_result, tmp_path) -> None:
    bag = write_run(asym_run, tmp_path / "run")
    tum = tmp_path / "est.tum"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["localize", str(bag), "--map", str(maps["asym"]), "--start", "unknown", "--particles", "10000",
                     "--json", "--out", str(tum), "--handoff", "none"])
    assert code == 0
    res = json.loads(buf.getvalue())
    assert res["tracking"] is True and isinstance(res["converged_at_s"], float)
    assert res["converged"] == (res["modes"][0]["particles"] > 0 and np.sqrt(np.linalg.eigvalsh(np.asarray(res["modes"][0]["cov"])[:2, :2]).max()) <= 0.25)
    assert 2 <= res["contacts_to_converge"] <= 8 and res["kidnaps"] == []
    assert 0.0 <= res["elsewhere"] < 0.05 and 0.0 <= res["outside"] < 0.05  # converged: the particles hold >= 0.95
    assert res["outside"] <= res["outside_upper"] <= 0.05 and res["outside_unjudged"] is False
    m = res["modes"][0]
    assert set(m) >= {"x", "y", "yaw", "probability", "cov"} and m["probability"] >= 0.95
    assert np.asarray(m["cov"]).shape == (3, 3)
    assert res["ape"]["at_convergence"] < 0.10
    assert res["handoff"] == []
    est = read_tum(tum)
    assert est.t[0] >= res["converged_at_s"] - 0.05 and len(est.t) == res["poses"]  # nothing before convergence
    # the region option: a region holding the true start gives the same answer; a bad region is one-line error
    start = read_tum(bag / "gt.tum").pose[0] if (bag / "gt.tum").exists() else None
    if start is not None:
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            assert main(["localize", str(bag), "--map", str(maps["asym"]), "--start", "unknown", "--particles", "2000", "--json", "--handoff", "none",
                         "--start-region", str(start[0] - 1), str(start[1] - 1), str(start[0] + 1), str(start[1] + 1)]) == 0
        r2 = json.loads(buf.getvalue())
        assert r2["tracking"] and r2["contacts_to_converge"] <= res["contacts_to_converge"]
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert main(["localize", str(bag), "--map", str(maps["asym"]), "--start", "unknown", "--start-region", "3", "1", "1", "2"]) == 1
    assert "--start-region" in err.getvalue() and len(err.getvalue().strip().splitlines()) == 1


# --- active disambiguation ---------------------------------------------------------------------------

def test_predicted_contact_of_a_body_motion(maps) -> None:
    from graphbounce.globalloc.active import predict_outcomes

    esdf = build_esdf(load_map(maps["sym"]), robot_radius=0.2)  # walls 0.2 m thick: contact at x = 0.4 / 7.6, y = 0.4 / 3.6
    poses = np.array([[2.0, 2.0, 0.0], [2.0, 2.0, math.pi / 2], [2.0, 2.0, math.pi]])
    arc, ang = predict_outcomes(esdf, poses, np.array([[0.0, 0.0], [3.0, 0.0], [3.0, -1.0]]), 0.02)
    # straight ahead 3 m then 1 m to the right: facing +x no wall is hit; facing +y the top wall at 1.6 m
    # (its outward normal points back at the robot: body angle pi); facing -x the left wall at 1.6 m
    assert not np.isfinite(arc[0]) and np.isnan(ang[0])
    assert arc[1] == pytest.approx(1.6, abs=0.03) and abs(abs(ang[1]) - math.pi) < 0.05
    assert arc[2] == pytest.approx(1.6, abs=0.03) and abs(abs(ang[2]) - math.pi) < 0.05
    arc, ang = predict_outcomes(esdf, poses[:1], np.array([[0.0, 0.0], [6.0, 0.0]]), 0.02)
    assert arc[0] == pytest.approx(5.6, abs=0.03) and abs(abs(ang[0]) - math.pi) < 0.05


def _two_cluster_filter(esdf, a: np.ndarray, b: np.ndarray) -> GlobalLocalizer:
    gl = GlobalLocalizer(esdf, replace(CFG, n_particles=2000), np.random.default_rng(0))
    rng = np.random.default_rng(1)
    pts = np.vstack([a + rng.normal(0, [0.02, 0.02, 0.01], (1000, 3)), b + rng.normal(0, [0.02, 0.02, 0.01], (1000, 3))])
    gl.xy, gl.yaw, gl.w = pts[:, :2].copy(), pts[:, 2].copy(), np.full(2000, 1 / 2000)
    gl.contacts_total = 2
    gl.finish()  # the modes (and each particle's mode label) of the planted clusters
    return gl


def _ray(esdf):
    """The navigation controller's ray march on ``esdf`` (the candidates' wall hits)."""
    from functools import partial

    from graphbounce.nav.controller import first_wall_hit

    return partial(first_wall_hit, esdf)


def test_choose_bump_splits_hypotheses_only_where_the_map_can(maps) -> None:
    from graphbounce.globalloc.active import ActiveConfig, choose_bump

    acfg = ActiveConfig(hypotheses=200, length_weight=0.0)
    # the symmetric room: a pose and its half turn about the centre predict the same contact for every motion
    esdf = build_esdf(load_map(maps["sym"]), robot_radius=0.2)
    gl = _two_cluster_filter(esdf, np.array([2.0, 1.5, 0.3]), np.array([6.0, 2.5, 0.3 + math.pi]))
    d = choose_bump(gl, esdf, None, acfg, np.random.default_rng(0), ray=_ray(esdf))
    assert d is not None and d.modes == 2 and d.candidates >= 10
    assert abs(d.gain_modes_bits) < 0.1  # nothing to gain between the modes: H(M) = 1 bit stays
    assert d.gain_bits == pytest.approx(d.gain_modes_bits + acfg.within_weight * d.gain_within_bits)
    # the L-shaped room with a box: the same two poses are told apart by some bump (about 1 bit)
    esdf = build_esdf(load_map(maps["asym"]), robot_radius=0.2)
    gl = _two_cluster_filter(esdf, np.array([2.0, 1.5, 0.3]), np.array([5.0, 4.5, 0.3 + math.pi]))
    d = choose_bump(gl, esdf, None, acfg, np.random.default_rng(0), ray=_ray(esdf))
    assert d is not None and d.gain_modes_bits > 0.9


def test_navigate_unknown_start_localizes_with_chosen_bumps_then_reaches_the_goal(maps) -> None:
    from graphbounce.globalloc.active import navigate_unknown_sim

    esdf = build_esdf(load_map(maps["asym"]), robot_radius=0.2)
    start, goal = np.array([4.08, 5.25, -2.24]), np.array([6.5, 4.5])
    tr = navigate_unknown_sim(esdf, start, goal, seed=1, global_config=CFG)
    loc = tr.localization
    assert loc.converged and tr.contacts_to_converge is not None and tr.error_at_convergence_m < 0.10
    assert tr.contacts_to_converge <= 5 and loc.misses <= 1, (tr.contacts_to_converge, loc.misses)
    assert len(loc.decisions) == tr.contacts_to_converge - 1 + loc.misses  # one chosen bump after each contact
    assert all(d.gain_bits > 0.0 for d in loc.decisions)
    assert tr.navigation is not None and tr.reached and tr.final_error_m < 0.3


def test_cli_navigate_start_argument_errors(maps) -> None:
    def run(*extra: str) -> tuple[int, str]:
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            code = main(["navigate", "--map", str(maps["asym"]), "--goal", "6.5", "4.5", *extra])
        return code, err.getvalue().strip()

    code, err = run("--start", "1", "2")
    assert code == 1 and "--start: expected X Y YAW (m, m, rad) or 'unknown'" in err and len(err.splitlines()) == 1
    code, err = run("--start", "known")
    assert code == 1 and "'known'" in err
    code, err = run("--start", "1", "1", "0", "--true-start", "1", "1", "0")
    assert code == 1 and "--true-start: only with --start unknown" in err
    code, err = run("--start", "unknown", "--estimator", "odom")
    assert code == 1 and "needs a known start" in err
    code, err = run("--start", "unknown", "--true-start", "2.0", "4.0", "0")  # inside the box
    assert code == 1 and "--true-start" in err and "inside an obstacle" in err


def test_no_confident_wrong_mode_after_a_seeded_kidnap() -> None:
    """The evaluation's room seed 3 (omni-large robot) teleported to seed 7's tour 61.87 s in, while the
    filter (seed 1003) has not converged yet: a few particles explain the first contact after the
    teleport by chance; without the "elsewhere" mass the filter then put >= 0.95 on a mode 5 m off.
    Now the contacts' likelihood under the particles loses against a uniform pose, the set is
    re-drawn, and no top mode >= 0.95 is more than 0.5 m (and 3 of its sigmas) wrong; it re-converges
    near the truth."""
    from graphbounce.params import load_profile

    prof = load_profile("omni-large")
    a = run_scenario("bump-tour", 3, robot="omni-large")
    b = run_scenario("bump-tour", 7, robot="omni-large")
    run = splice_runs(a, b, t_cut=61.87, b_from=2.0)
    esdf = build_esdf(load_map(a.meta["map"]), robot_radius=float(a.meta["robot_radius"]))
    cfg = GlobalConfig(n_particles=20000, noise=prof.odometry_noise)
    res = localize_global(run, esdf, cfg, np.random.default_rng(1003), detection=prof.detection, handoff="none")
    t_cut = run.meta["kidnap"]["t"]
    after = [o for o in res.outcomes if o.t > t_cut]
    assert len(after) >= 6
    errs = [(_err_at(run, o.t, o.top_pose), o.top_probability) for o in after]
    # a confident wrong mode (as scripts/eval_global.py counts it): >= 0.95, > 0.5 m and > 3 of its sigmas off
    wrong = [(e, p, o.top_sigma_xy) for o, (e, p) in zip(after, errs) if p >= 0.95 and e > 0.5 and e > 3.0 * o.top_sigma_xy]
    assert not wrong, wrong
    assert any(o.reset for o in after[:2])  # the set was re-drawn within 2 contacts of the teleport
    assert any(o.converged and e < 0.10 for o, (e, _) in zip(after, errs))  # re-converged near the truth


def test_outside_marginal_is_the_uniform_pose_likelihood(maps) -> None:
    """The "outside" hypothesis' marginal likelihood of one contact, importance-sampled on the contact
    manifold, against a brute-force integral: positions on a 1 cm grid over the band the manifold
    draws from (|ESDF| <= 3 sigma_d + one cell), the normal factor integrated over the heading in
    closed form, over the free area and 2 pi (a wrong proposal constant is off by >= 1.5x)."""
    from scipy.special import i0e

    esdf = build_esdf(load_map(maps["asym"]), robot_radius=0.2)
    cfg = replace(CFG, n_particles=2000)
    gl = GlobalLocalizer(esdf, cfg, np.random.default_rng(0))
    f = np.array([-1.0, 0.0])
    est = gl.manifold.window_logliks(f, 200_000, np.random.default_rng(1), None, 0.0, [0.0]).log_m
    assert est.shape == (1,)
    band = gl.manifold.band_cells()
    res = esdf.map.resolution
    k = 5  # 5 x 5 sub-positions per 5 cm cell
    sub = (np.arange(k) + 0.5) / k
    uv = (band[:, None, None, ::-1] + np.stack(np.meshgrid(sub, sub, indexing="xy"), axis=-1)[None]).reshape(-1, 2)
    d = esdf.value(esdf.map.grid_to_world(uv))
    integral = float(np.exp(-0.5 * d * d / cfg.sigma_d**2).sum()) * (res / k) ** 2 * float(i0e(1.0 / cfg.sigma_f**2))
    brute = integral / (np.count_nonzero(esdf.values > 0.0) * res**2)
    assert math.exp(est[0]) == pytest.approx(brute, rel=0.1)


def _stand_and_bump(esdf, cfg, start_xy, n_contacts: int):
    """The robot stands at the left wall (inflated boundary x = 0.4 m, y = 3 m, heading pi) and bumps it
    again and again (force direction -x in base_link); after the first contact every particle is put
    at ``start_xy`` with heading pi; returns the outcomes of the later contacts and the filter."""
    gl = GlobalLocalizer(esdf, cfg, np.random.default_rng(0))
    f = np.array([-1.0, 0.0])
    gl.add_odometry(0.0, np.zeros(3))
    gl.add_contact(0.01, f)
    n = cfg.n_particles
    gl.xy = np.asarray(start_xy, float)[None] + 0.002 * np.random.default_rng(2).standard_normal((n, 2))
    gl.yaw = np.full(n, math.pi)
    gl.w = np.full(n, 1.0 / n)  # not converged yet (the kidnap test, which runs while tracking, stays out of it)
    out = []
    for k in range(1, n_contacts + 1):
        gl.add_odometry(5.0 * k, np.zeros(3))
        out.append((gl.add_contact(5.0 * k + 0.01, f), gl.elsewhere))
    return out, gl


def test_outside_probability_catches_a_wrong_set_that_explains_each_contact_a_little(maps) -> None:
    """All particles 2.7 m from the truth, 0.15 m off the box's face whose outward normal is the
    contact's (chi2 9 per contact: each contact far better explained than by a pose anywhere, so the
    elsewhere mass stays < 1 %). Without the outside probability the set kept >= 0.95 contact after
    contact (measured on the previous code: 0.996, 0.996); the change-point posterior over the last
    contacts (a robot elsewhere that stays elsewhere explains them at chi2 ~ 0) drops it below 0.95
    at the second contact and re-draws the set by the third. The same set at the truth keeps
    >= 0.95 with an outside probability < 1 %. (Kernel split, roughening and dual draws off, so the
    hand-placed set cannot drift to the wall.)"""
    esdf = build_esdf(load_map(maps["asym"]), robot_radius=0.2)
    cfg = replace(CFG, n_particles=2000, children=1, rough_xy=0.0, rough_yaw=0.0, dual_fraction=0.0)
    wrong, _ = _stand_and_bump(esdf, cfg, (2.8 + 0.15, 4.0), 3)
    assert all(e < 0.01 for _, e in wrong)
    assert wrong[0][0].top_probability >= 0.95  # one contact cannot tell (a chi2-9 place is still a place)
    assert wrong[1][0].top_probability < 0.95 and wrong[1][0].outside > 0.04 and not wrong[1][0].converged
    assert any(o.reset for o, _ in wrong[1:])
    right, gl = _stand_and_bump(esdf, cfg, (0.4, 3.0), 5)
    assert all(o.top_probability >= 0.95 and o.outside < 0.01 and not o.reset for o, _ in right)
    assert abs(gl.modes[0].pose[0] - 0.4) < 0.02


def test_a_kidnap_declared_by_the_outside_probability_redraws_the_whole_set(maps, monkeypatch) -> None:
    """Tracking (converged at the right place, the left wall), a contact the tracked set explains (it passes
    the kidnap test) while the "outside" probability says 0.6 (forced here: the change-point posterior's
    value for one contact, the contacts since the first after the reset): a kidnap declared on a passing
    contact. The set is re-drawn from the contact manifold in full, as after the 2-of-3 failures: within
    0.5 m of the place just declared wrong only the manifold's own share of that wall stays (71 of 2000
    particles here); keeping 1 - 0.6 of the tracked cloud left 829 (the previous code)."""
    esdf = build_esdf(load_map(maps["asym"]), robot_radius=0.2)
    cfg = replace(CFG, n_particles=2000, children=1, rough_xy=0.0, rough_yaw=0.0, dual_fraction=0.0)
    right, gl = _stand_and_bump(esdf, cfg, (0.4, 3.0), 2)
    assert right[-1][0].converged and gl.converged
    old_place = gl.modes[0].pose[:2].copy()
    real = GlobalLocalizer._update_outside

    def forced(self, t, f, log_lpf):
        real(self, t, f, log_lpf)
        self.outside = 0.6
        return self._lpf[0][0]

    monkeypatch.setattr(GlobalLocalizer, "_update_outside", forced)
    gl.add_odometry(15.0, np.zeros(3))
    o = gl.add_contact(15.01, np.array([-1.0, 0.0]))
    assert o.explained_top > cfg.kidnap_mass  # the contact passed the tracked set's kidnap test
    assert o.kidnap and o.reset and gl.kidnaps == [15.01]
    near = int(np.count_nonzero(np.linalg.norm(gl.xy - old_place, axis=1) < 0.5))
    assert near < 0.1 * cfg.n_particles, near


def test_change_point_outside_by_hand() -> None:
    """odds = sum_j h M_j / prod_{i >= j} L_i: two contacts, M = (5e-4, 1e-3), L = (0.1, 0.1), h = 0.02:
    odds = 0.02 (5e-4 / 0.01) + 0.02 (1e-3 / 0.1) = 1.2e-3; the departure before the first contact
    is the likelier one. Four contacts the particles explain at chi2 9 each (L = e^-4.5) against a
    robot elsewhere that explains them at chi2 0 after the first (M = 1e-3): the odds grow with the
    run of contacts, past even at the fourth."""
    from graphbounce.globalloc.likelihood import change_point_outside

    p, j = change_point_outside(np.log([5e-4, 1e-3]), np.log([0.1, 0.1]), 0.02)
    assert p == pytest.approx(1.2e-3 / 1.0012, rel=1e-9) and j == 0
    lo = np.full(4, -4.5)
    ps = [change_point_outside(np.full(k, math.log(1e-3)), lo[:k], 0.02)[0] for k in range(1, 5)]
    assert all(a < b for a, b in zip(ps, ps[1:])) and ps[0] < 0.01 and ps[3] > 0.5


def _corner_manifold(tmp_path):
    """A 30 m x 20 m room (a large map: ~100 m of wall) and the contact history of a robot that bumps the
    left wall at (0.4, 2.0) heading pi, backs 1 m, turns +pi/2 and drives 1.6 m into the bottom wall:
    only the four corners' neighbourhoods (~1 % of the wall band) explain both contacts."""
    from graphbounce.globalloc.manifold import ContactManifold

    esdf = build_esdf(load_map(_write_map(tmp_path, "big", _room(30.0, 20.0))), robot_radius=0.2)
    man = ContactManifold(esdf, GlobalConfig(n_particles=100), None)
    f = np.array([-1.0, 0.0])
    man.record_odometry(0.0, np.zeros(3))
    man.record_contact(0.01, np.zeros(3), f)
    for k in range(1, 11):
        man.record_odometry(0.01 + 0.2 * k, np.array([-0.1 * k, 0.0, 0.0]))
    for k in range(1, 6):
        man.record_odometry(2.01 + 0.2 * k, np.array([-1.0, 0.0, math.pi / 2 * k / 5]))
    for k in range(1, 17):
        man.record_odometry(3.01 + 0.2 * k, np.array([-1.0, 0.1 * k, math.pi / 2]))
    return man, f, np.array([-1.0, 1.6, math.pi / 2]), 6.21


def test_outside_marginal_upper_bound_covers_a_truth_the_draws_missed(tmp_path) -> None:
    """The two-contact window's marginal on a large map, where a draw explains both contacts ~1 time in
    100: with 100 draws the importance-sampled estimate is biased low (its log a mean of rare heavy
    weights: >= 1 nat low in most seeds, measured 8 of 10, the failure mode of a guard against a wrong
    set), its effective sample size tiny; the upper bound (sampled part + 2 standard errors, plus the
    most a region no draw reached can hold) lies above the well-sampled value in every seed, and with
    100 000 draws it is within 0.15 nats of the estimate (the bound is not vacuous)."""
    man, f, odom, t = _corner_manifold(tmp_path)
    starts = [0.01, t]
    ref = man.window_logliks(f, 100_000, np.random.default_rng(0), odom, t, starts)
    assert ref.ess[0] > 200 and float(np.max(ref.log_upper - ref.log_m)) < 0.15
    low = 0
    for s in range(10):
        few = man.window_logliks(f, 100, np.random.default_rng(100 + s), odom, t, starts)
        assert np.all(few.log_upper >= ref.log_m), (s, few.log_upper - ref.log_m)
        low += bool(few.log_m[0] < ref.log_m[0] - 1.0)
        assert few.draws == 100
    assert low >= 4, low
    # pooled batches: the same as one draw of their sum (the sums add)
    a = man.window_logliks(f, 500, np.random.default_rng(7), odom, t, starts)
    b = man.window_logliks(f, 500, np.random.default_rng(8), odom, t, starts, more=a)
    assert b.draws == 1000 and np.all(b.lse >= a.lse)


def test_outside_marginal_scores_the_current_contact_robustly(maps) -> None:
    """Both terms of the outside odds use the robust likelihood for the current contact: the marginal is
    (1 - eps) x the sampled Gaussian part + eps exp(-gate / 2) x the window's marginal without the
    current contact (``log_prev``), exactly, on the same draws."""
    esdf = build_esdf(load_map(maps["asym"]), robot_radius=0.2)
    gl = GlobalLocalizer(esdf, replace(CFG, n_particles=2000), np.random.default_rng(0))
    f = np.array([-1.0, 0.0])
    prev = np.array([-3.0])
    g = gl.manifold.window_logliks(f, 4000, np.random.default_rng(1), None, 0.0, [0.0])
    r = gl.manifold.window_logliks(f, 4000, np.random.default_rng(1), None, 0.0, [0.0], log_prev=prev)
    eps, gate = CFG.outlier_probability, CFG.gate
    assert math.exp(r.log_m[0]) == pytest.approx((1 - eps) * math.exp(g.log_m[0]) + eps * math.exp(-0.5 * gate - 3.0), rel=1e-12)
    assert r.log_upper[0] >= r.log_m[0]


def test_unjudged_outside_probability_holds_convergence_off(maps, monkeypatch) -> None:
    """The filter's use of the bound: a set at the truth (the left wall, every contact explained) whose
    outside marginals come back low with an upper bound high (what the draws of a large map give when
    they miss a region: forced here, the estimate 1e-9, the bound 10): the filter draws more batches up
    to its budget (``outside_max_candidates / outside_candidates`` of them), then calls the outside
    probability unjudged and neither converges nor reports itself confident: the modes are scaled by the
    bound (every particle sits in the top mode, which reports 1 - bound < 0.95); with the bound as low
    as the estimate it converges at once."""
    from graphbounce.globalloc.manifold import ContactManifold, WindowMarginals

    esdf = build_esdf(load_map(maps["asym"]), robot_radius=0.2)
    cfg = replace(CFG, n_particles=2000, children=1, rough_xy=0.0, rough_yaw=0.0, dual_fraction=0.0,
                  outside_candidates=0.5, outside_max_candidates=2.0)
    calls: list[int] = []

    def fake(upper: float):
        def window_logliks(self, f, m, rng, odom_now, t_now, starts, log_prev=None, more=None):
            calls.append(m)
            k = len(starts)
            z = np.zeros(k)
            return WindowMarginals(np.full(k, math.log(1e-9)), np.full(k, math.log(upper)), z, m + (0 if more is None else more.draws), z, z)
        return window_logliks

    monkeypatch.setattr(ContactManifold, "window_logliks", fake(10.0))
    right, gl = _stand_and_bump(esdf, cfg, (0.4, 3.0), 3)
    assert all(o.top_probability < 0.95 and not o.converged for o, _ in right)
    assert right[-1][0].top_probability == pytest.approx(1.0 - gl.outside_upper, abs=1e-6)
    assert gl.outside_unjudged and not gl.converged and gl.outside < 1e-6 and gl.outside_upper > 0.05
    assert calls == [1000] * 4 * 3  # 4 batches of 1000 draws (the budget: 4000) at each of the 3 contacts
    calls.clear()
    monkeypatch.setattr(ContactManifold, "window_logliks", fake(1e-9))
    right, gl = _stand_and_bump(esdf, cfg, (0.4, 3.0), 3)
    assert all(o.converged for o, _ in right) and not gl.outside_unjudged
    assert calls == [1000] * 3  # judged by the first batch
