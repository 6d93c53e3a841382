"""The world model against independent oracles: closed-form arcs, solve_ivp, sample statistics,
the Dryden spectra and variances in closed form, and closed-loop runs that check what the
planner was told against what really happened."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate
import scipy.signal
import scipy.stats

from splinecas.metrics import (
    compute_metrics,
    read_obstacles_csv,
    read_trajectory_csv,
    write_run_files,
)
from splinecas.scenario import parse_scenario
from splinecas.simulation import simulate
from splinecas.world.motion import IntruderMotion, Manoeuvre, RecordedTrack
from splinecas.world.prediction import PredictionSettings
from splinecas.world.surveillance import Surveillance, SurveillanceSettings
from splinecas.world.tracking import Tracker, TrackerSettings, transition
from splinecas.world.wind import (
    FT,
    KNOT,
    DrydenTurbulence,
    WindField,
    WindSettings,
    dryden_parameters,
    dryden_psd,
    stationary_covariance,
)

G = 9.81

# --------------------------------------------------------------------------------- motion


def test_the_loop_remembers_a_manoeuvring_truth_without_sharing_it():
    # the closed loop asks a manoeuvring intruder's state at the same times more than once and
    # remembers the answers: they are the motion's own, and a caller that writes into what it
    # got cannot change what the next caller gets
    from splinecas.simulation import _motion_state_at

    motion = IntruderMotion((0.0, 0.0, 1000.0), (20.0, 0.0, 0.0),
                            (Manoeuvre(5.0, 30.0, turn_rate_rad_s=math.radians(3.0)),))
    state_at = _motion_state_at(motion, remember=2)
    times = [12.0, 13.0, 12.0, 14.0, 15.0, 12.0]
    for t in times:
        p, v = state_at(t)
        p_true, v_true = motion.state_at(t)
        assert np.array_equal(p, p_true) and np.array_equal(v, v_true)
        p += 1e3  # (a caller's own copy)
        v[:] = 0.0


def test_a_turn_is_a_circular_arc_of_radius_speed_over_rate():
    s, w = 25.0, math.radians(3.0)
    motion = IntruderMotion((100.0, 200.0, 1000.0), (0.0, s, 0.0),
                            (Manoeuvre(10.0, 60.0, turn_rate_rad_s=w),))
    # straight until 10 s, then counter-clockwise about the centre to the left of +y (-x)
    start = np.array([100.0, 200.0 + 10.0 * s, 1000.0])
    radius = s / w
    centre = start + np.array([-radius, 0.0, 0.0])
    t = np.linspace(10.0, 70.0, 61)
    p = motion.position_at(t)
    assert np.allclose(np.linalg.norm(p[:, :2] - centre[:2], axis=1), radius, atol=1e-8)
    angle = np.unwrap(np.arctan2(p[:, 1] - centre[1], p[:, 0] - centre[0]))
    assert np.allclose(angle - angle[0], w * (t - 10.0), atol=1e-10)
    # after the turn: straight at heading 90 + 180 deg = 270 deg
    v_after = motion.velocity_at(80.0)
    assert np.allclose(v_after, [s * math.cos(math.radians(270)), s * math.sin(math.radians(270)),
                                 0.0], atol=1e-9)
    assert np.allclose(motion.position_at(80.0), motion.position_at(70.0) + 10.0 * v_after)


def test_overlapping_segments_add_and_match_solve_ivp():
    segments = (Manoeuvre(5.0, 30.0, turn_rate_rad_s=math.radians(4.0)),
                Manoeuvre(15.0, 10.0, climb_mps=3.0),
                Manoeuvre(20.0, 20.0, accel_mps2=-0.4, turn_rate_rad_s=math.radians(-1.5)))
    motion = IntruderMotion((0.0, 0.0, 500.0), (20.0, 5.0, -1.0), segments)

    def active(t, m):
        return m.start_s <= t < m.end_s

    def rhs(t, y):
        _, _, _, s, h = y
        w = sum(m.turn_rate_rad_s for m in segments if active(t, m))
        a = sum(m.accel_mps2 for m in segments if active(t, m))
        vz = -1.0 + sum(m.climb_mps for m in segments if active(t, m))
        return [s * math.cos(h), s * math.sin(h), vz, a, w]

    t_eval = np.linspace(0.0, 60.0, 241)
    sol = scipy.integrate.solve_ivp(rhs, (0.0, 60.0), [0, 0, 500, math.hypot(20, 5),
                                                      math.atan2(5, 20)],
                                    t_eval=t_eval, rtol=1e-11, atol=1e-9, max_step=0.05)
    p = motion.position_at(t_eval)
    assert np.max(np.abs(p - sol.y[:3].T)) < 1e-4
    v = motion.velocity_at(t_eval)
    assert np.allclose(np.hypot(v[:, 0], v[:, 1]), sol.y[3], atol=1e-8)
    # the one-time state the closed loop reads, against the same integration
    for k in range(0, t_eval.size, 7):
        pos_k, vel_k = motion.state_at(float(t_eval[k]))
        assert pos_k.shape == vel_k.shape == (3,)
        assert np.max(np.abs(pos_k - sol.y[:3, k])) < 1e-4
        assert math.hypot(vel_k[0], vel_k[1]) == pytest.approx(sol.y[3, k], rel=1e-5, abs=1e-8)
    # before t = 0: straight back at the initial velocity
    np.testing.assert_allclose(motion.state_at(-3.0)[0], [-60.0, -15.0, 503.0], atol=1e-9)


def test_velocity_is_the_derivative_of_position():
    motion = IntruderMotion((0, 0, 0), (10, 0, 0),
                            (Manoeuvre(2, 8, turn_rate_rad_s=0.1, accel_mps2=0.5),))
    t = np.linspace(0.5, 20, 40)
    h = 1e-5
    fd = (motion.position_at(t + h) - motion.position_at(t - h)) / (2 * h)
    assert np.allclose(fd, motion.velocity_at(t), atol=1e-5)


def test_negative_speed_is_refused():
    with pytest.raises(ValueError, match="horizontal speed"):
        IntruderMotion((0, 0, 0), (5, 0, 0), (Manoeuvre(0, 10, accel_mps2=-1.0),))


def test_recorded_track_interpolates_and_extrapolates_straight():
    t = np.array([0.0, 10.0, 30.0])
    p = np.array([[0, 0, 100], [100, 0, 100], [100, 200, 120]], dtype=float)
    track = RecordedTrack(t, p)
    assert np.allclose(track.position_at(5.0), [50, 0, 100])
    assert np.allclose(track.position_at(20.0), [100, 100, 110])
    assert np.allclose(track.position_at(-4.0), [-40, 0, 100])          # first segment's v
    assert np.allclose(track.position_at(40.0), [100, 300, 130])        # last segment's v
    assert np.allclose(track.velocity_at([1.0, 15.0, 99.0]),
                       [[10, 0, 0], [0, 10, 1], [0, 10, 1]])


# ---------------------------------------------------------------------------- surveillance

def _straight(t):
    return np.array([1000.0 - 20.0 * t, 50.0, 1000.0]), np.array([-20.0, 0.0, 0.0])


def _observer_at_origin(t):
    return np.array([0.0, 0.0, 1000.0]), np.zeros(3)


def test_reports_carry_latency_and_errors_of_the_given_sigmas():
    settings = SurveillanceSettings(update_s=0.5, position_sigma_m=15.0, altitude_sigma_m=10.0,
                                    velocity_sigma_mps=1.5, latency_s=0.7)
    stream = Surveillance(settings, np.random.default_rng(4))
    reports = stream.reports(2000.0, _straight, _observer_at_origin)
    assert len(reports) == 4001
    arrival = np.array([r.arrival_s for r in reports])
    measured = np.array([r.measured_s for r in reports])
    assert np.allclose(np.diff(arrival), 0.5) and np.allclose(arrival - measured, 0.7)
    err = np.array([np.concatenate([r.position_m, r.velocity_mps])
                    - np.concatenate(_straight(r.measured_s)) for r in reports])
    assert np.allclose(err.mean(axis=0), 0.0, atol=4 * np.array([15, 15, 10, 1.5, 1.5, 1.5])
                       / math.sqrt(len(reports)))
    assert np.allclose(err.std(axis=0), [15, 15, 10, 1.5, 1.5, 1.5], rtol=0.06)
    assert abs(np.corrcoef(err[:, 0], err[:, 1])[0, 1]) < 0.06      # independent axes


def test_dropouts_range_and_appearance():
    settings = SurveillanceSettings(update_s=1.0, dropout_probability=0.3, range_m=600.0)
    stream = Surveillance(settings, np.random.default_rng(9), appears_s=5.0)
    reports = stream.reports(100.0, _straight, _observer_at_origin)
    times = np.array([r.measured_s for r in reports])
    assert times.min() >= 5.0
    distance = np.array([np.linalg.norm(_straight(t)[0] - _observer_at_origin(t)[0])
                         for t in times])
    assert distance.max() <= 600.0
    # within range (|1000 - 20 t| <= 598 m: t in [20.1, 79.9]) about 70 % arrive
    inside = [t for t in range(5, 101) if np.hypot(1000 - 20 * t, 50) <= 600]
    assert 0.55 < len(reports) / len(inside) < 0.85


def test_a_stream_is_reproducible_and_its_errors_do_not_depend_on_the_observer():
    settings = SurveillanceSettings(position_sigma_m=15.0, range_m=700.0)

    def run(observer):
        stream = Surveillance(settings, np.random.default_rng(12))
        out = []
        for t in np.arange(0.0, 60.0, 3.0):         # in chunks, as the closed loop asks
            out += stream.reports(float(t), _straight, observer)
        return {r.arrival_s: r.position_m - _straight(r.measured_s)[0] for r in out}

    near = run(_observer_at_origin)
    far = run(lambda t: (np.array([-300.0, 0.0, 1000.0]), np.zeros(3)))
    assert run(_observer_at_origin).keys() == near.keys()
    common = near.keys() & far.keys()
    assert common and near.keys() != far.keys()
    for key in common:
        assert np.array_equal(near[key], far[key])


# ------------------------------------------------------------------------------- tracking

def test_tracker_is_exact_on_perfect_reports_and_filters_noisy_ones():
    perfect = Tracker(SurveillanceSettings(), TrackerSettings.constant_velocity())
    imm = Tracker(SurveillanceSettings())
    stream = Surveillance(SurveillanceSettings(), np.random.default_rng(0))
    for r in stream.reports(20.0, _straight, _observer_at_origin):
        perfect.update(r)
        imm.update(r)
    est = perfect.estimate(25.0)
    assert np.allclose(est.position_m, _straight(25.0)[0], atol=1e-2)
    assert np.allclose(est.velocity_mps, _straight(25.0)[1], atol=1e-3)
    # the bank keeps a little weight on the turns: 5.5 s ahead that moves the mean by cm
    est = imm.estimate(25.0)
    assert np.allclose(est.position_m, _straight(25.0)[0], atol=0.5)
    assert est.mode_probabilities[0] > 0.9

    settings = SurveillanceSettings(position_sigma_m=30.0, altitude_sigma_m=20.0,
                                    velocity_sigma_mps=3.0, latency_s=0.5)
    errors = []
    for seed in range(40):
        tracker = Tracker(settings, TrackerSettings.constant_velocity(accel_psd_m2ps3=0.01))
        stream = Surveillance(settings, np.random.default_rng(seed))
        for r in stream.reports(30.0, _straight, _observer_at_origin):
            tracker.update(r)
        est = tracker.estimate(30.0)
        errors.append(est.position_m - _straight(30.0)[0])
    rms = np.sqrt(np.mean(np.square(errors), axis=0))
    assert rms[0] < 0.5 * 30.0 and rms[1] < 0.5 * 30.0      # far better than one report
    assert Tracker(settings).estimate(1.0) is None                # nothing before a report


def _turning(t):
    """A target flying a 3 deg/s left turn from t = 10 s (25 m/s), in closed form."""
    t = np.asarray(t, dtype=float)
    w, v = math.radians(3.0), 25.0
    s = np.clip(t - 10.0, 0.0, None)
    x = np.where(t < 10.0, v * t, 10.0 * v + v * np.sin(w * s) / w)
    y = np.where(t < 10.0, 0.0, v * (1.0 - np.cos(w * s)) / w)
    pos = np.stack([x, y, np.full_like(x, 1000.0)], -1)
    vel = np.stack([v * np.cos(w * s), v * np.sin(w * s), 0.0 * x], -1)
    return pos, vel


def test_imm_tracker_finds_the_turn_and_predicts_along_it():
    settings = SurveillanceSettings(position_sigma_m=15.0, altitude_sigma_m=10.0,
                                    velocity_sigma_mps=1.5, latency_s=0.5)
    rate_err, imm_err, cv_err = [], [], []
    for seed in range(20):
        imm = Tracker(settings)
        cv = Tracker(settings, TrackerSettings.constant_velocity())
        stream = Surveillance(settings, np.random.default_rng(seed))
        for r in stream.reports(30.0, _turning, _observer_at_origin):
            imm.update(r)
            cv.update(r)
        est = imm.estimate(30.0)
        rate_err.append(math.degrees(est.turn_rate_rps) - 3.0)
        assert est.mode_probabilities.shape == (5,)
        assert est.mode_probabilities.sum() == pytest.approx(1.0)
        truth = _turning(30.0)[0]
        imm_err.append(np.linalg.norm(est.position_m - truth))
        cv_err.append(np.linalg.norm(cv.estimate(30.0).position_m - truth))
    assert abs(np.median(rate_err)) < 1.0          # 3 deg/s found to within 1 deg/s
    assert np.median(imm_err) < np.median(cv_err)  # the CV filter lags the turn
    # on a straight target the bank stays on the constant-velocity model
    imm = Tracker(settings)
    stream = Surveillance(settings, np.random.default_rng(1))
    for r in stream.reports(30.0, _straight, _observer_at_origin):
        imm.update(r)
    assert abs(math.degrees(imm.estimate(30.0).turn_rate_rps)) < 1.0


def test_process_noise_matches_filterpy():
    from filterpy.common import Q_continuous_white_noise

    from splinecas.world.tracking import white_noise_q

    for dt, psd in ((0.3, 1.0), (2.0, 0.05)):
        np.testing.assert_allclose(
            white_noise_q(dt, psd),
            Q_continuous_white_noise(dim=2, dt=dt, spectral_density=psd, block_size=3,
                                     order_by_dim=False), rtol=1e-14, atol=1e-15)


def _filterpy_bank(settings, tracker_settings, z0):
    """filterpy's IMMEstimator (or a lone KalmanFilter) over the same bank: the oracle."""
    from filterpy.kalman import IMMEstimator, KalmanFilter

    r = np.diag(np.maximum(settings.sigmas, 1e-3) ** 2)
    filters = []
    for _ in tracker_settings.turn_rates_deg_s:
        kf = KalmanFilter(dim_x=6, dim_z=6)
        kf.x, kf.P, kf.H, kf.R = z0.copy(), r.copy(), np.eye(6), r.copy()
        filters.append(kf)
    m = len(filters)
    if m == 1:
        return filters, filters[0]
    stay = tracker_settings.stay_probability
    markov = np.full((m, m), (1.0 - stay) / (m - 1))
    np.fill_diagonal(markov, stay)
    return filters, IMMEstimator(filters, np.full(m, 1.0 / m), markov)


@pytest.mark.parametrize("bank", ["imm", "cv"])
def test_tracker_equals_filterpys_imm(bank):
    """The stacked bank gives filterpy's IMMEstimator / KalmanFilter numbers on a turning
    target with noisy, delayed reports and dropouts."""
    from splinecas.world.tracking import white_noise_q

    settings = SurveillanceSettings(position_sigma_m=15.0, altitude_sigma_m=10.0,
                                    velocity_sigma_mps=1.5, latency_s=0.5,
                                    dropout_probability=0.2)
    ts = TrackerSettings() if bank == "imm" else TrackerSettings.constant_velocity()
    tracker = Tracker(settings, ts)
    rates = np.radians(ts.turn_rates_deg_s)
    stream = Surveillance(settings, np.random.default_rng(4))
    filters = estimator = None
    last = None
    checked = 0
    for r in stream.reports(40.0, _turning, _observer_at_origin):
        z = np.concatenate([r.position_m, r.velocity_mps])
        tracker.update(r)
        if estimator is None:
            filters, estimator = _filterpy_bank(settings, ts, z)
        else:
            dt = r.measured_s - last
            for kf, w in zip(filters, rates, strict=True):
                kf.F, kf.Q = transition(dt, float(w)), white_noise_q(dt, ts.accel_psd_m2ps3)
            estimator.predict()
            estimator.update(z)
        last = r.measured_s
        t = r.measured_s + 0.7
        est = tracker.estimate(t)
        xs = [transition(0.7, float(w)) @ kf.x for kf, w in zip(filters, rates, strict=True)]
        mu = np.ones(1) if len(filters) == 1 else estimator.mu
        x = mu @ np.array(xs)
        np.testing.assert_allclose(np.r_[est.position_m, est.velocity_mps], x,
                                   rtol=1e-9, atol=1e-7)
        np.testing.assert_allclose(est.mode_probabilities, mu, rtol=1e-7, atol=1e-10)
        checked += 1
    assert checked > 25
    p = np.zeros((6, 6))
    q = white_noise_q(0.7, ts.accel_psd_m2ps3)
    for m_i, x_i, kf, w in zip(mu, xs, filters, rates, strict=True):
        f = transition(0.7, float(w))
        p += m_i * (f @ kf.P @ f.T + q + np.outer(x_i - x, x_i - x))
    np.testing.assert_allclose(est.covariance, p, rtol=1e-8, atol=1e-8)


def test_a_report_far_from_every_model_leaves_finite_weights():
    """Every model's likelihood underflows (a 1000 km jump): the weights, re-normalised in
    the log domain, stay finite and sum to one (exp-then-normalise would divide 0 by 0)."""
    import dataclasses

    tracker = Tracker(SurveillanceSettings())
    stream = Surveillance(SurveillanceSettings(), np.random.default_rng(0))
    reports = list(stream.reports(10.0, _straight, _observer_at_origin))
    for r in reports:
        tracker.update(r)
    jump = dataclasses.replace(reports[-1], measured_s=reports[-1].measured_s + 1.0,
                               position_m=reports[-1].position_m + 1e6)
    tracker.update(jump)
    est = tracker.estimate(jump.measured_s)
    assert np.all(np.isfinite(est.mode_probabilities))
    assert est.mode_probabilities.sum() == pytest.approx(1.0)
    assert np.all(np.isfinite(est.position_m)) and np.all(np.isfinite(est.covariance))


def test_turn_transition_is_the_exact_arc():
    w, dt = math.radians(6.0), 7.0
    x0 = np.array([10.0, -5.0, 900.0, 20.0, 10.0, 1.5])
    t = np.linspace(0.0, dt, 2)
    sol = scipy.integrate.solve_ivp(
        lambda _t, y: [y[3], y[4], y[5], -w * y[4], w * y[3], 0.0], (0.0, dt), x0,
        t_eval=t, rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(transition(dt, w) @ x0, sol.y[:, -1], rtol=1e-8, atol=1e-6)
    np.testing.assert_allclose(transition(dt, 0.0) @ x0,
                               np.r_[x0[:3] + dt * x0[3:], x0[3:]], atol=1e-12)


def test_a_track_without_reports_is_dropped_after_coasting():
    tracker = Tracker(SurveillanceSettings(), TrackerSettings(coast_s=5.0))
    stream = Surveillance(SurveillanceSettings(), np.random.default_rng(0))
    for r in stream.reports(3.0, _straight, _observer_at_origin):
        tracker.update(r)
    assert tracker.estimate(7.9) is not None and tracker.estimate(8.1) is None


# ----------------------------------------------------------------------------------- wind

def test_dryden_parameters_follow_mil_hdbk_1797():
    # low altitude (500 ft), light: W20 = 15 kt, sigma_w = 0.1 W20
    sigma, scale = dryden_parameters("light", 500 * FT)
    sw = 0.1 * 15 * KNOT
    assert sigma[2] == pytest.approx(sw)
    assert sigma[0] == pytest.approx(sw / (0.177 + 0.000823 * 500) ** 0.4)
    assert scale[0] == pytest.approx(500 / (0.177 + 0.000823 * 500) ** 1.2 * FT)
    assert scale[1] == pytest.approx(scale[0] / 2) and scale[2] == pytest.approx(250 * FT)
    # high altitude: isotropic, L_u = 2 L_v = 1750 ft; severity ordered
    levels = [dryden_parameters(level, 3000.0) for level in ("light", "moderate", "severe")]
    for sig, sc in levels:
        assert np.allclose(sig, sig[0]) and np.allclose(sc, [1750 * FT, 875 * FT, 875 * FT])
    assert levels[0][0][0] < levels[1][0][0] < levels[2][0][0]
    # continuous across the 1000-2000 ft blend
    lo = dryden_parameters("moderate", 1000 * FT - 1e-6)
    hi = dryden_parameters("moderate", 1000 * FT + 1e-6)
    assert np.allclose(lo[0], hi[0], rtol=1e-5) and np.allclose(lo[1], hi[1], rtol=1e-5)
    assert not np.any(dryden_parameters("none", 1000.0)[0])


@pytest.mark.parametrize("axis", [0, 1])
def test_forming_filters_have_the_dryden_spectrum_and_variance(axis):
    turb = DrydenTurbulence("moderate", 300.0, 30.0, 0.2)
    ss = turb.filters[axis]
    sigma, scale = turb.sigma_mps[axis], turb.scale_m[axis]
    # |H(j w)|^2 = Phi(w) (closed form)
    omega = np.logspace(-3, 1, 40)
    a, b, c = np.asarray(ss.A), np.asarray(ss.B), np.asarray(ss.C)
    h = np.array([(c @ np.linalg.solve(1j * w * np.eye(a.shape[0]) - a, b))[0, 0]
                  for w in omega])
    assert np.allclose(np.abs(h) ** 2, dryden_psd(omega, sigma, scale, 30.0, axis == 0),
                       rtol=1e-8)
    # stationary variance from the Lyapunov equation = sigma^2 (int_0^inf Phi = sigma^2)
    c = np.asarray(ss.C).reshape(-1)
    assert float(c @ stationary_covariance(ss, math.pi) @ c) == pytest.approx(sigma**2,
                                                                               rel=1e-9)
    integral, _ = scipy.integrate.quad(
        lambda w: float(dryden_psd(w, sigma, scale, 30.0, axis == 0)), 0, np.inf, limit=400)
    assert integral == pytest.approx(sigma**2, rel=1e-6)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_forming_filters_are_scipys_realisation(axis):
    # the canonical form written out equals scipy.signal's own (same A, B, C; D = 0)
    turb = DrydenTurbulence("moderate", 300.0, 30.0, 0.2)
    sigma, scale = float(turb.sigma_mps[axis]), float(turb.scale_m[axis])
    tau = scale / 30.0
    gain = sigma * math.sqrt(2.0 * scale / (math.pi * 30.0))
    if axis == 0:
        tf = scipy.signal.TransferFunction([gain], [tau, 1.0])
    else:
        tf = scipy.signal.TransferFunction([gain * 2.0 * math.sqrt(3.0) * tau, gain],
                                           [4.0 * tau**2, 4.0 * tau, 1.0])
    ref = tf.to_ss()
    ss = turb.filters[axis]
    for mine, theirs in ((ss.A, ref.A), (ss.B, ref.B), (ss.C, ref.C)):
        assert np.array_equal(mine, theirs)
    assert not np.any(ref.D)


def test_sampled_gusts_have_the_closed_form_variance_correlation_and_spectrum():
    dt, v = 0.2, 30.0
    turb = DrydenTurbulence("moderate", 300.0, v, dt)
    g = np.concatenate([turb.sample(20000, np.random.default_rng(s)) for s in range(6)])
    sigma, scale = turb.sigma_mps, turb.scale_m
    assert np.allclose(g.std(axis=0), sigma, rtol=0.06)
    # u: exponential autocorrelation exp(-V tau / L_u) at every lag (exact discretisation)
    x = g[:, 0] - g[:, 0].mean()
    for lag in (1, 10, 50):
        rho = float(np.mean(x[:-lag] * x[lag:]) / np.mean(x * x))
        assert rho == pytest.approx(math.exp(-v * lag * dt / scale[0]), abs=0.04)
    # v: Welch spectrum against the closed form at frequencies well below Nyquist
    f, p = scipy.signal.welch(g[:, 1], fs=1 / dt, nperseg=2048)
    band = (f > 0.01) & (f < 0.3)
    theory = dryden_psd(2 * np.pi * f[band], sigma[1], scale[1], v, False)
    ratio = (p[band] / (2 * np.pi)) / theory
    assert 0.8 < float(np.median(ratio)) < 1.2


def test_wind_field_turns_gusts_with_the_heading_and_adds_the_steady_wind():
    settings = WindSettings((5.0, -3.0, 0.0), "light", 1)
    field = WindField(settings, 1000.0, 30.0, 0.2, 50, np.random.default_rng(3))
    east = field.at(0, np.zeros(10))
    north = field.at(0, np.full(10, math.pi / 2))
    g = field.gusts_body_mps[:10]
    assert np.allclose(east, np.array([5, -3, 0]) + g)
    assert np.allclose(north, np.array([5, -3, 0]) + np.column_stack([-g[:, 1], g[:, 0],
                                                                      g[:, 2]]))
    calm = WindField(None, 1000.0, 30.0, 0.2, 50, np.random.default_rng(3))
    assert calm.calm and not np.any(calm.at(0, np.zeros(5)))


# ---------------------------------------------------------------------- closed-loop world

def _scenario(**extra):
    data = {"format": 1, "name": "world", "duration_s": 120, "aircraft": "aerosonde",
            "ownship": {"position_m": [0, 0, 1000], "speed_mps": 30, "heading_deg": 0},
            "reference": {"kind": "line", "start_m": [0, 0, 1000], "heading_deg": 0,
                          "speed_mps": 30},
            "planner": {"replan_s": 2}}
    data.update(extra)
    return parse_scenario(data, "world.yaml")


TURNER = {"id": "turner", "center_m": [4000, 700, 1000], "speed_mps": 25, "heading_deg": 180,
          "radius_m": 150, "manoeuvres": [{"start_s": 30, "duration_s": 15,
                                           "turn_rate_deg_s": 3}]}


def test_the_planner_is_told_the_current_state_not_the_manoeuvre():
    scenario = _scenario(obstacles=[TURNER])
    result = simulate(scenario, keep_plans=False)
    motion = scenario.obstacle_motions()[0]
    assert len(result.reported.told) == len(result.replans)
    for record, told in zip(result.replans, result.reported.told, strict=True):
        t = record.t_s
        assert np.allclose(told.centers_at([t])[0, 0], motion.position_at(t), atol=1e-6)
        assert np.allclose(told.velocities_mps[0], motion.velocity_at(t), atol=1e-9)
    # the separation is measured on the truth, independently here from the manoeuvre
    truth = motion.position_at(result.t_s)
    assert np.allclose(result.obstacle_positions_m[0], truth)
    d = np.linalg.norm(result.position_m - truth, axis=1)
    m = compute_metrics(result)["obstacles"][0]
    assert d.min() - 1.0 <= m["min_distance_m"] <= d.min() + 1e-3
    # the straight-line prediction at t = 0 would have put it 500 m or more elsewhere
    straight = np.asarray(TURNER["center_m"]) + np.outer(result.t_s, [-25, 0, 0])
    assert np.linalg.norm(straight[-1] - truth[-1]) > 500.0


def test_with_surveillance_the_planner_gets_the_track_and_reports_are_kept():
    scenario = _scenario(obstacles=[dict(TURNER, manoeuvres=None) | {"id": "i1"}],
                         surveillance={"update_s": 1.0, "position_sigma_m": 30,
                                       "altitude_sigma_m": 10, "velocity_sigma_mps": 2,
                                       "latency_s": 0.5, "seed": 5})
    result = simulate(scenario, keep_plans=False)
    rep = result.reported.reports["i1"]
    assert np.allclose(rep["arrival_s"] - rep["measured_s"], 0.5)
    truth = scenario.obstacle_motions()[0].position_at(rep["measured_s"])
    err = rep["position_m"] - truth
    assert 15.0 < float(np.std(err[:, 0])) < 45.0
    told_err = [np.linalg.norm(told.centers_at([r.t_s])[0, 0]
                               - scenario.obstacle_motions()[0].position_at(r.t_s))
                for r, told in zip(result.replans, result.reported.told, strict=True)
                if len(told)]
    assert 0.0 < float(np.median(told_err)) < 40.0           # a track, not the truth
    again = simulate(scenario, keep_plans=False)              # seeded: the same run
    assert np.array_equal(again.state, result.state)


def test_old_world_files_mean_what_they_meant():
    data = {"id": "i1", "center_m": [3000, 10, 1000], "velocity_mps": [-18, 0, 0],
            "radius_m": 150}
    scenario = _scenario(obstacles=[data])
    assert scenario.surveillance is None and scenario.wind is None and not scenario.motions
    result = simulate(scenario, keep_plans=False)
    assert np.array_equal(result.obstacle_positions_m[0],
                          scenario.obstacles[0].center_at(result.t_s))
    assert not np.any(result.wind_mps)
    for told in result.reported.told:           # the scenario's own obstacle, unchanged
        assert told.obstacles() == scenario.obstacles


def test_equipped_traffic_keeps_its_zone_and_writes_its_files(tmp_path):
    scenario = _scenario(duration_s=140, traffic=[{
        "id": "uav2", "start": {"position_m": [4200, 60, 1000], "speed_mps": 30,
                                "heading_deg": 180},
        "reference": {"kind": "line", "start_m": [4200, 60, 1000], "heading_deg": 180,
                      "speed_mps": 30},
        "radius_m": 150}])
    result = simulate(scenario, keep_plans=False)
    (tr,) = result.traffic
    d = np.linalg.norm(result.position_m - tr.position_m, axis=1)
    assert d.min() > 150.0
    assert tr.replans[0].reason == "initial"
    # it replans as the ownship does: every replan_s near the other, at least every
    # quiet_max_age_s when nothing is near its plan
    gaps = np.diff([r.t_s for r in tr.replans] + [result.t_s[-1]])
    assert gaps.max() <= PredictionSettings().quiet_max_age_s + 1e-9
    # each aircraft deviated (both avoid), and each was told of the other
    assert np.abs(result.position_m[:, 1]).max() > 20
    assert np.abs(tr.position_m[:, 1] - 60).max() > 20
    assert all("uav2" in told.ids for told in result.reported.told)
    assert all("ownship" in told.ids for told in tr.reported.told)
    files = {p.name for p in write_run_files(result, tmp_path)}
    assert {"metrics.json", "trajectory.csv", "obstacles.csv", "trajectory-uav2.csv"} <= files
    other = read_trajectory_csv(tmp_path / "trajectory-uav2.csv")
    assert np.allclose(other["x_m"], tr.position_m[:, 0], atol=1e-6)
    truth = read_obstacles_csv(tmp_path / "obstacles.csv")["uav2"]
    assert np.allclose(truth["y_m"], tr.position_m[:, 1], atol=1e-6)
    metrics = compute_metrics(result)
    assert [o["id"] for o in metrics["obstacles"]] == ["uav2"]
    assert metrics["obstacles"][0]["min_distance_m"] == pytest.approx(d.min(), abs=1.0)


def test_turbulent_log_is_physically_consistent(tmp_path):
    """Logged bank, load factor, airspeed and wind re-integrated (solve_ivp) give the track."""
    scenario = _scenario(duration_s=40, wind={"velocity_mps": [4, -3, 0],
                                              "turbulence": "moderate", "seed": 2})
    result = simulate(scenario, keep_plans=False)
    write_run_files(result, tmp_path)
    log = read_trajectory_csv(tmp_path / "trajectory.csv")
    wind = np.column_stack([log["wind_x_mps"], log["wind_y_mps"], log["wind_z_mps"]])
    assert np.std(wind[:, 2]) > 0.3                 # gusts really are there
    t = log["t_s"]
    pos = np.column_stack([log["x_m"], log["y_m"], log["z_m"]])
    worst = 0.0
    for k in range(0, len(t) - 1):
        phi, n = math.radians(log["bank_deg"][k]), log["load_factor"][k]
        v0, v1 = log["speed_mps"][k], log["speed_mps"][k + 1]
        dt = t[k + 1] - t[k]

        def rhs(s, y, k=k, phi=phi, n=n, v0=v0, v1=v1, dt=dt):
            v = v0 + (v1 - v0) * s / dt
            g, c = y[3], y[4]
            return [v * math.cos(g) * math.cos(c) + wind[k, 0],
                    v * math.cos(g) * math.sin(c) + wind[k, 1], v * math.sin(g) + wind[k, 2],
                    G / v * (n * math.cos(phi) - math.cos(g)),
                    G / v * n * math.sin(phi) / math.cos(g)]
        y0 = [*pos[k], math.radians(log["flight_path_deg"][k]),
              math.radians(log["heading_deg"][k])]
        sol = scipy.integrate.solve_ivp(rhs, (0.0, dt), y0, rtol=1e-9, atol=1e-9)
        worst = max(worst, float(np.linalg.norm(sol.y[:3, -1] - pos[k + 1])))
    assert worst < 0.02, f"one step of the log is not reproduced: {worst:.4f} m"


def test_steady_wind_reference_is_a_ground_speed():
    scenario = _scenario(duration_s=60, wind={"velocity_mps": [-2.5, 1.0, 0]})
    result = simulate(scenario, keep_plans=False)
    ground = result.velocity_mps
    assert np.allclose(ground[-50:], [30.0, 0.0, 0.0], atol=0.05)   # 30 m/s over the ground
    air = math.hypot(30.0 + 2.5, 1.0)                                # into the wind
    assert np.allclose(result.speed_mps[-50:], air, atol=0.05)
    # the start has no crab angle: the crosswind drifts it a few metres, then it is corrected
    assert np.abs(result.position_m[:, 1]).max() < 15.0
    assert abs(result.position_m[-1, 1]) < 1.5


def test_a_reference_the_wind_puts_beyond_the_aircraft_is_warned_of_not_rejected():
    from splinecas.scenario import ScenarioWarning, scenario_warnings

    assert scenario_warnings(_scenario()) == []
    assert scenario_warnings(_scenario(wind={"velocity_mps": [-2.5, 1, 0]})) == []
    (head,) = scenario_warnings(_scenario(wind={"velocity_mps": [-6, 0, 0]}))
    assert isinstance(head, ScenarioWarning) and head.key_path == "reference.speed_mps"
    assert "airspeed of 36 m/s" in head.message and "fall behind" in head.message
    (tail,) = scenario_warnings(_scenario(wind={"velocity_mps": [12, 0, 0]}))
    assert "airspeed of 18 m/s" in tail.message and "run ahead" in tail.message
    assert str(tail).startswith("reference.speed_mps: a ground speed of 30 m/s")
    # the second edition's own example: the traffic flies its line into the wind's x part
    traffic = [{"id": "uav2", "aircraft": "aerosonde",
                "start": {"position_m": [4000, 0, 1000], "speed_mps": 30, "heading_deg": 180},
                "reference": {"kind": "line", "start_m": [4000, 0, 1000], "heading_deg": 180,
                              "speed_mps": 30}, "radius_m": 150}]
    (uav2,) = scenario_warnings(_scenario(wind={"velocity_mps": [5, -3, 0]}, traffic=traffic))
    assert uav2.key_path == "traffic[0].reference.speed_mps"
    expected = math.hypot(35, 3)
    assert f"airspeed of {expected:.6g} m/s" in uav2.message


def test_obstacles_csv_is_written_with_nothing_around_its_header_alone(tmp_path):
    from splinecas.metrics import OBSTACLE_COLUMNS, read_obstacles_csv, write_run_files

    names = [p.name for p in write_run_files(simulate(_scenario(duration_s=4)), tmp_path)]
    assert "obstacles.csv" in names
    assert (tmp_path / "obstacles.csv").read_text() == ",".join(OBSTACLE_COLUMNS) + "\n"
    assert read_obstacles_csv(tmp_path / "obstacles.csv") == {}


def test_the_wind_warning_names_the_first_part_of_the_route_in_flight_order():
    from splinecas.scenario import scenario_warnings

    route = {"kind": "waypoints", "speed_mps": 30,
             "points_m": [[0, 0, 1000], [2000, 0, 1000], [2000, 2000, 1000]]}
    (warning,) = scenario_warnings(_scenario(reference=route, wind={"velocity_mps": [0, -5, 0]}))
    assert "along the turn at points_m[1]" in warning.message   # before the next segment


def test_into_a_headwind_beyond_the_aircraft_it_flies_at_its_limit_and_falls_behind():
    """Ground speed 30 m/s into a 6 m/s headwind needs 36 m/s of air: the aircraft flies at
    most its 33 m/s (3 m/s over the ground short) and lags its timed reference."""
    result = simulate(_scenario(duration_s=90, wind={"velocity_mps": [-6, 0, 0]}),
                      keep_plans=False)
    hi = result.scenario.aircraft.limits.speed_mps[1]
    assert result.speed_mps.max() <= hi * 1.01
    lag = 30.0 * result.t_s - result.position_m[:, 0]
    assert lag[-1] > 2.5 * 90.0              # about 3 m/s behind, all the way
    assert np.all(np.diff(lag[len(lag) // 3:]) > -0.5)   # and it does not make it up
    assert np.abs(result.position_m[:, 1]).max() < 15.0  # still on the line's track


# ------------------------------------------------------------------------------ docstrings

WORLD_MODULES = ["splinecas.world.motion", "splinecas.world.surveillance",
                 "splinecas.world.tracking", "splinecas.world.wind", "splinecas.world.traffic",
                 "splinecas.scenario", "splinecas.metrics"]
WORLD_EXTRA = ["ReplanRecord", "Reported", "SimulationResult", "TrafficResult", "simulate",
               "planner_config_for"]


def _world_objects():
    import importlib
    import inspect

    for module_name in WORLD_MODULES:
        module = importlib.import_module(module_name)
        for name in module.__all__:
            obj = getattr(module, name)
            if inspect.isfunction(obj) or inspect.isclass(obj):
                yield f"{module_name}.{name}", obj
    sim = importlib.import_module("splinecas.simulation")
    for name in WORLD_EXTRA:
        yield f"splinecas.simulation.{name}", getattr(sim, name)


@pytest.mark.parametrize(("name", "obj"), sorted(_world_objects(), key=lambda item: item[0]),
                         ids=lambda v: v if isinstance(v, str) else "")
def test_world_docstrings_document_their_parameters(name, obj):
    """The core's docstring rule (tests/test_docstrings.py) over the world's modules."""
    import enum
    import inspect

    from test_docstrings import documented_parameters, signature_parameters

    assert obj.__doc__ and obj.__doc__.strip(), f"{name}: no docstring"
    if inspect.isclass(obj) and (issubclass(obj, (tuple, BaseException, enum.Enum))):
        return
    expected = signature_parameters(obj)
    documented = documented_parameters(obj.__doc__)
    if expected:
        assert documented == expected, f"{name}: documents {documented}, takes {expected}"
    else:
        assert not documented, f"{name}: documents {documented}, takes none"


def test_quiet_skips_leave_a_far_pass_as_it_was():
    # an intruder 2.5 km abeam: nothing near the plan, so the periodic replans are skipped
    # (at most quiet_max_age_s apart) and the flight is the one replanned every 2 s
    far = {"id": "far", "center_m": [3000, 2500, 1000], "speed_mps": 25, "heading_deg": 180,
           "radius_m": 150}
    scenario = _scenario(obstacles=[far])
    quiet = simulate(scenario, keep_plans=False)
    every = simulate(scenario, keep_plans=False,
                     prediction=PredictionSettings(quiet_gap_m=None))
    assert quiet.quiet_skips > 0 and every.quiet_skips == 0
    assert compute_metrics(quiet)["replans"]["skipped_quiet"] == quiet.quiet_skips
    assert len(quiet.replans) + quiet.quiet_skips == len(every.replans)
    assert np.diff([r.t_s for r in quiet.replans]).max() <= 10.0 + 1e-9
    assert np.abs(quiet.state[:, :3] - every.state[:, :3]).max() < 1e-3


def test_a_target_turning_onto_a_quiet_plan_is_avoided():
    # parallel and 1 km abeam (quiet) until it turns 90 deg at 6 deg/s at t = 30 s onto a
    # course that passes 33 m from the unavoided ownship
    turner = {"id": "t", "center_m": [3200, 1000, 1000], "speed_mps": 25, "heading_deg": 180,
              "radius_m": 150, "manoeuvres": [{"start_s": 30, "duration_s": 15,
                                               "turn_rate_deg_s": 6}]}
    scenario = _scenario(obstacles=[turner])
    truth = scenario.obstacle_motions()[0]
    t = np.arange(0.0, 120.01, 0.2)
    straight = np.stack([30.0 * t, 0.0 * t, np.full(t.size, 1000.0)], axis=1)
    assert np.linalg.norm(truth.position_at(t) - straight, axis=1).min() < 60.0
    result = simulate(scenario, keep_plans=False)
    assert result.quiet_skips > 0
    assert {r.reason for r in result.replans if 30.0 < r.t_s <= 32.0} == {"conflict"}
    gap = np.linalg.norm(result.state[:, :3] - truth.position_at(result.t_s), axis=1)
    assert gap.min() > 150.0


def test_a_settled_aircraft_still_replans_on_a_conflict():
    # exact, straight and calm: the plan check reads gaps cached per plan. An intruder at
    # 80 m/s 300 m ahead cannot be avoided, each plan is unsafe, and the check must fire at
    # each second as it does for the same intruder told through a (null) manoeuvre, which
    # takes the full prediction path
    fast = {"id": "fast", "center_m": [300, 0, 1000], "speed_mps": 80, "heading_deg": 180,
            "radius_m": 100}
    null = dict(fast, manoeuvres=[{"start_s": 500, "duration_s": 1, "turn_rate_deg_s": 0.001}])
    runs = [simulate(_scenario(obstacles=[ob], planner={"replan_s": 10}), keep_plans=False)
            for ob in (fast, null)]
    events = [[(r.t_s, r.reason) for r in run.replans if r.t_s < 20.0] for run in runs]
    assert events[0] == events[1]
    # (the replan at 4 s follows the last unsafe plan, made at 3 s: one flagged unsafe is
    # replanned at the next check whatever the prediction says)
    assert [t for t, why in events[0] if why == "conflict"] == [1.0, 2.0, 3.0, 4.0]
