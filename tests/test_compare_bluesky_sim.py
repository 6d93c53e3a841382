"""The BlueSky adapter against BlueSky's own simulator: the same call, the same resolution.

:mod:`splinecas.compare.bluesky_peers` calls BlueSky's detection and resolution on small traffic
objects instead of BlueSky's global ``traf``. Here BlueSky itself is started (headless,
``bluesky.init(mode="sim", detached=True)``, in a separate process: it sets global state and
loads its navigation database, about 90 s), two aircraft are created in conflict, BlueSky's
conflict detection and MVP resolution update its traffic, and the adapter, given the same
states through its own objects, must give the same track and speed.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import textwrap

import pytest

_SCRIPT = textwrap.dedent("""
    import contextlib, io, json, math
    import numpy as np
    import bluesky as bs
    with contextlib.redirect_stdout(io.StringIO()):
        bs.init(mode="sim", detached=True)
        bs.traf.cre(np.array(["A1", "A2", "A3"]), actype="B744",
                    aclat=np.array([0.0, 0.004, 0.06]), aclon=np.array([0.0, 0.1, 0.05]),
                    achdg=np.array([90.0, 270.0, 200.0]),
                    acalt=np.array([3000.0, 3000.0, 3050.0]),
                    acspd=np.array([150.0, 140.0, 130.0]))
        for cmd in ("ASAS ON", "RESO MVP"):
            bs.stack.stack(cmd)
        bs.stack.process()
        bs.traf.cd.update(bs.traf, bs.traf)
        bs.traf.cr.update(bs.traf.cd, bs.traf, bs.traf)
    from types import SimpleNamespace
    from splinecas.aircraft import aerosonde
    from splinecas.compare.bluesky_peers import BlueSkyResolution, _resolver
    t = bs.traf
    traf = SimpleNamespace(ntraf=t.ntraf, id=[str(i) for i in t.id], lat=t.lat, lon=t.lon,
                           alt=t.alt, trk=t.trk, hdg=t.hdg, gs=t.gs, tas=t.tas,
                           gseast=t.gseast, gsnorth=t.gsnorth, vs=t.vs, selalt=t.selalt,
                           perf=t.perf, ap=t.ap)
    method = BlueSkyResolution("MVP", aerosonde(), lookahead_s=float(t.cd.dtlookahead[0]),
                               margin=float(t.cr.resofach))
    conf = method.detect(traf, np.asarray(t.cd.rpz, dtype=float))
    resolver_out = _resolver(method._cls, t.ntraf, method.margin).resolve(conf, traf, traf)
    print(json.dumps({
        "sim_pairs": sorted(map(list, map(lambda p: map(str, p), t.cd.confpairs))),
        "ours_pairs": sorted(map(list, conf.confpairs)),
        "sim_trk": [float(v) for v in t.cr.trk], "sim_tas": [float(v) for v in t.cr.tas],
        "ours_trk": [float(v) for v in resolver_out[0]],
        "ours_gs": [float(v) for v in resolver_out[1]],
        "sim_margin": float(t.cr.resofach),
    }))
""")


def test_adapter_gives_bluesky_simulators_own_mvp_resolution():
    # no skip: the test extra installs splinecas[peers]; a missing BlueSky is a failure
    assert importlib.util.find_spec("bluesky") is not None, "install splinecas[peers]"
    done = subprocess.run([sys.executable, "-c", _SCRIPT], capture_output=True, text=True,
                          timeout=900, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["sim_pairs"] and out["sim_pairs"] == out["ours_pairs"]
    assert out["sim_margin"] == 1.05                         # the adapter's default
    in_conflict = sorted({p[0] for p in out["sim_pairs"]})
    index = {"A1": 0, "A2": 1, "A3": 2}
    for name in in_conflict:
        i = index[name]
        assert out["ours_trk"][i] == pytest.approx(out["sim_trk"][i], abs=1e-6)
        assert out["ours_gs"][i] == pytest.approx(out["sim_tas"][i], abs=1e-6)
