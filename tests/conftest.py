"""Shared set-up of the test suite.

- ``tests/`` is put on ``sys.path`` so that tests can import the NumPy oracles of
  ``tests/reference_impl.py`` (``import reference_impl as oracle``).
- Fixtures used by several files: the Aerosonde parameters and a default planner (built once
  per session: building compiles or loads the kernels).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))


@pytest.fixture(scope="session")
def aerosonde_params():
    """The Aerosonde parameters (:func:`splinecas.aircraft.aerosonde`)."""
    from splinecas.aircraft import aerosonde

    return aerosonde()


@pytest.fixture(scope="session")
def default_planner(aerosonde_params):
    """A :class:`splinecas.planner.Planner` with the default configuration."""
    from splinecas.planner import Planner

    return Planner(aerosonde_params)
