"""The methods the benchmark compares: splinecas and two ways a user would otherwise do it.

All three solve the *same* replan problem (:class:`splinecas.bench.problems.ProblemData`): the
same velocity-spline parameterisation with the same initial conditions, the same reference on
the same grid and the same predicted obstacles; their trajectories are scored identically by
:func:`splinecas.bench.problems.evaluate`.

``splinecas``
    :meth:`splinecas.planner.Planner.plan`: candidates, seed, L-BFGS-B on the penalised cost.

``casadi-ipopt`` (:class:`CasadiPeer`)
    CasADi + IPOPT on the same free coefficients ``z``: position, velocity and acceleration are
    ``X = X_ic @ ic + X_free @ z`` with :class:`splinecas.profile.ProfileGrid`'s matrices as
    constants; the objective is splinecas's tracking terms only (position + speed, its weights,
    no penalties); the aircraft limits on V, gamma, bank, load factor and thrust and the
    protection zones ``|p - c_k(t)|^2 >= r_k^2`` are hard constraints at every grid point
    ``1..N``. The flatness map is written symbolically with the formulas of
    ``splinecas.flatness._core`` (:func:`casadi_flatness`). The NLP is built once per (grid,
    number of obstacles) with the start, initial conditions, reference and obstacle positions
    as parameters, so a solve only substitutes numbers; build time is reported separately.
    IPOPT runs with its default tolerances (``print_level`` 0) and exact Hessians.

``python-control`` (:class:`PythonControlPeer`)
    ``control.flatsys.solve_flat_optimal`` with the point-mass aircraft as a
    :class:`control.flatsys.FlatSystem`. What fits and what does not is in the class notes.

CasADi and python-control are optional (``pip install 'splinecas[bench]'``) and imported lazily.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..aircraft import AircraftParams
from ..planner import Plan, Planner
from .problems import Evaluation, ProblemData, evaluate

__all__ = [
    "CasadiPeer",
    "PeerResult",
    "PythonControlPeer",
    "casadi_flatness",
    "flatness_expressions",
    "have_casadi",
    "have_python_control",
    "splinecas_seed",
]

_EPS_MPS = 1e-6  # the regularisation of V_h in splinecas.flatness


def have_casadi() -> bool:
    """Whether CasADi can be imported."""
    try:
        import casadi  # noqa: F401
    except ImportError:
        return False
    return True


def have_python_control() -> bool:
    """Whether python-control (with ``control.flatsys``) can be imported."""
    try:
        import control.flatsys  # noqa: F401
    except ImportError:
        return False
    return True


@dataclass(frozen=True)
class PeerResult:
    """One solve by one method.

    Attributes
    ----------
    free : ndarray, shape (n_free, 3) or None
        Free coefficients of the returned trajectory (None when nothing usable came back).
    solve_ms : float
        Wall time of the solve, ms.
    success : bool
        The solver reported success.
    status : str
        The solver's status text.
    iterations : int
        Solver iterations.
    evaluation : Evaluation or None
        Score of the trajectory (None when ``free`` is None).
    function_ms : float or None
        Of ``solve_ms``, the time spent evaluating the problem's functions and derivatives
        (CasADi's ``t_wall_nlp_*``; None when the solver does not say).
    """

    free: NDArray[np.float64] | None
    solve_ms: float
    success: bool
    status: str
    iterations: int
    evaluation: Evaluation | None
    function_ms: float | None = None


# ------------------------------------------------------------------------------------------
# splinecas

def splinecas_seed(planner: Planner, data: ProblemData, plan: Plan) -> tuple[NDArray, str]:
    """The seed splinecas's solver started from on this problem, and its name.

    Rebuilt with the planner's own seeding (:meth:`Planner.seeds`: candidates, reference fit,
    previous plan): names are the planner's (``"bank=min,thrust=cur,n=max"``,
    ``"reference"``, ``"previous"``).
    """
    p = data.problem
    _, seeds, names = planner.seeds(p.state, p.t_s, p.reference, p.obstacles, inputs=p.inputs,
                                    previous=p.previous)
    if plan.seed in names:
        i = names.index(plan.seed)
        return np.asarray(seeds[i]), str(names[i])
    samples = data.grid.sample(data.position0_m, data.initial, seeds)
    costs = data.cost.batch_total(samples.position_m[:, 1:], samples.velocity_mps[:, 1:],
                                  samples.acceleration_mps2[:, 1:])
    i = int(np.argmin(costs))
    return np.asarray(seeds[i]), str(names[i])


# ------------------------------------------------------------------------------------------
# CasADi / IPOPT

def flatness_expressions(ca: Any, aircraft: AircraftParams, vel: Any, acc: Any) -> dict[str, Any]:
    """States and inputs from velocity and acceleration, as CasADi expressions.

    The formulas of ``splinecas.flatness._core`` term by term (same regularisation of V_h).

    Parameters
    ----------
    ca : module
        The ``casadi`` module.
    aircraft : AircraftParams
        Mass, drag polar, gravity.
    vel, acc : casadi SX or MX, shape (N, 3)
        Velocity (m/s) and acceleration (m/s^2) rows.

    Returns
    -------
    dict
        ``speed_mps``, ``flight_path_rad``, ``heading_rad``, ``bank_rad``, ``load_factor``,
        ``thrust_n`` (each (N, 1)), plus ``q_h``, ``q_u`` and ``s``.
    """
    g = aircraft.gravity_mps2
    m = aircraft.mass_kg
    half_rho_s = 0.5 * aircraft.air_density_kgpm3 * aircraft.wing_area_m2
    half_rho_s_cd0 = half_rho_s * aircraft.cd0
    k_w2 = aircraft.induced_drag_factor * (m * g) ** 2 / half_rho_s
    vx, vy, vz = vel[:, 0], vel[:, 1], vel[:, 2]
    ax, ay, fz = acc[:, 0], acc[:, 1], acc[:, 2] + g
    vh2 = vx * vx + vy * vy + _EPS_MPS**2
    vh = ca.sqrt(vh2)
    speed2 = vh2 + vz * vz
    speed = ca.sqrt(speed2)
    s = (vx * ax + vy * ay + vz * fz) / speed
    q_h = (vx * ay - vy * ax) / vh
    q_u = (speed * fz - vz * s) / vh
    n = ca.sqrt(q_h * q_h + q_u * q_u) / g
    thrust = s * m + half_rho_s_cd0 * speed2 + k_w2 * n * n / speed2
    return {
        "speed_mps": speed,
        "flight_path_rad": ca.atan2(vz, vh),
        "heading_rad": ca.atan2(vy, vx),
        "bank_rad": ca.atan2(q_h, q_u),
        "load_factor": n,
        "thrust_n": thrust,
        "q_h": q_h,
        "q_u": q_u,
        "s": s,
    }


LIMITED = ("speed_mps", "flight_path_rad", "bank_rad", "load_factor", "thrust_n")


def casadi_flatness(aircraft: AircraftParams) -> Any:
    """A CasADi ``Function`` ``(vel (3,), acc (3,)) -> [V, gamma, chi, phi, n, T]``.

    Used by the tests to check the symbolic flatness map against
    :func:`splinecas.flatness.flat_state`.
    """
    import casadi as ca

    vel = ca.SX.sym("vel", 1, 3)
    acc = ca.SX.sym("acc", 1, 3)
    e = flatness_expressions(ca, aircraft, vel, acc)
    names = ["speed_mps", "flight_path_rad", "heading_rad", "bank_rad", "load_factor",
             "thrust_n"]
    return ca.Function("flatness", [vel.T, acc.T], [ca.vertcat(*[e[k] for k in names])],
                       ["vel", "acc"], ["values"])


class CasadiPeer:
    """The replan NLP in CasADi, solved by IPOPT with hard constraints.

    Build once per grid and number of obstacles; :meth:`solve` substitutes a problem's numbers.

    Parameters
    ----------
    aircraft : AircraftParams
        The aircraft (its limits become the constraint bounds).
    data : ProblemData
        Any problem on the grid (supplies the grid, the weights and the number of obstacles).
    zone_buffer_m : float
        Added to every zone radius in the constraints, m (0: the protection zone itself).
    ipopt_options : dict, optional
        Extra IPOPT options (default: none beyond ``print_level`` 0).

    Attributes
    ----------
    build_ms : float
        Wall time to build the NLP and the solver, ms.
    """

    def __init__(self, aircraft: AircraftParams, data: ProblemData, *, zone_buffer_m: float = 0.0,
                 ipopt_options: dict[str, Any] | None = None) -> None:
        import casadi as ca

        start = time.perf_counter()
        self._ca = ca
        self.aircraft = aircraft
        self.grid = data.grid
        self.n_obstacles = data.n_obstacles
        self.zone_buffer_m = float(zone_buffer_m)
        grid = data.grid
        n, nf, k = grid.n_steps, grid.n_free, data.n_obstacles
        cfg = data.config.cost

        z = ca.SX.sym("z", nf, 3)
        p0 = ca.SX.sym("p0", 1, 3)
        ic = ca.SX.sym("ic", 3, 3)
        pd = ca.SX.sym("pd", n, 3)
        vd = ca.SX.sym("vd", n, 3)
        centres = [ca.SX.sym(f"c{j}", n, 3) for j in range(k)]
        inv_r2 = ca.SX.sym("inv_r2", k, 1)

        def affine(mat_ic: NDArray, mat_free: NDArray) -> Any:
            return ca.mtimes(ca.DM(mat_ic[1:]), ic) + ca.mtimes(ca.DM(mat_free[1:]), z)

        ones = ca.DM.ones(n, 1)
        pos = ca.mtimes(ones, p0) + affine(grid.pos_ic, grid.pos_free)
        vel = affine(grid.vel_ic, grid.vel_free)
        acc = affine(grid.acc_ic, grid.acc_free)
        e_pos, e_vel = pos - pd, vel - vd
        objective = (cfg.position_weight / n) * ca.sumsqr(e_pos) + (
            cfg.speed_weight / n) * ca.sumsqr(e_vel)

        flat = flatness_expressions(ca, aircraft, vel, acc)
        lim = aircraft.limits.as_array()
        g_parts = [flat[name] for name in LIMITED]
        lbg = [np.full(n, lim[i, 0]) for i in range(len(LIMITED))]
        ubg = [np.full(n, lim[i, 1]) for i in range(len(LIMITED))]
        for j in range(k):
            rel = pos - centres[j]
            # |p - c|^2 >= r^2, written |p - c|^2 / r^2 >= 1 so that it is of order one.
            g_parts.append(ca.sum2(rel * rel) * inv_r2[j])
            lbg.append(np.ones(n))
            ubg.append(np.full(n, np.inf))
        params = ca.vertcat(ca.vec(p0), ca.vec(ic), ca.vec(pd), ca.vec(vd),
                            *[ca.vec(c) for c in centres], inv_r2)
        nlp = {"x": ca.vec(z), "p": params, "f": objective, "g": ca.vertcat(*g_parts)}
        options: dict[str, Any] = {"print_time": False, "ipopt.print_level": 0,
                                   "ipopt.sb": "yes"}
        for key, value in (ipopt_options or {}).items():
            options[f"ipopt.{key}"] = value
        self._solver = ca.nlpsol("replan", "ipopt", nlp, options)
        self._lbg = np.concatenate(lbg)
        self._ubg = np.concatenate(ubg)
        self._shape = (nf, 3)
        self.build_ms = (time.perf_counter() - start) * 1e3

    def parameters(self, data: ProblemData) -> NDArray[np.float64]:
        """The parameter vector of one problem (column-major, as ``casadi.vec``)."""
        if data.n_obstacles != self.n_obstacles or data.grid.n_steps != self.grid.n_steps or (
                data.grid.n_free != self.grid.n_free):
            raise ValueError("data: expected a problem with the grid and obstacle count this "
                             "solver was built for")
        radii = data.obstacle_radii_m + self.zone_buffer_m
        parts = [data.position0_m, data.initial.ravel(order="F"),
                 data.desired_position_m.ravel(order="F"),
                 data.desired_velocity_mps.ravel(order="F")]
        parts += [data.obstacle_centers_m[j].ravel(order="F") for j in range(self.n_obstacles)]
        parts.append(1.0 / radii**2)
        return np.concatenate(parts)

    def solve(self, data: ProblemData, start: NDArray[np.float64],
              parameters: NDArray[np.float64] | None = None) -> PeerResult:
        """Solve from the free coefficients ``start`` (n_free, 3); only the solve is timed."""
        p = self.parameters(data) if parameters is None else parameters
        x0 = np.asarray(start, float).ravel(order="F")
        t = time.perf_counter()
        try:
            sol = self._solver(x0=x0, p=p, lbg=self._lbg, ubg=self._ubg)
        except RuntimeError as exc:
            ms = (time.perf_counter() - t) * 1e3
            return PeerResult(None, ms, False, f"error: {exc}", 0, None)
        ms = (time.perf_counter() - t) * 1e3
        stats = self._solver.stats()
        z = np.asarray(sol["x"], float).reshape(self._shape, order="F")
        status = str(stats.get("return_status", "unknown"))
        success = bool(stats.get("success", False))
        iterations = int(stats.get("iter_count", 0))
        function_ms = 1e3 * sum(float(v) for k, v in stats.items()
                                if k.startswith("t_wall_nlp_") and isinstance(v, float))
        if not np.all(np.isfinite(z)):
            return PeerResult(None, ms, False, status, iterations, None, function_ms)
        return PeerResult(z, ms, success, status, iterations, evaluate(data, data.sample(z)),
                          function_ms)


# ------------------------------------------------------------------------------------------
# python-control

class PythonControlPeer:
    """The replan problem for ``control.flatsys.solve_flat_optimal``.

    The flat system is the point-mass aircraft with one extra flat output, a clock ``tau``:

    - flat outputs ``(x, y, z, tau)``, states ``[x, y, z, gamma, chi, V, tau]``, inputs
      ``[phi, T, n, w]`` with ``tau_dot = 1 + w``. ``solve_flat_optimal`` calls its costs and
      constraints as ``f(x, u)`` without the time, but the reference and moving obstacles are
      functions of time: the clock state carries it, and the costs read the reference at the
      grid point nearest to ``tau``. python-control needs flags of equal length for all flat
      outputs, so the clock's flag is ``(tau, tau', tau'', tau''')`` = ``(0, 1, 0, 0)`` at the
      start and its basis is cubic: on a single-piece basis (Bezier) the four initial
      conditions fix it, ``tau = t``; on a multi-piece basis it keeps free coefficients, which
      start at ``tau = t`` (the initial guess) and have zero gradient (the nearest grid point
      does not change under a finite-difference step), so SLSQP leaves them there. The answer
      is checked: a clock that drifted by half a step anywhere is reported as a failure.
    - positions: ``BSplineFamily`` with the velocity basis's breakpoints (mapped to time),
      degree one higher and one more order of smoothness: exactly the start position plus
      the integral of splinecas's velocity spline. ``forward`` returns the flag
      ``(p, v, a, j)`` with the problem's initial jerk, so the initial conditions fix four
      coefficients per axis, as splinecas's parameterisation fixes the start position and
      three control points. Rational (NURBS) bases and knot vectors whose interior knots do
      not all have the same multiplicity have no such equivalent; the peer refuses them.
    - cost: ``integral_cost`` is splinecas's tracking integrand divided by the horizon, so
      that python-control's rectangle rule over ``t_0 .. t_{N-1}`` plus ``terminal_cost``
      at ``t_N`` equals splinecas's average over ``t_1 .. t_N`` up to the constant of ``t_0``.
    - constraints: the limits on V, gamma, phi, T, n and the zones
      ``|p - c_k(tau)|^2 / r_k^2 >= 1`` in one ``NonlinearConstraint`` on (x, u) (python-control
      stacks all constraint values per time point into one array, so separate constraints of
      different lengths fail), at every time point (python-control also checks ``t_0``,
      which is fixed by the initial state).
    - solver: SciPy ``minimize`` as python-control calls it (SLSQP, its defaults, gradients by
      finite differences: python-control takes no derivatives).

    Parameters
    ----------
    aircraft : AircraftParams
        The aircraft.
    data : ProblemData
        Any problem on the grid (supplies the basis, the horizon and the time points).
    """

    def __init__(self, aircraft: AircraftParams, data: ProblemData) -> None:
        import control.flatsys as fs

        grid = data.grid
        basis = grid.basis
        knots = np.asarray(basis.knots)
        a, b = basis.domain
        inside = knots[(knots > a) & (knots < b)]
        breaks, mult = np.unique(inside, return_counts=True)
        if basis.is_rational or (mult.size and np.any(mult != mult[0])):
            raise ValueError("data: python-control's peer needs a non-rational velocity basis "
                             "whose interior knots all have the same multiplicity")
        self.aircraft = aircraft
        self.grid = grid
        self._fs = fs
        self.degree = basis.degree + 1           # position polynomial degree
        smoothness = basis.degree - int(mult[0]) + 1 if mult.size else self.degree - 1
        breakpoints = grid.horizon_s * (np.concatenate([[a], breaks, [b]]) - a) / (b - a)
        g = aircraft.gravity_mps2
        m = aircraft.mass_kg
        drag = aircraft.drag_n

        def forward(x: NDArray, u: NDArray, params: dict | None = None) -> list[NDArray]:
            params = params or {}
            jerk = params.get("jerk0", np.zeros(3))
            gamma, chi, v = x[3], x[4], x[5]
            phi, thrust, n = u[0], u[1], u[2]
            cg, sg, cc, sc = math.cos(gamma), math.sin(gamma), math.cos(chi), math.sin(chi)
            g_dot = g / v * (n * math.cos(phi) - cg)
            c_dot = g / v * n * math.sin(phi) / cg
            v_dot = (thrust - float(drag(v, n))) / m - g * sg
            vel = (v * cg * cc, v * cg * sc, v * sg)
            acc = (v_dot * cg * cc - v * sg * g_dot * cc - v * cg * sc * c_dot,
                   v_dot * cg * sc - v * sg * g_dot * sc + v * cg * cc * c_dot,
                   v_dot * sg + v * cg * g_dot)
            flags = [np.array([x[i], vel[i], acc[i], jerk[i]]) for i in range(3)]
            flags.append(np.array([x[6], 1.0 + u[3], 0.0, 0.0]))
            return flags

        from ..flatness import _core

        def reverse(zflag: Any, params: dict | None = None) -> tuple[NDArray, NDArray]:
            vel = np.array([zflag[0][1], zflag[1][1], zflag[2][1]])
            acc = np.array([zflag[0][2], zflag[1][2], zflag[2][2]])
            k = _core(aircraft, vel, acc)
            x = np.array([zflag[0][0], zflag[1][0], zflag[2][0], float(k.gamma), float(k.chi),
                          float(k.v), zflag[3][0]])
            u = np.array([float(k.phi), float(k.thrust), float(k.n), zflag[3][1] - 1.0])
            return x, u

        self.system = fs.FlatSystem(forward, reverse, inputs=4, outputs=4, states=7,
                                    name="pointmass")
        self.basis = fs.BSplineFamily(breakpoints, [self.degree] * 3 + [3],
                                      [smoothness] * 3 + [2], vars=4)
        self.timepts = np.asarray(grid.t_s, float)

    def solve(self, data: ProblemData, start: NDArray[np.float64]) -> PeerResult:
        """Solve from the trajectory of free coefficients ``start``; the whole call is timed."""
        import scipy.optimize as so

        fs = self._fs
        cfg = data.config.cost
        grid = self.grid
        n = grid.n_steps
        step = float(grid.step_s)
        horizon = grid.horizon_s
        # Desired samples on grid points 0..N (row 0 is only used by the constant t_0 term).
        pd = np.vstack([data.position0_m, data.desired_position_m])
        vd = np.vstack([data.initial[0], data.desired_velocity_mps])
        centres = data.obstacle_centers_m
        centres = np.concatenate([centres[:, :1], centres], axis=1) if data.n_obstacles else (
            centres)
        radii = data.obstacle_radii_m
        inv_r2 = 1.0 / radii**2 if data.n_obstacles else radii
        wp, ws = cfg.position_weight, cfg.speed_weight

        def index(tau: float) -> int:
            return min(max(round(tau / step), 0), n)

        def velocity(x: NDArray) -> NDArray:
            cg = math.cos(x[3])
            return np.array([x[5] * cg * math.cos(x[4]), x[5] * cg * math.sin(x[4]),
                             x[5] * math.sin(x[3])])

        def integrand(x: NDArray, u: NDArray) -> float:
            i = index(x[6])
            e_p = x[:3] - pd[i]
            e_v = velocity(x) - vd[i]
            return (wp * float(e_p @ e_p) + ws * float(e_v @ e_v)) / horizon

        def terminal(x: NDArray, u: NDArray) -> float:
            return integrand(x, u) * horizon / n

        lim = self.aircraft.limits.as_array()
        k = data.n_obstacles
        # One constraint function: python-control stacks the values of all constraints at all
        # time points into one array, which needs every constraint to have the same length.
        def limits_and_zones(x: NDArray, u: NDArray) -> NDArray:
            out = np.empty(5 + k)
            out[:5] = (x[5], x[3], u[0], u[1], u[2])  # V, gamma, phi, T, n (limits order)
            if k:
                rel = x[:3] - centres[:, index(x[6])]
                out[5:] = np.einsum("kj,kj->k", rel, rel) * inv_r2
            return out

        lower = np.concatenate([lim[[0, 1, 2, 4, 3], 0], np.ones(k)])
        upper = np.concatenate([lim[[0, 1, 2, 4, 3], 1], np.full(k, np.inf)])
        constraints = [(so.NonlinearConstraint, limits_and_zones, lower, upper)]

        x0 = np.concatenate([data.problem.state, [0.0]])
        u0 = np.concatenate([data.problem.inputs, [0.0]])
        s = data.sample(start)
        guess = np.vstack([s.position_m.T, self.timepts])
        params = {"jerk0": data.initial[2]}
        t = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                traj = fs.solve_flat_optimal(
                    self.system, self.timepts, initial_state=x0, initial_input=u0,
                    integral_cost=integrand, terminal_cost=terminal, basis=self.basis,
                    trajectory_constraints=constraints, initial_guess=guess, params=params)
            except (ValueError, np.linalg.LinAlgError, ArithmeticError) as exc:
                ms = (time.perf_counter() - t) * 1e3
                return PeerResult(None, ms, False, f"error: {exc}", 0, None)
        ms = (time.perf_counter() - t) * 1e3
        free = self._free_from(traj, data)
        if free is None:
            return PeerResult(None, ms, False, str(traj.message), 0, None)
        success, message = bool(traj.success), str(traj.message)
        drift = float(np.abs(self._flat(traj, 3, 0) - self.timepts).max())
        if not drift < 0.5 * step:
            success, message = False, f"{message}; the clock drifted by {drift:.3g} s"
        return PeerResult(free, ms, success, message, -1, evaluate(data, data.sample(free)))

    def _flat(self, traj: Any, var: int, derivative: int) -> NDArray[np.float64]:
        """A flat output's ``derivative``-th derivative on the time points."""
        m = np.array([self.basis.eval_deriv(j, derivative, self.timepts, var=var)
                      for j in range(self.basis.var_ncoefs(var))]).T
        return m @ np.asarray(traj.coeffs[var])

    def _free_from(self, traj: Any, data: ProblemData) -> NDArray[np.float64] | None:
        """Free coefficients of splinecas's parameterisation for python-control's answer.

        Both are the same polynomial space, so a least-squares fit of the velocity on the grid
        recovers the trajectory exactly (up to round-off).
        """
        vel = np.stack([self._flat(traj, i, 1) for i in range(3)], axis=-1)
        if not np.all(np.isfinite(vel)):
            return None
        grid = self.grid
        rows = vel[1:] - grid.vel_ic[1:] @ data.initial
        free, *_ = np.linalg.lstsq(grid.vel_free[1:], rows, rcond=None)
        return free
