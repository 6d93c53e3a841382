"""Figures: written as real PNGs, and drawing what they claim (zones, tracks, limits)."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest
from matplotlib.patches import Circle

from splinecas.metrics import closest_approaches
from splinecas.plotting import (
    plot_time_histories,
    plot_trajectory,
    time_histories_figure,
    trajectory_figure,
    write_figures,
)
from splinecas.scenario import load_scenario
from splinecas.simulation import ReplanRecord, SimulationResult

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def synthetic_result(name: str) -> SimulationResult:
    """A smooth avoidance-like track for a built-in scenario (no closed loop involved)."""
    sc = load_scenario(name)
    t = np.arange(0.0, sc.duration_s + 1e-9, sc.planner.step_s)
    ref, _, _ = sc.reference.sample(t)
    bump = np.zeros_like(t)
    for ob in sc.obstacles:
        ca_t = t[np.argmin(np.linalg.norm(ref - ob.center_at(t), axis=1))]
        bump += 1.3 * ob.radius_m * np.exp(-(((t - ca_t) / 15.0) ** 2))
    pos = ref + np.column_stack([np.zeros_like(t), bump, 0.1 * bump])
    pos[:, 2] += (np.asarray(sc.ownship.position_m)[2] - ref[0, 2]) * np.exp(-t / 20.0)
    vel = np.gradient(pos, t, axis=0)
    speed = np.linalg.norm(vel, axis=1)
    state = np.column_stack([pos, np.arcsin(vel[:, 2] / speed),
                             np.arctan2(vel[:, 1], vel[:, 0]), speed])
    inputs = np.column_stack([0.3 * np.sin(t / 9.0), 13.4 + np.sin(t / 5.0),
                              1.0 + 0.1 * np.cos(t / 4.0)])
    replans = [ReplanRecord(float(tr), 2.0, "optimal", 1.0, "c0", 9,
                            "initial" if tr == 0 else "periodic")
               for tr in np.arange(0.0, sc.duration_s, sc.planner.replan_s)]
    for ob in sc.obstacles:
        if ob.appears_s > 0:
            replans.append(ReplanRecord(ob.appears_s, 4.0, "optimal", 1.0, "c3", 20, "pop-up"))
    replans.sort(key=lambda r: r.t_s)
    return SimulationResult(sc, t, state, inputs, tuple(replans))


@pytest.fixture(scope="module")
def paper_b():
    return synthetic_result("paper-b")


@pytest.fixture(scope="module")
def paper_a():
    return synthetic_result("paper-a")


@pytest.mark.parametrize("name", ["paper-a", "paper-b"])
def test_write_figures_writes_two_real_pngs(tmp_path, name):
    result = synthetic_result(name)
    files = write_figures(result, tmp_path / "figs")
    assert [f.name for f in files] == ["trajectory.png", "time-histories.png"]
    for f in files:
        data = f.read_bytes()
        assert data[:8] == PNG_SIGNATURE
        assert len(data) > 20_000
        width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
        assert (width, height) == (1320, 880)            # 12 x 8 in at 110 dpi


def test_single_figure_functions(tmp_path, paper_b):
    for draw, fname in ((plot_trajectory, "a.png"), (plot_time_histories, "b.png")):
        out = draw(paper_b, tmp_path / fname)
        assert out == tmp_path / fname
        assert out.read_bytes()[:8] == PNG_SIGNATURE


def test_trajectory_figure_draws_zones_at_closest_approach(paper_b):
    fig = trajectory_figure(paper_b)
    assert paper_b.scenario.name in fig.get_suptitle()
    ax3, ax_xy, ax_xz = fig.axes
    assert ax3.name == "3d"
    approaches = closest_approaches(paper_b)
    for ax, j in ((ax_xy, 1), (ax_xz, 2)):
        assert ax.get_aspect() == 1.0                   # equal scale: zones are round
        circles = [p for p in ax.patches if isinstance(p, Circle)]
        assert len(circles) == len(paper_b.scenario.obstacles)
        for circle, ca in zip(circles, approaches, strict=True):
            assert circle.center == pytest.approx((ca.center_m[0], ca.center_m[j]))
            assert circle.radius == ca.radius_m
        # the flown track is drawn
        xs = np.concatenate([line.get_xdata() for line in ax.get_lines()])
        assert xs.max() >= paper_b.position_m[:, 0].max() - 1e-6
    assert "(m)" in ax_xy.get_ylabel() and "(m)" in ax_xz.get_xlabel()
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "aircraft" in labels and "reference" in labels
    assert any("intruder1" in s and "200 m" in s for s in labels)


def test_time_histories_show_obstacles_from_appearance_and_limits(paper_a):
    fig = time_histories_figure(paper_a)
    assert paper_a.scenario.name in fig.get_suptitle()
    axes = fig.axes
    assert len(axes) == 6
    (popup,) = paper_a.scenario.obstacles
    assert popup.appears_s > 0
    ax_x = axes[0]
    obstacle_lines = [ln for ln in ax_x.get_lines()
                      if np.allclose(np.asarray(ln.get_ydata(), float), popup.center_m[0])]
    assert obstacle_lines, "the pop-up obstacle's x is drawn"
    assert min(np.asarray(ln.get_xdata(), float).min()
               for ln in obstacle_lines) == pytest.approx(popup.appears_s)
    lim = paper_a.scenario.aircraft.limits
    speed_ax = axes[1]
    horizontal = {round(float(ln.get_ydata()[0]), 6) for ln in speed_ax.get_lines()
                  if len(set(np.asarray(ln.get_ydata(), float))) == 1
                  and len(ln.get_ydata()) == 2}
    assert {lim.speed_mps[0], lim.speed_mps[1]} <= horizontal
    assert "(s)" in axes[-1].get_xlabel()
    assert "deg" in axes[3].get_ylabel() and "deg" in axes[5].get_ylabel()


def test_no_pyplot_and_no_obstacles(tmp_path):
    """The module never touches pyplot's global state; a run without obstacles draws too."""
    code = textwrap.dedent(f"""
        import sys
        import numpy as np
        from splinecas.aircraft import aerosonde
        from splinecas.reference import LineReference
        from splinecas.scenario import OwnshipInitial, Scenario
        from splinecas.simulation import SimulationResult
        from splinecas.plotting import write_figures
        sc = Scenario("empty", "no obstacles", 20.0, aerosonde(),
                      OwnshipInitial((0.0, 0.0, 1000.0), 30.0, 0.0),
                      LineReference((0.0, 0.0, 1000.0), 0.0, 30.0))
        t = np.arange(0.0, 20.01, 0.2)
        state = np.column_stack([30 * t, 0 * t, 1000 + 0 * t, 0 * t, 0 * t, 30 + 0 * t])
        res = SimulationResult(sc, t, state, np.tile([0.0, 13.4, 1.0], (t.size, 1)))
        files = write_figures(res, {str(tmp_path)!r})
        assert all(f.stat().st_size > 10000 for f in files)
        assert "matplotlib.pyplot" not in sys.modules, "pyplot was imported"
    """)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr


def test_turning_reference_uses_the_profile_along_the_reference():
    result = synthetic_result("waypoint-turn")
    fig = trajectory_figure(result)
    by_title = {ax.get_title(): ax for ax in fig.axes}
    profile = by_title["vertical profile along the reference"]
    plan = by_title["horizontal projection (x-y)"]
    assert profile.get_aspect() == 1.0 and plan.get_aspect() == 1.0
    (ca,) = closest_approaches(result)
    (circle,) = [p for p in profile.patches if isinstance(p, Circle)]
    along = float(result.scenario.reference.along_track_m(np.asarray(ca.center_m))[0])
    assert circle.center == pytest.approx((along, ca.center_m[2]))
    (circle_xy,) = [p for p in plan.patches if isinstance(p, Circle)]
    assert circle_xy.center == pytest.approx(ca.center_m[:2])
    # the whole turn is in view in the plan
    x0, x1 = plan.get_xlim()
    y0, y1 = plan.get_ylim()
    p = result.position_m
    assert x0 <= p[:, 0].min() and p[:, 0].max() <= x1
    assert y0 <= p[:, 1].min() and p[:, 1].max() <= y1
