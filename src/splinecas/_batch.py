"""Compiled batch loops over the scalar kernels of :mod:`splinecas.kernels`.

:mod:`splinecas.flatness` and :mod:`splinecas.aircraft` keep their vectorised public
functions, but the arithmetic is the kernels' own (``kernels._flat_values`` and
``kernels._derivative``): this module only loops those scalar functions over rows, so that
every formula of the point-mass model and of its flatness map exists once in the package.
Here live only what no kernel has: the rates of the flat state (in ``_flat_rows``) and the
fixed-step RK4 loop with held inputs and wind (``_rk4_rows``).

Like the kernels, nothing is compiled at import. :func:`need` compiles a loop on its first
use (or loads it from Numba's on-disk cache, saying so on stderr when it compiles). Numba's
cache notices a change of this file but not of ``kernels.py``, whose functions are compiled
into these loops; so every loop is built as a closure over a digest of ``kernels.py``, which
is part of Numba's cache key: an edited kernel recompiles the loops that call it.
"""

from __future__ import annotations

import functools
import hashlib
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from . import kernels
from .flatness import _Core

__all__ = ["FLAT_ROW", "compile_all", "need"]

FLAT_ROW = np.dtype([(name, np.float64) for name in _Core._fields])
"""The structured row ``_flat_rows`` fills: a named field per quantity of ``flatness._Core``."""

COMPILE_ESTIMATE_S = 2
"""Seconds one loop's first compilation takes on one core (measured 0.7-1.6 s, Numba 0.68)."""


def _loops(digest: str) -> dict[str, Any]:
    """The loop bodies as closures over ``digest`` (see the module notes); plain Python."""

    def _flat_rows(p, vel, acc, out):
        """flatness._core for rows (M, 3) of ground velocity and acceleration into ``out``
        (M,) of dtype :data:`FLAT_ROW`; the air velocity is ``vel`` minus ``p``'s wind."""
        _ = digest
        g = p.g
        for r in range(vel.shape[0]):
            vx = vel[r, 0] - p.wind_x
            vy = vel[r, 1] - p.wind_y
            vz = vel[r, 2] - p.wind_z
            v, vh, gamma, phi, n, thrust, s, q_h, q_u, _fz = kernels._flat_values(
                p, vx, vy, vz, acc[r, 0], acc[r, 1], acc[r, 2])
            o = out[r]
            o["v"] = v
            o["vh"] = vh
            o["gamma"] = gamma
            o["chi"] = math.atan2(vy, vx)
            o["s"] = s
            o["q_h"] = q_h
            o["q_u"] = q_u
            o["n"] = n
            o["phi"] = phi
            o["thrust"] = thrust
            # the rates: along the velocity s = V_dot + g sin(gamma); across it the lift
            # components q_u = V gamma_dot + g cos(gamma) and q_h = V chi_dot cos(gamma)
            o["v_dot"] = s - g * (vz / v)
            o["gamma_dot"] = (q_u - g * (vh / v)) / v
            o["chi_dot"] = q_h / vh

    def _derivative_rows(p, states, inputs, out):
        """aircraft.derivative in calm air for rows (M, 6) and (M, 3) into ``out`` (M, 6)."""
        _ = digest
        for r in range(states.shape[0]):
            phi = inputs[r, 0]
            d = kernels._derivative(p.g, p.inv_m, p.hrsc, p.kw, states[r, 3], states[r, 4],
                                    states[r, 5], math.cos(phi), math.sin(phi), inputs[r, 1],
                                    inputs[r, 2])
            for c in range(6):
                out[r, c] = d[c]

    def _rk4_rows(p, state0, inputs, winds, dt, out):
        """aircraft.integrate: ``out`` (S + 1, B, 6) from ``state0`` (B, 6), S = len(out) - 1.

        ``inputs`` (1 or S, 1 or B, 3) and ``winds`` (1 or S, 1 or B, 3) are held over each
        step; a length-1 axis is broadcast.
        """
        _ = digest
        n_steps = out.shape[0] - 1
        k = np.empty((4, 6))
        xs = np.empty(6)
        x = np.empty(6)
        for b in range(state0.shape[0]):
            for c in range(6):
                x[c] = state0[b, c]
                out[0, b, c] = x[c]
            for i in range(n_steps):
                iu = i if inputs.shape[0] > 1 else 0
                bu = b if inputs.shape[1] > 1 else 0
                iw = i if winds.shape[0] > 1 else 0
                bw = b if winds.shape[1] > 1 else 0
                cos_p = math.cos(inputs[iu, bu, 0])
                sin_p = math.sin(inputs[iu, bu, 0])
                # classical RK4, k[stage] at x + f k[stage - 1] with f = 0, h/2, h/2, h
                for stage in range(4):
                    f = 0.0 if stage == 0 else (dt if stage == 3 else 0.5 * dt)
                    for c in range(6):
                        xs[c] = x[c] if stage == 0 else x[c] + f * k[stage - 1, c]
                    d = kernels._derivative(p.g, p.inv_m, p.hrsc, p.kw, xs[3], xs[4], xs[5],
                                            cos_p, sin_p, inputs[iu, bu, 1], inputs[iu, bu, 2])
                    for c in range(6):
                        k[stage, c] = d[c]
                    k[stage, 0] += winds[iw, bw, 0]  # the position moves with the ground
                    k[stage, 1] += winds[iw, bw, 1]
                    k[stage, 2] += winds[iw, bw, 2]
                for c in range(6):
                    x[c] = x[c] + (dt / 6.0) * (k[0, c] + 2.0 * k[1, c] + 2.0 * k[2, c]
                                                + k[3, c])
                    out[i + 1, b, c] = x[c]

    return {"_flat_rows": _flat_rows, "_derivative_rows": _derivative_rows,
            "_rk4_rows": _rk4_rows}


@functools.cache
def _bodies() -> dict[str, Any]:
    digest = hashlib.sha256(Path(kernels.__file__).read_bytes()).hexdigest()
    return _loops(digest)


@functools.cache
def need(name: str) -> Any:
    """The compiled loop ``name`` (compiled, or loaded from Numba's cache, on first use).

    Parameters
    ----------
    name : str
        ``"_flat_rows"``, ``"_derivative_rows"`` or ``"_rk4_rows"``.
    """
    import numba

    kernels.need("_derivative")  # every kernel body is a dispatcher from here on
    bodies = _bodies()
    if name not in bodies:
        raise ValueError(f"name: expected one of {', '.join(sorted(bodies))}, got {name!r}")
    fn = numba.njit(cache=True, fastmath=False)(bodies[name])
    if isinstance(fn, numba.core.registry.CPUDispatcher) and not _cache_is_warm(fn):
            print(f"splinecas: compiling the batch loop {name.strip('_')}, once, "
                  f"~{COMPILE_ESTIMATE_S} s", file=sys.stderr, flush=True)
    return fn


def _cache_is_warm(fn: Any) -> bool:
    """Whether Numba's disk cache holds ``fn`` compiled from this source and this
    ``kernels.py``: an entry of its index whose code and closure hashes are ``fn``'s (read
    through Numba's private cache objects; on any surprise the cache counts as cold)."""
    try:
        hashes = fn._cache._index_key(None, fn.targetctx.codegen())[2]
        return any(key[2] == hashes for key in fn._cache._cache_file._load_index())
    except Exception:
        return False


def compile_all() -> float:
    """Compile (or load) every loop now; returns the seconds it took (for benchmarks)."""
    start = time.perf_counter()
    for name in _bodies():
        need(name)
    return time.perf_counter() - start
