"""Draw the paper's Fig. 1: a degree-6 Bezier curve (top) and its Bernstein basis (bottom).

Usage::

    /work/venv/bin/python docs/figures/make_fig1.py [OUTPUT.png]

The default output is ``fig1-bezier.png`` next to this script. The control points are those
printed in section IV-A of the paper, ``C = {(1,2), (2,3), (3,2), (4,4), (5,4), (6,0), (7,3)}``.
Uses matplotlib's Agg canvas directly (no pyplot, no global backend state).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from splinecas.splines import SplineBasis

CONTROL_POINTS = ((1.0, 2.0), (2.0, 3.0), (3.0, 2.0), (4.0, 4.0), (5.0, 4.0), (6.0, 0.0),
                  (7.0, 3.0))


def draw_fig1(path: str | Path, n_samples: int = 401, dpi: int = 150) -> Path:
    """Draw Fig. 1 and save it as a PNG.

    Parameters
    ----------
    path : str or Path
        Output file (PNG).
    n_samples : int, optional
        Number of curve parameter samples on ``[0, 1]``.
    dpi : int, optional
        Resolution of the PNG, dots per inch.

    Returns
    -------
    Path
        The written file.
    """
    basis = SplineBasis.bezier(6)
    tau = np.linspace(0.0, 1.0, n_samples)
    values = basis.matrix(tau)  # (n_samples, 7): Bernstein basis, eq. (18)
    control = np.array(CONTROL_POINTS)
    curve = values @ control  # eq. (11) with unit weights

    fig = Figure(figsize=(7.0, 7.5), layout="constrained")
    FigureCanvasAgg(fig)
    top, bottom = fig.subplots(2, 1, height_ratios=(1.1, 1.0))

    top.plot(control[:, 0], control[:, 1], "o--", color="0.45", lw=1.2, ms=6,
             label="control polygon")
    for i, (x, y) in enumerate(control):
        offset = (-16, 6) if i == 0 else (6, 6)
        top.annotate(f"$C_{i}$", (x, y), textcoords="offset points", xytext=offset, fontsize=10)
    top.plot(curve[:, 0], curve[:, 1], color="C0", lw=2.2, label="Bezier curve, p = 6")
    top.set_xlabel("x")
    top.set_ylabel("y")
    top.set_title("Bezier curve (degree 6) and its control polygon")
    top.set_xlim(0.5, 7.8)
    top.set_ylim(-0.5, 4.8)
    top.grid(alpha=0.3)
    top.legend(loc="lower left")

    for i in range(basis.n_basis):
        bottom.plot(tau, values[:, i], lw=1.8, label=f"$R_{i}$")
    bottom.set_xlabel(r"$\tau$")
    bottom.set_ylabel(r"$R_i(\tau)$")
    bottom.set_title("Bernstein basis functions, eq. (18)")
    bottom.set_xlim(0.0, 1.0)
    bottom.set_ylim(0.0, 1.1)
    bottom.grid(alpha=0.3)
    bottom.legend(ncol=7, loc="upper center", fontsize=9, frameon=False)

    out = Path(path)
    fig.savefig(out, dpi=dpi)
    return out


def main(argv: list[str] | None = None) -> int:
    """Write the figure to the path given on the command line or next to this script."""
    args = sys.argv[1:] if argv is None else argv
    target = Path(args[0]) if args else Path(__file__).with_name("fig1-bezier.png")
    print(draw_fig1(target))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
