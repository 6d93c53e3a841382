"""How long a replay page takes to open in headless Chromium, against a trivial plotly page.

Usage::

    python benchmarks/replay_load.py OUT_DIR/replay.html [--runs 5] [--peer-3d] [--peer-full]
        [--also OTHER/replay.html]

What is measured
----------------
Two times, from navigation start (``performance.timeOrigin``; the page's
``performance.now()`` counts from it):

- **usable**: the replay page draws its 2-D panels first and sets ``window.replayReadyMs``
  when ``Plotly.newPlot`` of the panels has resolved and two animation frames have passed:
  the panels, the slider and the play button are on screen and work;
- **3-D drawn**: the page then draws the 3-D view (WebGL) and sets ``window.replaySceneMs``
  when that ``Plotly.newPlot`` has resolved and two more animation frames have passed.

and the **longest main-thread task** that started after "usable" (a ``PerformanceObserver``
of ``longtask`` entries, installed before the page runs): mostly the 3-D view's set-up, the
longest a slider move made in that window waits. Each load is **fresh**: a new Chromium with
a new, empty profile (no HTTP or V8 code cache), as a user opening the file the first time.

**Peer**: a trivial page (one 2-D scatter of three points) with the *same* plotly.js as the
replay embeds (cut out of the replay file itself), timed the same way. The loads alternate
peer / replay, so both see the same machine load; the ratio replay/peer is the number that
travels between machines (the machine this was written on has 2 cores, shared). With
``--peer-3d`` a second peer (one 3-D line) is timed too: the fixed cost of a WebGL scene;
with ``--peer-full`` a third, the trivial 2-D page with plotly's *full* bundle (what
``plotly.io.to_html`` embeds): a yardstick that stays the same when the replay's bundle
changes, for comparing pages with different bundles.

The page's own marks (``performance.mark``: ``replay:plotly-js`` when plotly.js has been
evaluated, ``replay:interactive``, ``replay:scene-newplot``, ``replay:scene``) show where the
time goes; the plotly.js one is printed.

Prints medians over ``--runs`` fresh loads (default 5), the file sizes and the load average.
No assertion: this is a measurement, not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import re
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
    performance.mark("replay:newplot");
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


def plotly_js_of(page: str) -> str:
    """The inline plotly.js of a page (the largest inline script)."""
    scripts = re.findall(r"<script[^>]*>(.*?)</script>", page, flags=re.S)
    return max(scripts, key=len)


def peer_page(plotly_js: str, kind: str) -> str:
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


def fresh_load(path: Path) -> dict[str, float]:
    """One load in a new browser with a new profile: the times and the marks, ms.

    ``ready``: the page is usable (``window.replayReadyMs``: the 2-D panels and the controls
    on screen); ``scene``: the 3-D view drawn too (``window.replaySceneMs``; a page without a
    deferred 3-D view, as the peers, counts as drawn when ready); ``blocked``: the longest
    main-thread task that started after ``ready`` (a slider move waits at most that long).
    """
    with tempfile.TemporaryDirectory(prefix="replay-bench-", ignore_cleanup_errors=True) as tmp:
        browser = Browser(Path(tmp) / "profile")
        try:
            browser.call("Page.addScriptToEvaluateOnNewDocument", source=_LONG_TASKS)
            since = len(browser.events)
            browser.call("Page.navigate", url=path.resolve().as_uri())
            browser.wait_event("Page.loadEventFired", 120.0, since)
            browser.evaluate("window.replayReady.then(() => true)", await_promise=True)
            browser.evaluate("(window.replaySceneReady || window.replayReady).then(() => true)",
                             await_promise=True)
            out = {"ready": float(browser.evaluate("window.replayReadyMs"))}
            out["scene"] = float(browser.evaluate("window.replaySceneMs || window.replayReadyMs"))
            tasks = json.loads(browser.evaluate("JSON.stringify(window.__longTasks)"))
            out["blocked"] = max([d for start, d in tasks if start >= out["ready"]], default=0.0)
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
                        help="also time the trivial page with plotly's full bundle")
    parser.add_argument("--also", type=Path, action="append", default=[], metavar="PAGE",
                        help="another replay page to time in the same runs (e.g. the one an "
                             "earlier version wrote); repeatable")
    args = parser.parse_args(argv)
    pages = {"replay": args.page, **{f"also-{n + 1}": p for n, p in enumerate(args.also)}}
    page = args.page.read_text(encoding="utf-8")
    js = plotly_js_of(page)
    kinds = ["2d"] + ["3d"] * args.peer_3d + ["full"] * args.peer_full
    with tempfile.TemporaryDirectory(prefix="replay-peer-") as tmp:
        peers = {k: Path(tmp) / f"peer-{k}.html" for k in kinds}
        for k, p in peers.items():
            if k == "full":
                from plotly.offline import get_plotlyjs

                p.write_text(peer_page(get_plotlyjs(), "2d"), encoding="utf-8")
            else:
                p.write_text(peer_page(js, k), encoding="utf-8")
        loads: dict[str, list[dict[str, float]]] = {**{name: [] for name in pages},
                                                    **{k: [] for k in kinds}}
        load_avg = []
        for run in range(args.runs):
            load_avg.append(os.getloadavg()[0])
            for k, p in peers.items():
                loads[k].append(fresh_load(p))
            for name, path in pages.items():
                loads[name].append(fresh_load(path))
            print(f"run {run + 1}: "
                  + ", ".join(f"{name} usable {loads[name][-1]['ready']:.0f} ms, 3-D drawn "
                              f"{loads[name][-1]['scene']:.0f} ms" for name in pages) + ", "
                  + ", ".join(f"peer-{k} {loads[k][-1]['ready']:.0f} ms" for k in kinds),
                  flush=True)
        peer_size = peers["2d"].stat().st_size

    def med(name: str, key: str) -> float:
        vals = [d[key] for d in loads[name] if key in d]
        return statistics.median(vals) if vals else float("nan")

    print()
    for name, path in pages.items():
        print(f"{name}: {path}: {path.stat().st_size:,} bytes")
    print(f"(plotly.js {len(js.encode()):,} bytes; peer page {peer_size:,} bytes)")
    print(f"load average (1 min) during the runs: {min(load_avg):.2f}-{max(load_avg):.2f}, "
          f"{os.cpu_count()} cores")
    print(f"medians of {args.runs} fresh loads, ms from navigation start:")
    keys = ["replay:plotly-js", "ready", "scene", "blocked"]
    heads = ["plotly.js", "usable", "3-D drawn", "longest task"]
    print("  (usable: 2-D panels and controls on screen; 3-D drawn: the WebGL view too; "
          "longest task: the longest main-thread task after usable)")
    print(f"  {'page':<10}" + "".join(f"{h:>14}" for h in heads))
    for name in [*pages, *kinds]:
        label = name if name in pages else f"peer-{name}"
        print(f"  {label:<10}" + "".join(f"{med(name, k):>14.0f}" for k in keys))
    for name, (when, key) in ((n, w) for n in pages
                              for w in (("usable", "ready"), ("3-D drawn", "scene"))):
        ratio = med(name, key) / med("2d", "ready")
        line = (f"{name} {when}: {med(name, key) / 1000:.2f} s; ratio to the trivial 2-D "
                f"page ({med('2d', 'ready') / 1000:.2f} s) {ratio:.2f}")
        for k, what in (("3d", "bare 3-D page"), ("full", "2-D page, full bundle")):
            if k in kinds:
                line += f", to the {what} {med(name, key) / med(k, 'ready'):.2f}"
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
