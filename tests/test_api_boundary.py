"""The public functions of the lower layers refuse bad arguments by name.

Each test is one rule of the boundary: a wrong type, shape, size or value is a ValueError
whose message starts with the argument's name and says what was expected (not a NumPy or
Python message from inside, and not a silently wrong result), while the inputs accepted
before (lists, NumPy scalars, ints for floats) still are.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from splinecas.aircraft import aerosonde, derivative, get_preset, integrate, rk4_step
from splinecas.flatness import flat_derivatives, flat_state
from splinecas.obstacles import ObstacleField, SphereObstacle
from splinecas.profile import ProfileGrid
from splinecas.reference import LineReference, Reference
from splinecas.scenario import load_scenario, scenario_warnings
from splinecas.simulation import simulate
from splinecas.splines import SplineBasis, basis_matrix, bezier_knots, open_uniform_knots

X = [0.0, 0.0, 1000.0, 0.0, 0.0, 30.0]
U = [0.0, 13.4, 1.0]


@pytest.fixture(scope="module")
def ac():
    return aerosonde()


# --------------------------------------------------------------------------------------------
# aircraft

@pytest.mark.parametrize("call, name", [
    (lambda ac: derivative(ac, [0, 0, 0, 0, 0, 0.0], U), "state"),       # V = 0: NaN, -inf
    (lambda ac: derivative(ac, X[:5], U), "state"),
    (lambda ac: derivative(ac, X, U, wind_mps="abc"), "wind_mps"),
    (lambda ac: derivative(ac, X, U, wind_mps=np.zeros((4, 3))), "wind_mps"),  # batch > state
    (lambda ac: derivative(ac, np.tile(X, (4, 1)), np.tile(U, (5, 1))), "inputs"),
    (lambda ac: derivative("aerosonde", X, U), "params"),
    (lambda ac: rk4_step(ac, X, U, -0.2), "dt_s"),
    (lambda ac: rk4_step(ac, X, U, math.nan), "dt_s"),
    (lambda ac: rk4_step(ac, X, "abc", 0.2), "inputs"),
    (lambda ac: integrate("aerosonde", X, U, 0.2, 3), "params"),
    (lambda ac: integrate(ac, X, "abc", 0.2, 3), "inputs"),
    (lambda ac: integrate(ac, X, U, 0.2, 10**12), "n_steps"),           # was 43.7 TiB
    (lambda ac: integrate(ac, np.tile(X, (1000, 1)), U, 0.2, 100_000), "n_steps"),
    (lambda ac: integrate(ac, X, np.tile(U, (5, 1)), 0.2, 4, per_step=True), "inputs"),
    (lambda ac: integrate(ac, X, U, 0.2, 4, per_step=1), "per_step"),
    (lambda ac: flat_derivatives(ac, X[:5], U), "state"),
    (lambda ac: flat_derivatives(ac, X, U, wind_mps=[1, 2]), "wind_mps"),
])
def test_dynamics_name_a_bad_argument(ac, call, name):
    with pytest.raises(ValueError, match=rf"^{name}: expected"):
        call(ac)


def test_dynamics_accept_lists_ints_and_numpy_scalars(ac):
    ref = derivative(ac, np.array(X), np.array(U))
    np.testing.assert_array_equal(derivative(ac, [0, 0, 1000, 0, 0, 30], U), ref)
    np.testing.assert_array_equal(rk4_step(ac, X, U, np.float32(0.25)), rk4_step(ac, X, U, 0.25))
    assert rk4_step(ac, X, U, 1).shape == (6,)
    windy = derivative(ac, X, U, [1, 0, 0])
    np.testing.assert_array_equal(windy[:3], ref[:3] + np.array([1.0, 0, 0]))


def test_integrate_reads_held_inputs_as_a_batch_whatever_n_steps(ac):
    """27 held input sets with one state are 27 trajectories even for n_steps = 27 (they
    were one aircraft's per-step inputs then); per_step=True says they are per step."""
    held = np.tile([0.1, 14.0, 1.0], (27, 1))
    assert integrate(ac, X, held, 0.2, 27).shape == (28, 27, 6)
    assert integrate(ac, X, held, 0.2, 50).shape == (51, 27, 6)
    per_step = integrate(ac, X, held, 0.2, 27, per_step=True)
    assert per_step.shape == (28, 6)
    np.testing.assert_array_equal(per_step, integrate(ac, X, held[0], 0.2, 27))


def test_presets_name_their_argument(ac):
    for bad in (None, ["a"], 5):
        with pytest.raises(ValueError, match=r"^name: expected a preset name"):
            get_preset(bad)
    with pytest.raises(ValueError, match=r"^name: unknown preset 'cessna'"):
        get_preset("cessna")
    for bad in (5, "", None):
        with pytest.raises(ValueError, match=r"^name: expected a non-empty string"):
            ac.with_overrides(name=bad)
    assert ac.with_overrides(name="heavy", mass_kg=np.float32(14)).mass_kg == 14.0


# --------------------------------------------------------------------------------------------
# flatness

def test_flat_state_names_shapes(ac):
    fs = flat_state(ac, [30, 0, 0], [0, 0, 0])
    np.testing.assert_allclose(fs.state([0, 0, 0]), [0, 0, 0, 0, 0, 30], atol=1e-12)
    for bad in (None, [0, 0], np.zeros((5, 3)), "abc"):
        with pytest.raises(ValueError, match=r"^position_m: expected"):
            fs.state(bad)
    with pytest.raises(ValueError, match=r"^acceleration_mps2: expected a batch shape"):
        flat_state(ac, np.tile([30.0, 0, 0], (4, 1)), np.zeros((5, 3)))
    with pytest.raises(ValueError, match=r"^velocity_mps: expected"):
        flat_state(ac, "abc", [0, 0, 0])
    with pytest.raises(ValueError, match=r"^params: expected"):
        flat_state(None, [30, 0, 0], [0, 0, 0])


# --------------------------------------------------------------------------------------------
# references

def test_reference_times_and_points_are_checked():
    ref = LineReference([0, 0, 1000], 0.0, 30.0)
    for bad in ("abc", None, math.nan, [0.0, math.inf]):
        with pytest.raises(ValueError, match=r"^t_s: expected finite times"):
            ref.sample(bad)
    for bad in ([1, 2], np.zeros((2, 6)), np.zeros((2, 2, 3)), "abc"):   # (2, 6): not 4 points
        with pytest.raises(ValueError, match=r"^points_m: expected"):
            ref.cross_track_m(bad)
        with pytest.raises(ValueError, match=r"^points_m: expected"):
            ref.along_track_m(bad)
    with pytest.raises(ValueError, match=r"^t_s: expected one time or one per point"):
        ref.along_track_lag_m(np.zeros((4, 3)), np.zeros(3))
    with pytest.raises(ValueError, match=r"^t_s: expected one time or one per point"):
        ref.local_lag_m(np.zeros((4, 3)), np.zeros(3))
    # accepted: one point, a scalar time, a list, NaN points (a NaN distance)
    assert ref.cross_track_m([0, 10, 1000]).tolist() == [10.0]
    np.testing.assert_array_equal(ref.along_track_lag_m(np.zeros((2, 3)), 1), [30.0, 30.0])
    assert np.isnan(ref.cross_track_m([math.nan, 0, 0])[0])


class _Broken(Reference):
    """A user's reference whose sample returns what it is told to."""

    def __init__(self, make):
        self.speed_mps, self.make = 30.0, make

    length_m = math.inf

    def sample(self, t_s):
        return self.make(np.asarray(t_s, dtype=float).reshape(-1))

    def cross_track_m(self, points_m):
        return np.zeros(len(points_m))

    def along_track_m(self, points_m):
        return np.zeros(len(points_m))


@pytest.mark.parametrize("make, told", [
    (lambda t: (np.full((len(t), 3), np.nan), np.zeros((len(t), 3)), np.zeros((len(t), 3))),
     "finite pos_m"),
    (lambda t: (np.zeros(len(t)), np.zeros((len(t), 3)), np.zeros((len(t), 3))), "pos_m of shape"),
    (lambda t: (np.zeros((len(t), 3)), np.zeros((len(t) - 1, 3)), np.zeros((len(t), 3))),
     "vel_mps of shape"),
    (lambda t: [np.zeros((len(t), 3))] * 3, "a tuple"),
])
def test_checked_sample_refuses_a_bad_subclass_result(make, told):
    t = np.linspace(0.0, 100.0, 501)
    with pytest.raises(ValueError, match=rf"^reference: _Broken.sample: expected {told}"):
        _Broken(make).checked_sample(t)
    good = _Broken(lambda t: (np.zeros((len(t), 3)),) * 3)
    assert good.checked_sample(t)[0].shape == (501, 3)
    line = LineReference([0, 0, 1000], 0.3, 30.0)
    for got, want in zip(line.checked_sample(t), line.sample(t), strict=True):
        np.testing.assert_array_equal(got, want)


# --------------------------------------------------------------------------------------------
# obstacles

def test_sphere_obstacle_and_its_times():
    with pytest.raises(ValueError, match=r"^center_m: expected 3 finite numbers"):
        SphereObstacle(center_m="abc", radius_m=5.0)
    with pytest.raises(ValueError, match=r"^t_s: expected finite times"):
        SphereObstacle((0, 0, 0), 5.0).center_at("x")
    for value in (np.float32(5), np.int64(5), 5, 5.0, math.inf):   # as radius_m takes them
        assert SphereObstacle((0, 0, 0), 5.0, margin_m=value).margin_m == float(value)
        assert SphereObstacle((0, 0, 0), 5.0, turn_for_s=value).turn_for_s == float(value)
    for bad in (True, -1.0, math.nan, "5"):
        with pytest.raises(ValueError, match=r"^margin_m: expected"):
            SphereObstacle((0, 0, 0), 5.0, margin_m=bad)


def test_field_from_obstacles_and_distances_name_their_arguments():
    for bad in (None, 5, SphereObstacle((0, 0, 0), 5.0)):
        with pytest.raises(ValueError, match=r"^obstacles: expected an iterable"):
            ObstacleField.from_obstacles(bad)
    field_ = ObstacleField.from_obstacles([SphereObstacle((0, 0, 0), 5.0)])
    with pytest.raises(ValueError, match=r"^points_m: expected"):
        field_.surface_distance_m([1, 2], [0.0])
    with pytest.raises(ValueError, match=r"^t_s: expected one time per point"):
        field_.surface_distance_m(np.zeros((3, 3)), [0.0, 1.0])
    with pytest.raises(ValueError, match=r"^t_s: expected finite times"):
        field_.center_distance_m(np.zeros((1, 3)), ["a"])
    np.testing.assert_array_equal(field_.surface_distance_m([10, 0, 0], 0.0), [[5.0]])


def _arrays(k=2, **changes):
    values = dict(centers_m=np.zeros((k, 3)), velocities_mps=np.zeros((k, 3)),
                  radii_m=np.full(k, 50.0), appears_s=np.zeros(k),
                  ids=tuple(f"o{i}" for i in range(k)))
    values.update(changes)
    return values


@pytest.mark.parametrize("changes, name", [
    ({"radii_m": np.array([50.0, -5.0])}, "radii_m"),     # was "optimal, safe"
    ({"radii_m": np.array([50.0, np.nan])}, "radii_m"),   # was a NaN margin
    ({"velocities_mps": np.zeros((1, 3))}, "velocities_mps"),  # was broadcast
    ({"centers_m": np.zeros((3, 3))}, "centers_m"),       # was IndexError in the planner
    ({"appears_s": [0.0]}, "appears_s"),
    ({"ids": ("o0", "a/b")}, r"ids\[1\]"),
    ({"ids": "ab"}, "ids"),
    ({"prediction": np.zeros((2, 5))}, "prediction"),
    ({"prediction": np.array([[0, 0, -1.0, 0, 0, 1], [0] * 6])}, r"prediction\[0, 2\]"),
    ({"paths": (None,)}, "paths"),
    ({"paths": (None, "p")}, r"paths\[1\]"),
])
def test_field_constructor_checks_its_arrays(changes, name):
    with pytest.raises(ValueError, match=rf"^{name}: expected"):
        ObstacleField(**_arrays(**changes))


def test_field_constructor_keeps_valid_arrays_read_only():
    field_ = ObstacleField(**_arrays(centers_m=[[0, 0, 0], [1, 2, 3]]))
    assert field_.centers_m.dtype == np.float64 and not field_.centers_m.flags.writeable
    built = ObstacleField.from_obstacles(field_.obstacles())
    assert built.predicts_as(field_) and built.ids == field_.ids
    empty = ObstacleField(**_arrays(k=0))
    assert len(empty) == 0 and empty.prediction.shape == (0, 6)


# --------------------------------------------------------------------------------------------
# splines and the profile grid

@pytest.mark.parametrize("call, name", [
    (lambda: open_uniform_knots(10**9, 3), "n_basis"),
    (lambda: bezier_knots(10**9), "degree"),
    (lambda: basis_matrix(bezier_knots(3), 3, np.zeros(10**6)), "tau"),
    (lambda: SplineBasis(tuple(np.r_[np.zeros(3), np.linspace(0, 1, 500), np.ones(3)]), 3),
     "knots"),
    (lambda: ProfileGrid(SplineBasis.bezier(6), 1e9, 0.2), "horizon_s"),   # was 37 GiB
])
def test_absurd_sizes_are_refused_by_name(call, name):
    with pytest.raises(ValueError, match=rf"^{name}: expected at most"):
        call()


def test_profile_grid_basis_test_does_not_depend_on_the_horizon():
    """A long horizon with few steps scales the time rows of the initial conditions by
    tiny factors; the basis is not to blame (it was)."""
    grid = ProfileGrid(SplineBasis.bezier(6), 1e6, 10.0)
    assert grid.n_steps == 100_000
    with pytest.raises(ValueError, match=r"^basis: the first three"):
        ProfileGrid(SplineBasis((-2.0, -2.0, -1.0, -1.0, 0.0, 0.0, 1.0), 2), 1e6, 10.0)


def test_profile_grid_sample_names_shapes():
    grid = ProfileGrid(SplineBasis.bezier(6), 20.0, 0.2)
    ic = np.zeros((3, 3))
    with pytest.raises(ValueError, match=r"^free: expected shape \(\.\.\., 4, 3\)"):
        grid.sample([0, 0, 0], ic, np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"^initial: expected"):
        grid.sample([0, 0, 0], "abc", np.zeros((4, 3)))
    with pytest.raises(ValueError, match=r"^position0_m: expected"):
        grid.sample([0, 0], ic, np.zeros((4, 3)))
    with pytest.raises(ValueError, match=r"^free: expected batch shapes that broadcast"):
        grid.sample(np.zeros((2, 3)), np.zeros((2, 3, 3)), np.zeros((5, 4, 3)))
    with pytest.raises(ValueError, match=r"^free: expected"):
        grid.control_points(ic, np.zeros(4))
    out = grid.sample([0, 0, 0], ic, np.full((4, 3), np.nan))   # NaN coefficients: sampled
    assert np.isnan(out.position_m[-1]).all()


# --------------------------------------------------------------------------------------------
# simulate and the scenario functions

def test_simulate_checks_its_arguments_before_flying():
    sc = load_scenario("crossing")
    with pytest.raises(ValueError, match=r"^planner_config: expected a PlannerConfig"):
        simulate(sc, planner_config={})
    with pytest.raises(ValueError, match=r"^planner_config: expected a PlannerConfig"):
        simulate(sc, planner_config="x")
    with pytest.raises(ValueError, match=r"^gains: expected a TrackingGains"):
        simulate(sc, gains="x")
    with pytest.raises(ValueError, match=r"^progress: expected a callable"):
        simulate(sc, progress="x")


def test_scenario_functions_name_a_wrong_argument_type():
    for bad in ("paper-a", None):
        with pytest.raises(ValueError, match=r"^scenario: expected a Scenario"):
            scenario_warnings(bad)
    for bad in (None, 5, b"crossing", load_scenario("crossing")):
        with pytest.raises(ValueError, match=r"^path_or_name: expected a file path"):
            load_scenario(bad)


def test_all_finite_is_exact_for_small_and_large_arrays():
    """No NaN or infinity missed, no finite value refused (the largest ones too), whether
    tested in Python (a few values) or by NumPy."""
    from splinecas._checks import all_finite

    big = np.full((501, 3), 1e308)
    assert all_finite(big) and all_finite(big[:2])
    for bad in (np.nan, np.inf, -np.inf):
        arr = np.zeros((501, 3))
        arr[250, 1] = bad
        assert not all_finite(arr)
        assert not all_finite(arr[249:252])
    assert all_finite(np.arange(40))  # (integers are finite)


def test_only_the_packages_own_references_skip_the_sample_check():
    """A subclass of a built-in reference is checked like any other user reference."""

    class Broken(LineReference):
        def sample(self, t_s):
            pos, vel, acc = super().sample(t_s)
            return pos * np.nan, vel, acc

    line = LineReference([0, 0, 1000], 0.3, 30.0)
    t = np.linspace(0.0, 100.0, 501)
    assert line._samples_by_construction()
    assert not Broken([0, 0, 1000], 0.3, 30.0)._samples_by_construction()
    with pytest.raises(ValueError, match=r"reference: Broken.sample: expected finite pos_m"):
        Broken([0, 0, 1000], 0.3, 30.0).checked_sample(t)


def test_simulate_names_a_keep_plans_that_is_not_a_boolean():
    from splinecas import load_scenario, simulate

    with pytest.raises(ValueError, match=r"^keep_plans: expected True or False, got 'no'"):
        simulate(load_scenario("paper-b"), keep_plans="no")
