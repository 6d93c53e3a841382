"""The replay page in a real browser: headless Chromium driven over the DevTools protocol.

These tests FAIL (never skip) when Chromium cannot start: CI installs Debian's ``chromium``
(``.ci/run``). Set ``SPLINECAS_CHROMIUM`` to use another binary. The browser gets a fresh
profile and no network (it must not need one: the page is self-contained).

The driver is a small client of the Chrome DevTools Protocol over a websocket
(``websocket-client``, in the ``test`` extra): no browser download, no driver binary whose
version must match the browser's.
"""

from __future__ import annotations

import base64
import io
import json
import os
import shutil
import subprocess
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import websocket
from test_plotting import synthetic_result
from test_replay import fake_plans, manoeuvring

from splinecas import replay
from splinecas.replay import ReplayData, write_replay_html

CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync",
                  "--window-size=1400,900", "--remote-debugging-port=0")


def chromium_binary() -> str:
    found = os.environ.get("SPLINECAS_CHROMIUM") or shutil.which("chromium") \
        or shutil.which("chromium-browser")
    if not found:
        pytest.fail("Chromium is not installed (apt-get install chromium; .ci/run does it); "
                    "the browser tests need it", pytrace=False)
    return found


_CATCH_ERRORS = """
window.__replayErrors = [];
window.addEventListener("error", function (e) { window.__replayErrors.push(String(e.message)); });
window.addEventListener("unhandledrejection", function (e) {
  window.__replayErrors.push(String(e.reason)); });
(function () { var err = console.error; console.error = function () {
  window.__replayErrors.push(Array.prototype.map.call(arguments, String).join(" "));
  return err.apply(console, arguments); }; })();
"""


class Browser:
    """One headless Chromium and a DevTools session on its first page.

    With ``inspect`` (the tests), the DevTools ``Runtime``, ``Log`` and ``Network`` domains
    are on: console messages, exceptions and requests are recorded as events. They slow the
    page down (plotly.js takes about 0.7 s longer to evaluate: a trace shows V8 re-parsing
    it to collect source positions for stack traces), so ``benchmarks/replay_load.py`` times
    pages without them (``inspect=False``) and reads the errors from the page
    (``window.__replayErrors``).
    """

    def __init__(self, profile: Path, inspect: bool = True) -> None:
        self.proc = subprocess.Popen(
            [chromium_binary(), *CHROMIUM_FLAGS, f"--user-data-dir={profile}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        port_file = profile / "DevToolsActivePort"
        deadline = time.monotonic() + 30.0
        while not port_file.is_file() or len(port_file.read_text().split()) < 2:
            if self.proc.poll() is not None or time.monotonic() > deadline:
                err = self.proc.stderr.read().decode(errors="replace")[-2000:] \
                    if self.proc.poll() is not None else "(timed out)"
                self.close()
                pytest.fail(f"Chromium did not start: {err}", pytrace=False)
            time.sleep(0.05)
        port = int(port_file.read_text().split()[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
            pages = [p for p in json.load(r) if p.get("type") == "page"]
        self.ws = websocket.create_connection(pages[0]["webSocketDebuggerUrl"], timeout=30,
                                              suppress_origin=True)
        self._id = 0
        self.events: list[dict] = []
        self.inspect = inspect
        for method in ("Page.enable", "Runtime.enable", "Log.enable", "Network.enable"):
            if inspect or method == "Page.enable":
                self.call(method)
        if not inspect:
            self.call("Page.addScriptToEvaluateOnNewDocument", source=_CATCH_ERRORS)

    def call(self, method: str, **params):
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self.events.append(msg)

    def wait_event(self, method: str, timeout_s: float = 30.0, since: int = 0) -> dict:
        """The first event ``method`` from ``self.events[since:]`` on, waiting for it."""
        for ev in self.events[since:]:
            if ev.get("method") == method:
                return ev
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = json.loads(self.ws.recv())
            self.events.append(msg)
            if msg.get("method") == method:
                return msg
        raise TimeoutError(method)

    def evaluate(self, expression: str, await_promise: bool = False):
        res = self.call("Runtime.evaluate", expression=expression, returnByValue=True,
                        awaitPromise=await_promise)
        if "exceptionDetails" in res:
            raise RuntimeError(f"{expression}: {res['exceptionDetails']}")
        return res["result"].get("value")

    def errors(self) -> list[str]:
        if not self.inspect:
            return list(self.evaluate("window.__replayErrors || []") or [])
        out = []
        for ev in self.events:
            m, p = ev.get("method"), ev.get("params", {})
            if m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                out.append(" ".join(str(a.get("value", a.get("description")))
                                    for a in p.get("args", [])))
            elif m == "Runtime.exceptionThrown":
                out.append(str(p.get("exceptionDetails", {}).get("exception", {})
                               .get("description", p)))
            elif m == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
                out.append(p["entry"].get("text", ""))
        return out

    def requested_urls(self) -> list[str]:
        return [ev["params"]["request"]["url"] for ev in self.events
                if ev.get("method") == "Network.requestWillBeSent"]

    def screenshot(self) -> np.ndarray:
        from PIL import Image

        png = base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])
        return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))

    def close(self) -> None:
        try:
            if getattr(self, "ws", None) is not None:
                self.ws.close()
        finally:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()


def open_replay(browser: Browser, path: Path, hold_panels: bool = False) -> tuple[float, float]:
    """Navigate to the page and wait until its script has drawn the 3-D view and (unless
    ``hold_panels``: the page is told to wait for ``replayDrawPanels()`` before it runs
    plotly.js) the 2-D panels; the times they were on screen, s (the panels' NaN when
    held)."""
    if hold_panels:
        browser.call("Page.addScriptToEvaluateOnNewDocument",
                     source="window.replayHoldPanels = true;")
    since = len(browser.events)
    browser.call("Page.navigate", url=path.resolve().as_uri())
    browser.wait_event("Page.loadEventFired", 60.0, since)
    browser.evaluate("window.replaySceneReady.then(() => true)", await_promise=True)
    scene = float(browser.evaluate("window.replaySceneMs")) / 1000.0
    if hold_panels:
        return scene, float("nan")
    browser.evaluate("window.replayReady.then(() => true)", await_promise=True)
    return scene, float(browser.evaluate("window.replayReadyMs")) / 1000.0


PANELS = "document.getElementById('replay-panels')"
DRAWN = "JSON.stringify(window.replayView.drawn())"
AIRCRAFT_RGB = np.array([0x1F, 0x77, 0xB4])


@pytest.fixture
def browser(tmp_path):
    b = Browser(tmp_path / "profile")
    yield b
    b.close()


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    import dataclasses

    result = synthetic_result("paper-b")
    result = manoeuvring(dataclasses.replace(result, plans=fake_plans(result)))
    data = ReplayData.from_result(result)
    return write_replay_html(data, tmp_path_factory.mktemp("replay") / "replay.html"), data


def non_blank(img: np.ndarray) -> tuple[float, int]:
    """Fraction of pixels that are not the background, and the number of distinct colours."""
    flat = img.reshape(-1, 3)
    background = np.median(flat, axis=0)
    differs = np.any(np.abs(flat.astype(int) - background.astype(int)) > 24, axis=1)
    colours = np.unique(flat[::7] // 16, axis=0).shape[0]
    return float(differs.mean()), int(colours)


def slide_to(browser: Browser, k: int) -> None:
    """Move the slider as a user does (value, then an ``input`` event) and let it draw."""
    browser.evaluate(f"(function(){{var s=document.getElementById('replay-time');"
                     f"s.value='{k}';s.dispatchEvent(new Event('input'));}})()")
    browser.evaluate("new Promise(r => setTimeout(r, 300))", await_promise=True)


def on_screen(browser: Browser, p) -> tuple[float, float]:
    """Where the page draws the world point ``p``, in CSS pixels of the viewport."""
    return tuple(json.loads(browser.evaluate(
        f"JSON.stringify((function(){{var s=window.replayView.project({json.dumps(list(p))}),"
        f"o=window.replayView.canvasOffset();return [s[0]+o[0],s[1]+o[1]];}})())")))


def drawn_in(img: np.ndarray, xy, rgb: np.ndarray, dpr: float, tol: int = 40) -> bool:
    """Whether a pixel of colour ``rgb`` lies within 3 CSS pixels of ``xy``."""
    x, y = (round(v * dpr) for v in xy)
    win = img[max(0, y - 3):y + 4, max(0, x - 3):x + 4].astype(int)
    return bool((np.abs(win - rgb).max(axis=2) < tol).any())


def test_replay_renders_in_chromium_and_the_slider_moves_it(browser, page, tmp_path):
    path, data = page
    scene_s, whole_s = open_replay(browser, path)
    assert scene_s <= whole_s
    assert browser.errors() == []
    # offline: the page asked for nothing but itself (and in-page data: plotly.js unpacked)
    urls = browser.requested_urls()
    assert path.resolve().as_uri() in urls
    assert all(u.startswith(("file:", "data:", "blob:")) for u in urls), urls
    # the 3-D view's canvas fills its box, and the 2-D panels were drawn by plotly
    size = json.loads(browser.evaluate("JSON.stringify((function(){var c=document."
                                       "getElementById('replay-scene');return [c.width, "
                                       "c.height];})())"))
    assert size[0] > 400 and size[1] > 400
    assert browser.evaluate("document.querySelectorAll('#replay-panels .xy .scatterlayer "
                            ".trace').length") >= 5
    assert browser.evaluate("document.getElementById('replay-panels-note').hidden") is True
    assert browser.evaluate("document.body.dataset.replay") == "ready"
    n = int(browser.evaluate("+document.getElementById('replay-time').max")) + 1
    assert n > 100
    # on opening, the first frame is drawn: the plan made at t = 0 from its start, the label
    t0, _, plan0 = data.plans[0]
    assert t0 == pytest.approx(0.0)
    opened = json.loads(browser.evaluate(DRAWN))
    assert len(opened["plan"]) == plan0.shape[0]
    assert opened["plan"][0] == pytest.approx(plan0[0], abs=0.2)
    assert browser.evaluate("document.getElementById('replay-label').textContent") == \
        "t = 0.0 s"
    # the page's own timing marks, in order (benchmarks/replay_load.py reads them)
    marks = json.loads(browser.evaluate("JSON.stringify(performance.getEntriesByType('mark')"
                                        ".map(m => m.name))"))
    assert marks == ["replay:scene", "replay:plotly-js", "replay:interactive"]
    cursors = "JSON.stringify(" + PANELS + ".layout.shapes.map(s => s.x0))"
    cursor0 = json.loads(browser.evaluate(cursors))
    shot0 = browser.screenshot()
    dpr = float(browser.evaluate("window.devicePixelRatio"))
    # the aircraft (blue diamond) is on screen where the view says it drew it
    assert drawn_in(shot0, on_screen(browser, opened["aircraft"]), AIRCRAFT_RGB, dpr)
    slide_to(browser, n // 2)
    after = json.loads(browser.evaluate(DRAWN))
    # the aircraft and the first zone moved to where they were at the middle frame
    t_mid = float(browser.evaluate(f"JSON.parse(document.getElementById('replay-data')"
                                   f".textContent).t[{n // 2}]"))
    assert after["t"] == pytest.approx(t_mid)
    i = int(np.argmin(np.abs(data.t_s - t_mid)))
    assert after["aircraft"] == pytest.approx(data.position_m[i], abs=0.2)
    assert opened["aircraft"] == pytest.approx(data.position_m[0], abs=0.2)
    zone0, zone1 = opened["zones"][0], after["zones"][0]
    assert zone1["c"] == pytest.approx(data.obstacle_positions_m[0, i], abs=0.2)
    assert abs(zone1["c"][0] - zone0["c"][0]) > 100.0 and zone1["r"] == 200.0
    # the time cursor of every 2-D panel moved to that time
    assert cursor0 == [pytest.approx(0.0)] * 4
    assert json.loads(browser.evaluate(cursors)) == [pytest.approx(t_mid)] * 4
    # the plan in force: the last plan made at or before t, from the aircraft's time onwards
    t0s = np.array([pl[0] for pl in data.plans])
    j = int(np.nonzero(t0s <= t_mid + 1e-9)[0][-1])
    t0, dt, plan_pos = data.plans[j]
    first = int(np.floor((t_mid - t0) / dt + 1e-9))
    assert len(after["plan"]) == plan_pos.shape[0] - first
    assert after["plan"][0] == pytest.approx(plan_pos[first], abs=0.2)
    # the latest report of intruder1 joined to its true position
    rt, rp = data.reported["intruder1"]
    r = int(np.nonzero(rt <= t_mid + 1e-9)[0][-1])
    link = after["links"][0]
    assert link["k"] == 0
    assert link["q"] == pytest.approx(rp[r], abs=0.2)
    assert link["c"] == pytest.approx(data.obstacle_positions_m[0, i], abs=0.2)
    label = browser.evaluate("document.getElementById('replay-label').textContent")
    assert label == f"t = {t_mid:.1f} s"
    shot1 = browser.screenshot()
    fraction, colours = non_blank(shot1)
    assert fraction > 0.01 and colours > 20, (fraction, colours)
    # the 3-D view (left) holds coloured pixels: the zones, tracks and aircraft
    left = shot1[:, : int(0.55 * shot1.shape[1])].astype(int)
    saturated = (left.max(axis=2) - left.min(axis=2)) > 60
    assert saturated.mean() > 0.005, saturated.mean()
    assert drawn_in(shot1, on_screen(browser, after["aircraft"]), AIRCRAFT_RGB, dpr)
    zone_rgb = np.array([0xFF, 0x7F, 0x0E])               # intruder1's centre: a dot
    assert drawn_in(shot1, on_screen(browser, zone1["c"]), zone_rgb, dpr)
    # the pixels changed where the plot is
    changed = np.any(shot0.astype(int) != shot1.astype(int), axis=2).mean()
    assert changed > 0.002
    assert browser.errors() == []
    print(f"replay: 3-D view drawn after {scene_s:.2f} s, whole page after {whole_s:.2f} s")
    # generous: CI machines are shared; the paper-b goal (2 s) is measured in docs/replay.md
    assert whole_s < 30.0


def test_play_button_advances_the_time(browser, page):
    path, _ = page
    open_replay(browser, path)
    start = json.loads(browser.evaluate(DRAWN))["aircraft"]
    browser.evaluate("document.getElementById('replay-speed').value='30';"
                     "document.getElementById('replay-play').click()")
    browser.evaluate("new Promise(r => setTimeout(r, 700))", await_promise=True)
    value = int(browser.evaluate("+document.getElementById('replay-time').value"))
    browser.evaluate("document.getElementById('replay-play').click()")     # pause
    assert value > 0
    assert browser.evaluate("document.getElementById('replay-play').textContent").endswith(
        "play")
    # playing moved the 3-D aircraft too
    assert json.loads(browser.evaluate(DRAWN))["aircraft"] != start
    assert browser.errors() == []


def test_the_3d_view_turns_and_tells_what_is_under_the_pointer(browser, page):
    path, _ = page
    open_replay(browser, path)
    aircraft = json.loads(browser.evaluate(DRAWN))["aircraft"]
    x, y = on_screen(browser, aircraft)
    # hover: the aircraft's time and altitude
    browser.call("Input.dispatchMouseEvent", type="mouseMoved", x=x, y=y)
    browser.evaluate("new Promise(r => setTimeout(r, 100))", await_promise=True)
    assert browser.evaluate("document.getElementById('replay-tip').hidden") is False
    assert browser.evaluate("document.getElementById('replay-tip').textContent").startswith(
        "aircraft at t = 0.0 s")
    # drag to rotate: the same point is drawn elsewhere
    cx, cy = 300.0, 400.0
    browser.call("Input.dispatchMouseEvent", type="mousePressed", x=cx, y=cy, button="left",
                 clickCount=1)
    for step in range(1, 6):
        browser.call("Input.dispatchMouseEvent", type="mouseMoved", x=cx + 20 * step,
                     y=cy + 8 * step, button="left", buttons=1)
    browser.call("Input.dispatchMouseEvent", type="mouseReleased", x=cx + 100, y=cy + 40,
                 button="left", clickCount=1)
    browser.evaluate("new Promise(r => requestAnimationFrame(() => r()))", await_promise=True)
    moved = on_screen(browser, aircraft)
    assert abs(moved[0] - x) + abs(moved[1] - y) > 5.0
    # double-click puts the camera back
    browser.call("Input.dispatchMouseEvent", type="mousePressed", x=cx, y=cy, button="left",
                 clickCount=2)
    browser.call("Input.dispatchMouseEvent", type="mouseReleased", x=cx, y=cy, button="left",
                 clickCount=2)
    browser.evaluate("new Promise(r => requestAnimationFrame(() => r()))", await_promise=True)
    assert on_screen(browser, aircraft) == pytest.approx((x, y), abs=0.5)
    # the legend hides a layer: the plan in force is no longer drawn in black
    plan = json.loads(browser.evaluate(DRAWN))["plan"]
    ahead = on_screen(browser, plan[len(plan) // 2])
    dpr = float(browser.evaluate("window.devicePixelRatio"))
    plan_rgb = np.array([int(replay._PLAN[i:i + 2], 16) for i in (1, 3, 5)])
    assert drawn_in(browser.screenshot(), ahead, plan_rgb, dpr)
    browser.evaluate("document.querySelector('#replay-legend [data-layer=plan]').click()")
    browser.evaluate("new Promise(r => requestAnimationFrame(() => r()))", await_promise=True)
    assert browser.evaluate("document.querySelector('#replay-legend [data-layer=plan]')"
                            ".classList.contains('off')") is True
    assert not drawn_in(browser.screenshot(), ahead, plan_rgb, dpr)
    assert browser.errors() == []


def test_the_3d_view_works_before_plotly_and_the_panels_open_at_the_sliders_time(
        browser, page):
    """The 3-D view and the controls work before plotly.js has run; a slider move made then
    is where the 2-D panels open."""
    path, data = page
    open_replay(browser, path, hold_panels=True)
    assert browser.evaluate("document.body.dataset.replay") == "scene"
    assert browser.evaluate("typeof window.Plotly") == "undefined"
    assert browser.evaluate("document.getElementById('replay-panels-note').hidden") is False
    assert browser.evaluate("document.querySelectorAll('#replay-panels .xy').length") == 0
    n = int(browser.evaluate("+document.getElementById('replay-time').max")) + 1
    k = (3 * n) // 4
    slide_to(browser, k)
    t_k = float(browser.evaluate(f"JSON.parse(document.getElementById('replay-data')"
                                 f".textContent).t[{k}]"))
    assert browser.evaluate("document.getElementById('replay-label').textContent") == \
        f"t = {t_k:.1f} s"
    i = int(np.argmin(np.abs(data.t_s - t_k)))
    assert json.loads(browser.evaluate(DRAWN))["aircraft"] == pytest.approx(
        data.position_m[i], abs=0.2)
    assert browser.evaluate("window.replayView.frame()") == k
    browser.evaluate("window.replayDrawPanels()", await_promise=True)
    browser.evaluate("window.replayReady.then(() => true)", await_promise=True)
    assert browser.evaluate("document.body.dataset.replay") == "ready"
    cursors = json.loads(browser.evaluate("JSON.stringify(" + PANELS
                                          + ".layout.shapes.map(s => s.x0))"))
    assert cursors == [pytest.approx(t_k)] * 4
    assert browser.evaluate("document.querySelectorAll('#replay-panels .xy .scatterlayer "
                            ".trace').length") >= 5
    assert browser.errors() == []


def test_a_run_without_obstacles_or_plans_opens_without_errors(browser, tmp_path):
    from splinecas.simulation import SimulationResult

    r = synthetic_result("paper-b")
    empty = SimulationResult(_without_obstacles(r.scenario), r.t_s, r.state, r.inputs,
                             r.replans)
    path = write_replay_html(ReplayData.from_result(empty), tmp_path / "replay.html")
    scene_s, whole_s = open_replay(browser, path)
    assert scene_s <= whole_s
    browser.evaluate("window.replayDraw(50).then(() => true)", await_promise=True)
    assert browser.evaluate("document.getElementById('replay-label').textContent") != \
        "t = 0.0 s"
    assert json.loads(browser.evaluate(DRAWN))["zones"] == []
    assert browser.errors() == []


def test_the_benchmarks_uninspected_browser_reads_the_pages_errors(tmp_path):
    """``benchmarks/replay_load.py`` times pages without the DevTools domains; the errors
    then come from the page itself."""
    bad = tmp_path / "bad.html"
    bad.write_text("<!DOCTYPE html><html><body><script>console.error('boom');"
                   "null.x;</script></body></html>", encoding="utf-8")
    b = Browser(tmp_path / "profile", inspect=False)
    try:
        since = len(b.events)
        b.call("Page.navigate", url=bad.resolve().as_uri())
        b.wait_event("Page.loadEventFired", 60.0, since)
        errors = b.errors()
    finally:
        b.close()
    assert errors[0] == "boom" and "null" in errors[1]


def _without_obstacles(scenario):
    import dataclasses

    return dataclasses.replace(scenario, obstacles=())
