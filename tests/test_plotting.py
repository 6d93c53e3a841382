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
    MIN_SPANS,
    FigureWorkers,
    plot_separation_inputs,
    plot_time_histories,
    plot_trajectory,
    separation_inputs_figure,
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


FIGURES = ["trajectory", "time-histories", "separation-inputs"]


def png_size(data: bytes) -> tuple[int, int]:
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


@pytest.mark.parametrize("name", ["paper-a", "paper-b"])
def test_write_figures_writes_three_real_pngs_at_the_asked_resolution(tmp_path, name):
    result = synthetic_result(name)
    low = write_figures(result, tmp_path / "low", dpi=40)
    high = write_figures(result, tmp_path / "high", dpi=80)
    assert [f.name for f in high] == [f"{n}.png" for n in FIGURES]
    for a, b in zip(low, high, strict=True):
        data = b.read_bytes()
        assert data[:8] == PNG_SIGNATURE
        # the resolution is honoured: twice the dpi, twice the pixels each way (+-1 rounding)
        (wa, ha), (wb, hb) = png_size(a.read_bytes()), png_size(data)
        assert abs(wb - 2 * wa) <= 2 and abs(hb - 2 * ha) <= 2
        assert wb > hb                                     # landscape pages


@pytest.mark.parametrize("fmt, signature", [("pdf", b"%PDF"), ("svg", b"<?xml")])
def test_vector_formats(tmp_path, paper_b, fmt, signature):
    files = write_figures(paper_b, tmp_path, fmt=fmt)
    assert [f.name for f in files] == [f"{n}.{fmt}" for n in FIGURES]
    for f in files:
        assert f.read_bytes()[:5].startswith(signature)
    if fmt == "svg":                                       # text stays text
        text = files[2].read_text()
        assert "<svg" in text and "separation (m)" in text and "thrust T (N)" in text
    if fmt == "pdf":                                       # TrueType fonts, no Type 3
        data = files[0].read_bytes()
        assert b"/Type3" not in data and b"/FontFile2" in data
    with pytest.raises(ValueError, match="fmt"):
        write_figures(paper_b, tmp_path, fmt="jpeg")


def test_single_figure_functions(tmp_path, paper_b):
    for draw, fname in ((plot_trajectory, "a.png"), (plot_time_histories, "b.png"),
                        (plot_separation_inputs, "c.pdf")):
        out = draw(paper_b, tmp_path / fname, fmt=fname[-3:])
        assert out == tmp_path / fname
        assert out.read_bytes()[:4] in (PNG_SIGNATURE[:4], b"%PDF")


def test_trajectory_figure_draws_zones_at_closest_approach(paper_b):
    fig = trajectory_figure(paper_b)
    assert paper_b.scenario.name in fig.get_suptitle()
    ax3, ax_xy, ax_xz = fig.axes
    assert ax3.name == "3d"
    approaches = closest_approaches(paper_b)
    assert ax_xy.get_aspect() == 1.0                   # equal scale: zones are round
    assert "stretched" in ax_xz.get_title()             # 30 m of climb over 7 km: stretched
    for ax, j in ((ax_xy, 1), (ax_xz, 2)):
        circles = [p for p in ax.patches if isinstance(p, Circle)]
        assert len(circles) == len(paper_b.scenario.obstacles)
        for circle, ca in zip(circles, approaches, strict=True):
            assert circle.center == pytest.approx((ca.center_m[0], ca.center_m[j]))
            assert circle.radius == ca.radius_m
        # the flown track is drawn
        xs = np.concatenate([line.get_xdata() for line in ax.get_lines()])
        assert xs.max() >= paper_b.position_m[:, 0].max() - 1e-6
    assert "(m)" in ax_xy.get_ylabel() and "(m)" in ax_xz.get_xlabel()
    # both projections on one x-axis, fitted to the flight (the equal scale widens y, not x)
    fig.canvas.draw()
    assert ax_xy.get_xlim() == pytest.approx(ax_xz.get_xlim())
    x0, x1 = ax_xy.get_xlim()
    span = paper_b.position_m[:, 0].max() - paper_b.position_m[:, 0].min()
    assert x1 - x0 < 1.1 * span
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
    by_title = {ax.get_title().split(" (")[0]: ax for ax in fig.axes}
    profile = by_title["vertical profile along the reference"]
    plan = by_title["horizontal projection"]
    assert plan.get_aspect() == 1.0
    z = result.position_m[:, 2]
    lo, hi = profile.get_ylim()
    assert lo <= z.min() and z.max() <= hi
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


def drawn(fig):
    """Lay out and draw a figure (tick labels and offsets exist only after a draw)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig).draw()
    return fig


def test_no_offset_noise_on_a_flat_heading(paper_b):
    """A heading wandering by +-6e-6 deg is a flat line, with no "1e-6" offset label."""
    t = paper_b.t_s
    state = paper_b.state.copy()
    state[:, 1] = 10.0                                         # straight and level
    state[:, 2] = 1000.0
    state[:, 3] = 0.0
    state[:, 4] = np.radians(6e-6) * np.sin(t / 7.0)
    state[:, 5] = 30.0 + 1e-7 * np.cos(t)
    flat = SimulationResult(paper_b.scenario, t, state, paper_b.inputs, paper_b.replans)
    for fig in (drawn(time_histories_figure(flat)), drawn(separation_inputs_figure(flat)),
                drawn(trajectory_figure(flat))):
        for ax in fig.axes:
            if ax.name == "3d":
                continue
            assert ax.yaxis.get_offset_text().get_text() == "", ax.get_ylabel()
            assert ax.xaxis.get_offset_text().get_text() == "", ax.get_xlabel()
    axes = time_histories_figure(flat).axes
    heading = axes[3]
    assert "heading" in heading.get_ylabel()
    lo, hi = heading.get_ylim()
    assert hi - lo >= MIN_SPANS["angle_deg"]
    speed = axes[1]
    lo, hi = speed.get_ylim()
    assert hi - lo >= MIN_SPANS["speed_mps"]
    for ax in axes[0::2][1:]:                                  # y and z: 20 m at least
        lo, hi = ax.get_ylim()
        assert hi - lo >= MIN_SPANS["position_m"]


def test_small_climb_is_stretched_into_view(paper_b):
    fig = trajectory_figure(paper_b)
    ax3, _, ax_xz = fig.axes
    z = paper_b.position_m[:, 2]
    for lo, hi in (ax_xz.get_ylim(), ax3.get_zlim()):
        assert lo <= z.min() and z.max() <= hi
        assert hi - lo < 3 * (z.max() - z.min()) + 25.0         # not +-200 m of zone
    assert "vertical scale x" in ax3.get_title()


def test_big_climb_stays_at_true_scale(paper_b):
    state = paper_b.state.copy()
    state[:, 2] += 900.0 * np.clip((paper_b.t_s - 60.0) / 120.0, 0.0, 1.0)
    climb = SimulationResult(paper_b.scenario, paper_b.t_s, state, paper_b.inputs)
    fig = trajectory_figure(climb)
    ax3, _, ax_xz = fig.axes
    assert ax_xz.get_aspect() == 1.0 and "stretched" not in ax_xz.get_title()
    assert "vertical scale" not in ax3.get_title()


def test_separation_panel_measures_from_appearance_with_radius_and_limits(paper_a):
    fig = separation_inputs_figure(paper_a)
    ax_sep, ax_bank, ax_n, ax_thrust = fig.axes
    (popup,) = paper_a.scenario.obstacles
    t = paper_a.t_s
    (line,) = [ln for ln in ax_sep.get_lines() if len(ln.get_xdata()) == t.size]
    d = np.asarray(line.get_ydata(), float)
    want = np.linalg.norm(paper_a.position_m - popup.center_at(t), axis=1)
    known = t >= popup.appears_s
    assert np.all(np.isnan(d[~known]))
    assert d[known] == pytest.approx(want[known])
    radii = [ln for ln in ax_sep.get_lines() if ln.get_linestyle() == "--"]
    assert [float(ln.get_ydata()[0]) for ln in radii] == [popup.radius_m]
    (ca,) = closest_approaches(paper_a)
    assert ax_sep.get_ylim()[1] >= 2 * popup.radius_m
    (label,) = [tx for tx in ax_sep.texts if f"{ca.min_distance_m:.1f} m" in tx.get_text()]
    # the label sits under its point (the curve rises on both sides of it), on a white box
    assert label.get_position()[1] < 0 and label.get_va() == "top"
    assert label.get_bbox_patch() is not None
    lim = paper_a.scenario.aircraft.limits
    for ax, interval, factor in ((ax_bank, lim.bank_rad, 180 / np.pi),
                                 (ax_n, lim.load_factor, 1.0), (ax_thrust, lim.thrust_n, 1.0)):
        flat = {round(float(ln.get_ydata()[0]), 6) for ln in ax.get_lines()
                if len(ln.get_ydata()) == 2}
        assert {round(interval[0] * factor, 6), round(interval[1] * factor, 6)} <= flat
        lo, hi = ax.get_ylim()
        assert lo < interval[0] * factor and interval[1] * factor < hi   # limits in view
    assert "bank" in ax_bank.get_ylabel() and "(N)" in ax_thrust.get_ylabel()
    assert "(s)" in ax_thrust.get_xlabel()


def test_figures_use_the_worlds_truth_when_present(paper_b):
    import dataclasses

    from test_replay import manoeuvring

    world = manoeuvring(dataclasses.replace(paper_b, plans=()))
    ax_sep = separation_inputs_figure(world).axes[0]
    lines = [ln for ln in ax_sep.get_lines() if len(ln.get_xdata()) == world.t_s.size]
    d = np.asarray(lines[0].get_ydata(), float)
    want = np.linalg.norm(world.position_m - world.obstacle_positions_m[0], axis=1)
    assert d == pytest.approx(want)


def campaign_rows(n=120, seed=3):
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        un = float(rng.uniform(0.0, 300.0))
        eq = max(un, 170.0 + float(rng.uniform(0, 10)))
        rows.append({"equipped_min_distance_m": eq, "unequipped_min_distance_m": un,
                     "equipped_los": eq < 150, "unequipped_los": un < 150,
                     "equipped_nmac": False, "unequipped_nmac": un < 40,
                     "equipped_cpa_horizontal_m": eq, "equipped_cpa_vertical_m": 10.0,
                     "unequipped_cpa_horizontal_m": un, "unequipped_cpa_vertical_m": 10.0,
                     "error": None if i else "boom"})
    return rows


def test_campaign_histograms_overlap_legibly(tmp_path):
    """Unequipped: a light filled area; equipped: an unfilled bold outline over it."""
    from matplotlib.patches import Polygon

    from splinecas.campaign.plotting import closest_approach_figure, write_campaign_figures

    rows = campaign_rows()
    ax = closest_approach_figure(rows, 150.0).axes[0]
    polys = [p for p in ax.patches if isinstance(p, Polygon)]
    filled = [p for p in polys if p.get_fill()]
    outlines = [p for p in polys if not p.get_fill()]
    assert len(filled) == 1 and filled[0].get_alpha() <= 0.4          # see-through area
    assert any(p.get_linewidth() >= 1.5 for p in outlines)           # the equipped outline
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(s.startswith("unequipped") for s in labels)
    assert any(s.startswith("equipped") for s in labels)
    assert ax.get_yscale() == "log"
    files = write_campaign_figures(rows, tmp_path, 150.0, fmt="pdf")
    assert [f.name for f in files] == ["closest-approach.pdf", "miss-distance.pdf",
                                       "paired.pdf"]
    assert all(f.read_bytes()[:4] == b"%PDF" for f in files)


# --- figures drawn by forked workers: the same files, and never fewer ---------------------

needs_workers = pytest.mark.skipif(sys.platform != "linux",
                                   reason="figure workers fork (Linux only)")


def _two_cpus(monkeypatch):
    monkeypatch.setattr("os.sched_getaffinity", lambda pid: {0, 1}, raising=False)
    monkeypatch.setattr("os.getloadavg", lambda: (0.2, 0.2, 0.2))


@needs_workers
def test_workers_write_the_same_bytes_as_drawing_here(tmp_path, monkeypatch, paper_b):
    _two_cpus(monkeypatch)
    here = write_figures(paper_b, tmp_path / "here")
    with FigureWorkers.start() as workers:
        assert len(workers._processes) == 2
        (tmp_path / "there").mkdir()
        workers.submit(paper_b, tmp_path / "there", "png", None)
        there = write_figures(paper_b, tmp_path / "there", workers=workers)
        assert workers._processes[0].is_alive()  # idle, waiting for the next run
    assert [p.name for p in there] == [p.name for p in here] == [f"{n}.png" for n in FIGURES]
    for a, b in zip(here, there, strict=True):
        assert a.read_bytes() == b.read_bytes()


@needs_workers
def test_figures_a_dead_worker_leaves_are_drawn_here(tmp_path, monkeypatch, paper_b):
    _two_cpus(monkeypatch)
    with FigureWorkers.start() as workers:
        for proc in workers._processes:
            proc.kill()
            proc.join()
        files = write_figures(paper_b, tmp_path, workers=workers)
    assert [p.name for p in files] == [f"{n}.png" for n in FIGURES]
    for path in files:
        assert path.read_bytes().startswith(PNG_SIGNATURE)


def test_no_workers_on_one_cpu_or_busy_cpus(monkeypatch):
    monkeypatch.setattr("os.sched_getaffinity", lambda pid: {0}, raising=False)
    monkeypatch.setattr("os.cpu_count", lambda: 1)
    monkeypatch.setattr("os.getloadavg", lambda: (0.0, 0.0, 0.0))
    assert FigureWorkers.start() is None
    monkeypatch.setattr("os.sched_getaffinity", lambda pid: {0, 1}, raising=False)
    monkeypatch.setattr("os.getloadavg", lambda: (1.5, 1.0, 1.0))  # no core free
    assert FigureWorkers.start() is None


@needs_workers
def test_workers_stop_with_their_context(monkeypatch):
    _two_cpus(monkeypatch)
    with FigureWorkers.start() as workers:
        procs = list(workers._processes)
    assert procs and not any(p.is_alive() for p in procs)
