"""Compiled batch loops over the scalar point-mass kernel ``kernels._derivative``.

:mod:`splinecas.aircraft` keeps its vectorised public functions, but the arithmetic of eq. (2)
is the kernels' own: this module only loops ``kernels._derivative`` over rows
(``_derivative_rows``) and the kernels' one RK4 step ``kernels._rk4_step`` over steps with
held inputs and wind (``_rk4_rows``).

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
from pathlib import Path
from typing import Any

from . import kernels

__all__ = ["need"]

COMPILE_ESTIMATE_S = 2
"""Seconds one loop's first compilation takes on one core (measured 0.7-1.6 s, Numba 0.68)."""


def _loops(digest: str) -> dict[str, Any]:
    """The loop bodies as closures over ``digest`` (see the module notes); plain Python."""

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
        for b in range(state0.shape[0]):
            x0, x1, x2 = state0[b, 0], state0[b, 1], state0[b, 2]
            x3, x4, x5 = state0[b, 3], state0[b, 4], state0[b, 5]
            for c in range(6):
                out[0, b, c] = state0[b, c]
            for i in range(n_steps):
                iu = i if inputs.shape[0] > 1 else 0
                bu = b if inputs.shape[1] > 1 else 0
                iw = i if winds.shape[0] > 1 else 0
                bw = b if winds.shape[1] > 1 else 0
                phi = inputs[iu, bu, 0]
                x0, x1, x2, x3, x4, x5 = kernels._rk4_step(
                    p.g, p.inv_m, p.hrsc, p.kw, x0, x1, x2, x3, x4, x5, math.cos(x3),
                    math.sin(x3), math.cos(x4), math.sin(x4), math.cos(phi), math.sin(phi),
                    inputs[iu, bu, 1], inputs[iu, bu, 2], dt, winds[iw, bw, 0],
                    winds[iw, bw, 1], winds[iw, bw, 2])
                out[i + 1, b, 0], out[i + 1, b, 1], out[i + 1, b, 2] = x0, x1, x2
                out[i + 1, b, 3], out[i + 1, b, 4], out[i + 1, b, 5] = x3, x4, x5

    return {"_derivative_rows": _derivative_rows, "_rk4_rows": _rk4_rows}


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
        ``"_derivative_rows"`` or ``"_rk4_rows"``.
    """
    import numba

    kernels._dispatchers()  # every kernel body is a dispatcher from here on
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
