"""The first run's compilation: its notice, its helper process, the kernels without wrappers."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from splinecas import kernels


def test_only_the_kernels_python_calls_have_python_wrappers():
    """The namespace's dispatchers of kernels that only compiled code calls carry no CPython
    wrapper; :func:`kernels.need` gives Python a wrapped copy of them, which computes the
    same."""
    dispatchers = kernels._dispatchers()
    for name, fn in dispatchers.items():
        bare = fn.targetoptions.get("no_cpython_wrapper", False)
        assert bare == (name not in kernels._PYTHON_CALLED), name
    assert set(kernels._PYTHON_CALLED) <= set(kernels._KERNELS)
    clip = kernels.need("_clip")
    assert clip is not dispatchers["_clip"] and clip is kernels.need("_clip")
    assert clip.py_func.__name__ == "_clip__py"
    assert (clip(5.0, 0.0, 1.0), clip(-2.0, 0.0, 1.0), clip(0.25, 0.0, 1.0)) == (1.0, 0.0, 0.25)
    assert kernels.need("_lm_kernel") is dispatchers["_lm_kernel"]


def test_no_helper_process_when_switched_off(monkeypatch):
    monkeypatch.setenv("SPLINECAS_COMPILE_HELPER", "0")
    assert kernels._start_helper() is None


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="the helper needs a second core")
def test_a_cold_planner_compiles_with_a_helper_and_one_notice(tmp_path):
    """A cold cache: one notice line; the helper process has compiled the tracking law too
    (loading it says nothing); a second process finds everything in the cache, silently."""
    code = ("from splinecas import kernels\n"
            "print(kernels.load('planner') > 0)\n"
            "import sys; print('tracking', file=sys.stderr)\n"
            "print(kernels.load('tracking') >= 0)\n")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    env.pop("SPLINECAS_COMPILE_HELPER", None)
    first = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                           text=True, timeout=900)
    assert first.returncode == 0, first.stderr
    assert first.stderr.splitlines() == [
        "splinecas: compiling the planner's kernels, once, "
        f"~{kernels.COMPILE_ESTIMATE_S['both']} s", "tracking"]
    assert any(tmp_path.rglob("kernels._segment_kernel-*.nbc"))
    second = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                            text=True, timeout=900)
    assert second.returncode == 0, second.stderr
    assert second.stderr.splitlines() == ["tracking"]
