"""Argument checks shared by the public boundaries (messages start with the argument's name)."""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np
from numpy.typing import NDArray


def real_number(name: str, value: Any, *, positive: bool = False,
                non_negative: bool = False, allow_inf: bool = False) -> float:
    """``value`` as a float if it is a finite real number (bool excluded; with ``allow_inf``
    an infinity too, never NaN), else ValueError."""
    if (isinstance(value, bool) or not isinstance(value, numbers.Real)
            or not (math.isfinite(value) or (allow_inf and math.isinf(value)))):
        what = "a number (inf allowed)" if allow_inf else "a finite number"
        raise ValueError(f"{name}: expected {what}, got {value!r}")
    if positive and not value > 0:
        raise ValueError(f"{name}: expected a positive number, got {value!r}")
    if non_negative and not value >= 0:
        raise ValueError(f"{name}: expected a non-negative number, got {value!r}")
    return float(value)


def real_vector(name: str, value: Any, length: int, what: str) -> NDArray[np.float64]:
    """``value`` as a float array of ``length`` finite real numbers, else ValueError naming
    ``name`` (``what`` lists the components, e.g. ``"[x, y, z, gamma, chi, V]"``). Booleans,
    strings, complex numbers and objects are refused, not converted."""
    arr = np.asarray(value)
    if arr.dtype.kind not in "iuf" or arr.shape != (length,) or not all_finite(arr):
        shown = arr.tolist() if arr.size <= 12 else f"an array of shape {arr.shape}"
        raise ValueError(f"{name}: expected {length} finite numbers {what}, got {shown!r}")
    return arr.astype(float)


def real_array(name: str, value: Any, what: str = "finite numbers") -> NDArray[np.float64]:
    """``value`` as a float array of any shape if it holds finite real numbers, else
    ValueError naming ``name`` (``what`` says what was expected, e.g. ``"finite times (s)"``).
    Booleans, strings, None, complex numbers and objects are refused, not converted."""
    arr = value if isinstance(value, np.ndarray) else np.asarray(value)
    if arr.dtype.kind not in "iuf" or not all_finite(arr):
        raise ValueError(f"{name}: expected {what}, got {_shown(arr, value)}")
    return arr.astype(float, copy=False)


def real_rows(name: str, value: Any, width: int, what: str, *,
              ndim: int | tuple[int, ...] | None = None,
              finite: bool = True) -> NDArray[np.float64]:
    """``value`` as a float array of shape ``(..., width)`` of finite real numbers (``ndim``,
    when given, the allowed numbers of dimensions: 1 for one row, 2 for a stack of rows;
    without ``finite``, NaN and infinities pass), else ValueError naming ``name``; ``what``
    names the columns, e.g. ``"[x, y, z]"``. A row of the wrong width is refused, never read
    as several rows."""
    arr = value if isinstance(value, np.ndarray) else np.asarray(value)
    dims = (ndim,) if isinstance(ndim, int) else ndim
    shape_ok = arr.ndim >= 1 and arr.shape[-1] == width and (dims is None or arr.ndim in dims)
    if arr.dtype.kind not in "iuf" or not shape_ok or (finite and not all_finite(arr)):
        shapes = {1: f"({width},)", 2: f"(N, {width})"}
        shape = f"(..., {width})" if dims is None else " or ".join(
            shapes.get(d, f"{d}-D (..., {width})") for d in dims)
        raise ValueError(f"{name}: expected {'finite ' if finite else ''}numbers {what} of "
                         f"shape {shape}, got "
                         f"{_shown(arr, value)}")
    return arr.astype(float, copy=False)


def checked_times(t_s: Any) -> NDArray[np.float64]:
    """Times ``t_s``, s, as a 1-D float array (a scalar is one time); NaN, strings and None
    refused (``np.asarray(None, dtype=float)`` is NaN: a NaN position, silently)."""
    return real_array("t_s", t_s, "finite times (s), a number or an array").reshape(-1)


def checked_points(points_m: Any) -> NDArray[np.float64]:
    """Positions ``points_m``, m, as (N, 3) from (3,) or (N, 3): a row of another width is
    refused, not read as a different number of points (a NaN point, of a flight that
    failed, passes: it has NaN distances)."""
    return real_rows("points_m", points_m, 3, "[x, y, z] (m)", ndim=(1, 2),
                     finite=False).reshape(-1, 3)


def all_finite(arr: NDArray[Any]) -> bool:
    """Whether a real array holds no NaN or infinity (a few at the Python level: a state or a
    wind checked once per replan in about a microsecond, not three)."""
    if arr.dtype.kind != "f":
        return True
    if arr.size <= 16:
        return all(map(math.isfinite, arr.ravel().tolist()))
    return bool(np.isfinite(arr).all())


def _shown(arr: NDArray[Any], value: Any) -> str:
    """A refused value as a message shows it: small ones in full, else their shape."""
    if arr.dtype.kind not in "biufc":
        return repr(value) if len(repr(value)) <= 80 else f"a {type(value).__name__}"
    return repr(arr.tolist()) if arr.size <= 12 else f"an array of shape {arr.shape}"


def is_integer(value: Any) -> bool:
    """Whether ``value`` is an integer (a NumPy one too), not a boolean."""
    return isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))


def instance_of(name: str, value: Any, cls: type, what: str | None = None) -> Any:
    """``value`` if it is an instance of ``cls``, else ValueError naming ``name`` (``what``
    is what was expected, default ``"a <cls name>"``)."""
    if not isinstance(value, cls):
        raise ValueError(f"{name}: expected {what or 'a ' + cls.__name__}, got "
                         f"{type(value).__name__}")
    return value


MAX_COORDINATE_M = 1e8
"""Largest coordinate of a position in a scenario file or a recorded track, m. The frame is
local: UTM-sized coordinates of a few 1e6 m fly exactly as they do near the origin, and at
1e8 m double precision still resolves 15 nm. A position of 1e300 m flew no distance at all
and wrote meaningless metrics."""

def in_local_frame(values: Any) -> bool:
    """Whether every coordinate of ``values`` (m) is within :data:`MAX_COORDINATE_M`."""
    arr = np.asarray(values, dtype=float)
    if arr.size <= 16:  # (a state's position: in Python, a microsecond less)
        return all(abs(v) <= MAX_COORDINATE_M for v in arr.ravel().tolist())
    return bool(np.all(np.abs(arr) <= MAX_COORDINATE_M))


LOCAL_FRAME = f"coordinates within {MAX_COORDINATE_M:g} m of the origin (a local frame in metres)"
"""What a position out of :data:`MAX_COORDINATE_M` is told it should be (the file's keys and
a recorded track's rows)."""

def id_problem(value: Any) -> str | None:
    """Why ``value`` cannot be an obstacle's or an aircraft's id (as ``expected ...``), or None.

    A traffic aircraft's id names the file ``trajectory-<id>.csv``: a path separator made that
    name a path (``uav/2`` flew, then failed to write its files), and a control character (a
    line break, a tab) has no place in a file name or a printed line. Commas and quotes are
    fine: ``obstacles.csv`` quotes them.
    """
    if not isinstance(value, str) or not value:
        return f"a non-empty string, got {value!r}"
    if any(c in "/\\" or not c.isprintable() for c in value):
        return (f"an id without / or \\ or control characters (a traffic id names the file "
                f"trajectory-<id>.csv), got {value!r}")
    return None


MAX_TIME_S = 1e12
"""Largest time a replan may start at, s: at 1e12 s double precision still resolves 0.1 ms,
so Unix epoch times (about 1.7e9 s) plan as times near 0 do; at 1e16 s the 501 grid times of
a 100 s horizon collapsed to 51 distinct values."""

MAX_STEPS = 1_000_000
"""Most output steps a run may have (``duration_s / step_s``): 55 h at 0.2 s."""

MAX_OBSTACLE_SAMPLES = 20_000_000
"""Most (obstacle or aircraft) x (horizon or run step) samples a run may hold."""

MAX_HORIZON_STEPS = 100_000
"""Most steps a planning horizon may have (``horizon_s / step_s``): 20,000 s at 0.2 s. The
planner keeps several arrays of that many grid points; a horizon of 1e9 s asked for 37 GiB."""

MAX_CONTROL_POINTS = 200
"""Most control points per axis of the planner's basis. The solver factorises a dense Hessian
of ``(3 (n - 3))^2`` entries at every iteration: 150 control points took about 1 s a replan,
600 took 65 s, and 100,000 asked for 75 GiB."""


def planner_size_problem(horizon_s: float, step_s: float,
                         control_points: int | None = None) -> tuple[str, str] | None:
    """What makes a planner too large to run, as ``(key, expected)``, or None.

    The one rule for the scenario file's ``planner`` section and for ``PlannerConfig``:
    at most :data:`MAX_HORIZON_STEPS` steps in the horizon and :data:`MAX_CONTROL_POINTS`
    control points. ``horizon_s`` and ``step_s`` are positive numbers (s), ``control_points``
    an integer (checked before; None: the horizon alone).
    """
    steps = horizon_s / step_s
    if not steps <= MAX_HORIZON_STEPS:
        return ("horizon_s", f"at most {MAX_HORIZON_STEPS} steps of step_s = {step_s:g} s "
                f"({MAX_HORIZON_STEPS * step_s:g} s), got {horizon_s:g} s ({steps:.3g} steps)")
    if control_points is not None and control_points > MAX_CONTROL_POINTS:
        return ("control_points", f"at most {MAX_CONTROL_POINTS} (the solver factorises a "
                f"dense Hessian of (3 (n - 3))^2 entries at every iteration), got "
                f"{control_points}")
    return None


def out_dir_problem(out_dir: Any) -> str | None:
    """Why ``out_dir`` cannot be an output folder before anything is written, as the ``--out``
    message the commands print, or None: an existing file there, a name longer than the file
    system allows (255 bytes on most), or an empty string (which would be the current
    folder: a command line's ``--out ''`` left empty by mistake)."""
    import os
    from pathlib import Path

    if isinstance(out_dir, str) and not out_dir.strip():
        return f"--out: expected the name of a folder, got {out_dir!r}"
    path = Path(out_dir)
    anchor = next((p for p in path.absolute().parents if os.path.isdir(p)), Path("/"))
    try:
        limit = os.pathconf(anchor, "PC_NAME_MAX")
    except (OSError, ValueError, AttributeError):    # (not POSIX, or no limit known)
        limit = 255
    for part in path.parts:
        if len(os.fsencode(part)) > limit:
            return (f"--out: expected folder names of at most {limit} bytes (the file "
                    f"system's limit), got one of {len(os.fsencode(part))}: {part[:40]}...")
    if path.exists() and not path.is_dir():
        return f"--out: {path} exists and is not a folder"
    return None
