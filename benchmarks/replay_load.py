"""How long a replay page takes to open in headless Chromium, against a trivial plotly page.

Usage::

    python benchmarks/replay_load.py OUT_DIR/replay.html [--runs 5] [--peer-3d] [--devtools]
        [--also OTHER/replay.html]

What is measured
----------------
Three times, from navigation start (``performance.timeOrigin``; the page's
``performance.now()`` counts from it), on a **fresh** load each (a new Chromium with a new,
empty profile: no HTTP or V8 code cache, as a user opening the file the first time):

- **3-D drawn**: the page's script has drawn the 3-D view (its own 2-D canvas drawing) and
  two animation frames have passed: the view, the slider and the play button are on screen
  and work (``window.replaySceneMs``, mark ``replay:scene``);
- **plotly.js**: plotly.js has been unpacked and evaluated (mark ``replay:plotly-js``);
- **whole page drawn**: the 2-D panels too (``window.replayReadyMs``, mark
  ``replay:interactive``): the page is complete.

and the **longest main-thread task** (a ``PerformanceObserver`` of ``longtask`` entries,
installed before the page runs): how long a slider move may wait while the page opens.

**Peers**, timed the same way in the same runs, alternating with the replay so that all see
the same machine load: a trivial page (one 2-D scatter of three points) with plotly's bundle
inline, as ``plotly.io.to_html`` writes it, and with ``--peer-3d`` a bare plotly 3-D page (one
3-D line: plotly's WebGL scene alone). The ratio replay / trivial page is the number that
travels between machines (the machine this was written on has 2 cores, shared).

By default the browser runs **without** the DevTools ``Runtime``, ``Log`` and ``Network``
domains (errors are read from the page instead): with them on, plotly.js takes about 0.7 s
longer to evaluate (a trace shows V8 re-parsing it to collect source positions for stack
traces), which a user without DevTools attached does not see. ``--devtools`` turns them on
(as the browser tests do, and as the numbers of earlier versions of this script were
measured).

Prints medians over ``--runs`` fresh loads (default 5), the file sizes and the load average.
No assertion: this is a measurement, not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_replay_browser import Browser  # the tests' DevTools client

_READY = """
<script>
(function () {
  var gd = document.getElementById("peer");
  Plotly.newPlot(gd, TRACES, {height: 400}).then(function () {
    return new Promise(function (r) { requestAnimationFrame(function () {
      requestAnimationFrame(r); }); });
  }).then(function () { window.replayReadyMs = performance.now(); });
  window.replayReady = new Promise(function (r) {
    (function poll() { if (window.replayReadyMs) { r(); } else { setTimeout(poll, 5); } })();
  });
})();
</script>
"""

PEERS = {
    "2d": '[{"x": [0, 1, 2], "y": [0, 1, 0], "type": "scatter"}]',
    "3d": '[{"x": [0, 1, 2], "y": [0, 1, 0], "z": [0, 0, 1], "type": "scatter3d", '
          '"mode": "lines"}]',
}


def peer_page(plotly_js: str, kind: str) -> str:
    """A trivial page of ``kind`` (``"2d"`` or ``"3d"``) with ``plotly_js`` inline."""
    return ("<!DOCTYPE html><html><head><meta charset='utf-8'></head><body>"
            f"<script>{plotly_js}</script><script>performance.mark('replay:plotly-js')"
            "</script><div id='peer'></div>" + _READY.replace("TRACES", PEERS[kind])
            + "</body></html>")


_LONG_TASKS = """
window.__longTasks = [];
new PerformanceObserver(function (list) {
  list.getEntries().forEach(function (e) { window.__longTasks.push([e.startTime, e.duration]); });
}).observe({type: "longtask", buffered: true});
"""


def fresh_load(path: Path, devtools: bool = False) -> dict[str, float]:
    """One load in a new browser with a new profile: the times and the marks, ms.

    ``ready``: the whole page is drawn (``window.replayReadyMs``); ``scene``: the 3-D view
    is drawn (``window.replaySceneMs``; a page without one, as the 2-D peer, counts it as
    ``ready``); ``blocked``: the longest main-thread task while the page opened.
    """
    with tempfile.TemporaryDirectory(prefix="replay-bench-", ignore_cleanup_errors=True) as tmp:
        browser = Browser(Path(tmp) / "profile", inspect=devtools)
        try:
            browser.call("Page.addScriptToEvaluateOnNewDocument", source=_LONG_TASKS)
            since = len(browser.events)
            browser.call("Page.navigate", url=path.resolve().as_uri())
            browser.wait_event("Page.loadEventFired", 120.0, since)
            browser.evaluate("window.replayReady.then(() => true)", await_promise=True)
            out = {"ready": float(browser.evaluate("window.replayReadyMs"))}
            out["scene"] = float(browser.evaluate("window.replaySceneMs || window.replayReadyMs"))
            tasks = json.loads(browser.evaluate("JSON.stringify(window.__longTasks)"))
            out["blocked"] = max([d for _, d in tasks], default=0.0)
            marks = browser.evaluate(
                "JSON.stringify(performance.getEntriesByType('mark').map("
                "m => [m.name, m.startTime]))")
            out.update({name: float(ms) for name, ms in json.loads(marks)})
            errors = browser.errors()
            if errors:
                raise RuntimeError(f"{path}: console errors: {errors}")
            return out
        finally:
            browser.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("page", type=Path, help="a replay.html")
    parser.add_argument("--runs", type=int, default=5, help="fresh loads of each page")
    parser.add_argument("--peer-3d", action="store_true", help="also time a bare 3-D page")
    parser.add_argument("--peer-full", action="store_true",
                        help="(kept for old command lines: the trivial page always has "
                             "plotly's full bundle)")
    parser.add_argument("--devtools", action="store_true",
                        help="time with the DevTools Runtime/Log/Network domains on")
    parser.add_argument("--also", type=Path, action="append", default=[], metavar="PAGE",
                        help="another replay page to time in the same runs (e.g. the one an "
                             "earlier version wrote); repeatable")
    args = parser.parse_args(argv)
    from splinecas.replay import plotly_js

    plotly_source, _ = plotly_js()
    pages = {"replay": args.page, **{f"also-{n + 1}": p for n, p in enumerate(args.also)}}
    kinds = ["2d"] + ["3d"] * args.peer_3d
    with tempfile.TemporaryDirectory(prefix="replay-peer-") as tmp:
        peers = {k: Path(tmp) / f"peer-{k}.html" for k in kinds}
        for k, p in peers.items():
            p.write_text(peer_page(plotly_source, k), encoding="utf-8")
        loads: dict[str, list[dict[str, float]]] = {**{name: [] for name in pages},
                                                    **{k: [] for k in kinds}}
        load_avg = []
        for run in range(args.runs):
            load_avg.append(os.getloadavg()[0])
            for k, p in peers.items():
                loads[k].append(fresh_load(p, args.devtools))
            for name, path in pages.items():
                loads[name].append(fresh_load(path, args.devtools))
            print(f"run {run + 1} (load {load_avg[-1]:.2f}): "
                  + ", ".join(f"{name} 3-D {loads[name][-1]['scene']:.0f} ms, whole "
                              f"{loads[name][-1]['ready']:.0f} ms" for name in pages) + ", "
                  + ", ".join(f"peer-{k} {loads[k][-1]['ready']:.0f} ms" for k in kinds),
                  flush=True)
        peer_size = peers["2d"].stat().st_size

    def med(name: str, key: str) -> float:
        vals = [d[key] for d in loads[name] if key in d]
        return statistics.median(vals) if vals else float("nan")

    print()
    for name, path in pages.items():
        print(f"{name}: {path}: {path.stat().st_size:,} bytes")
    print(f"(trivial peer page {peer_size:,} bytes: plotly.js inline)")
    print(f"load average (1 min) during the runs: {min(load_avg):.2f}-{max(load_avg):.2f}, "
          f"{os.cpu_count()} cores; DevTools domains {'on' if args.devtools else 'off'}")
    print(f"medians of {args.runs} fresh loads, ms from navigation start:")
    keys = ["scene", "replay:plotly-js", "ready", "blocked"]
    heads = ["3-D drawn", "plotly.js", "whole page", "longest task"]
    print(f"  {'page':<10}" + "".join(f"{h:>14}" for h in heads))
    for name in [*pages, *kinds]:
        label = name if name in pages else f"peer-{name}"
        print(f"  {label:<10}" + "".join(f"{med(name, k):>14.0f}" for k in keys))
    for name, (when, key) in ((n, w) for n in pages
                              for w in (("3-D view drawn", "scene"), ("whole page drawn",
                                                                      "ready"))):
        ratio = med(name, key) / med("2d", "ready")
        line = (f"{name} {when}: {med(name, key) / 1000:.2f} s; ratio to the trivial plotly "
                f"page ({med('2d', 'ready') / 1000:.2f} s) {ratio:.2f}")
        if "3d" in kinds:
            line += f", to the bare 3-D plotly page {med(name, key) / med('3d', 'ready'):.2f}"
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
