"""``benchmarks/planner_patches.py`` runs each of its patches through the CLI (it broke
unseen once when the planner's private signatures changed), and each patch does what it
says on a paper-b flight: the counts it prints are the planner's own decisions."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "planner_patches.py"


def run_patch(patch: str, out: Path) -> dict:
    done = subprocess.run([sys.executable, str(SCRIPT), patch, "--", "run", "paper-a",
                           "--no-plots", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith(f"{patch}: ")
    return ast.literal_eval(last[len(patch) + 2:])


@pytest.mark.parametrize("patch", ["off", "every-seed", "lazy-seeds", "quiet-lazy",
                                   "presolve-kept"])
def test_each_patch_flies_paper_a(tmp_path, patch):
    counts = run_patch(patch, tmp_path)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    replans = metrics["replans"]["count"]
    assert metrics["violations"] == 0
    if patch in ("lazy-seeds", "quiet-lazy"):
        # every replan is counted, as reduced, planned again or with every seed (a replan
        # may plan more than once: the finer basis, a kept plan's check)
        assert sum(counts.values()) >= replans
    if patch == "lazy-seeds":
        assert counts["reduced"] > 0
    if patch == "presolve-kept":
        assert counts["kept"] + counts["polished"] >= replans
    if patch in ("off", "every-seed"):
        assert counts == {}
