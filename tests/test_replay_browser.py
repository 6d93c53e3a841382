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


class Browser:
    """One headless Chromium and a DevTools session on its first page."""

    def __init__(self, profile: Path) -> None:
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
        for method in ("Page.enable", "Runtime.enable", "Log.enable", "Network.enable"):
            self.call(method)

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


def open_replay(browser: Browser, path: Path, hold_scene: bool = False) -> tuple[float, float]:
    """Navigate to the page and wait until its script has drawn the 2-D panels and (unless
    ``hold_scene``: the page is told to wait for ``replayDrawScene()``) the 3-D view; the
    times they were on screen, s (the 3-D one NaN when held)."""
    if hold_scene:
        browser.call("Page.addScriptToEvaluateOnNewDocument",
                     source="window.replayHoldScene = true;")
    since = len(browser.events)
    browser.call("Page.navigate", url=path.resolve().as_uri())
    browser.wait_event("Page.loadEventFired", 60.0, since)
    browser.evaluate("window.replayReady.then(() => true)", await_promise=True)
    usable = float(browser.evaluate("window.replayReadyMs")) / 1000.0
    if hold_scene:
        return usable, float("nan")
    browser.evaluate("window.replaySceneReady.then(() => true)", await_promise=True)
    return usable, float(browser.evaluate("window.replaySceneMs")) / 1000.0


SCENE = "document.getElementById('replay-scene')"
PANELS = "document.getElementById('replay-panels')"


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


def test_replay_renders_in_chromium_and_the_slider_moves_it(browser, page, tmp_path):
    path, data = page
    usable, scene_s = open_replay(browser, path)
    assert usable <= scene_s
    assert browser.errors() == []
    # offline: the page asked for nothing but itself (and in-page data)
    urls = browser.requested_urls()
    assert path.resolve().as_uri() in urls
    assert all(u.startswith(("file:", "data:", "blob:")) for u in urls), urls
    # the 3-D scene has a WebGL canvas, and the 2-D panels were drawn
    assert browser.evaluate("document.querySelectorAll('#replay-scene .gl-container canvas')"
                            ".length") >= 1
    assert browser.evaluate("document.querySelectorAll('#replay-panels .xy .scatterlayer "
                            ".trace').length") >= 5
    assert browser.evaluate("document.getElementById('replay-scene-note').hidden") is True
    assert browser.evaluate("document.body.dataset.replay") == "ready"
    n = int(browser.evaluate("+document.getElementById('replay-time').max")) + 1
    assert n > 100
    # on opening, the first frame is drawn: the plan made at t = 0 from its start, the label
    t0, _, plan0 = data.plans[0]
    assert t0 == pytest.approx(0.0)
    opened = json.loads(browser.evaluate("JSON.stringify(Array.from(" + SCENE
                                         + ".data[1].x))"))
    assert len(opened) == plan0.shape[0] and opened[0] == pytest.approx(plan0[0, 0], abs=0.2)
    assert browser.evaluate("document.getElementById('replay-label').textContent") == \
        "t = 0.0 s"
    # the page's own timing marks, in order (benchmarks/replay_load.py reads them)
    marks = json.loads(browser.evaluate("JSON.stringify(performance.getEntriesByType('mark')"
                                        ".map(m => m.name))"))
    assert marks == ["replay:plotly-js", "replay:interactive", "replay:scene-newplot",
                     "replay:scene"]
    moving = ("JSON.stringify([Array.from(" + SCENE + ".data[0].x), Array.from(" + SCENE
              + ".data[5].x).slice(0, 3), " + PANELS + ".layout.shapes.map(s => s.x0)])")
    before = browser.evaluate(moving)
    shot0 = browser.screenshot()
    # move the slider as a user does: set its value and fire "input"
    browser.evaluate(f"(function(){{var s=document.getElementById('replay-time');"
                     f"s.value='{n // 2}';s.dispatchEvent(new Event('input'));}})()")
    browser.evaluate("new Promise(r => setTimeout(r, 300))", await_promise=True)
    after = browser.evaluate(moving)
    ac0, zone0, cursor0 = json.loads(before)
    ac1, zone1, cursor1 = json.loads(after)
    # the aircraft and the first zone moved to where they were at the middle frame
    t_mid = float(browser.evaluate(f"JSON.parse(document.getElementById('replay-data')"
                                   f".textContent).t[{n // 2}]"))
    i = int(np.argmin(np.abs(data.t_s - t_mid)))
    assert ac1[0] == pytest.approx(data.position_m[i, 0], abs=0.2)
    assert ac0[0] == pytest.approx(data.position_m[0, 0], abs=0.2)
    assert abs(zone1[0] - zone0[0]) > 100.0
    # the time cursor of every 2-D panel moved to that time
    assert cursor0 == [pytest.approx(0.0)] * 4
    assert cursor1 == [pytest.approx(t_mid)] * 4
    # the plan in force: the last plan made at or before t, from the aircraft's time onwards
    t0s = np.array([pl[0] for pl in data.plans])
    j = int(np.nonzero(t0s <= t_mid + 1e-9)[0][-1])
    t0, dt, plan_pos = data.plans[j]
    first = int(np.floor((t_mid - t0) / dt + 1e-9))
    drawn = json.loads(browser.evaluate("JSON.stringify(['x', 'z'].map(a => Array.from("
                                        + SCENE + ".data[1][a])))"))
    assert len(drawn[0]) == plan_pos.shape[0] - first
    assert drawn[0][0] == pytest.approx(plan_pos[first, 0], abs=0.2)
    assert drawn[1][0] == pytest.approx(plan_pos[first, 2], abs=0.2)
    # the latest report of intruder1 joined to its true position
    rt, rp = data.reported["intruder1"]
    r = int(np.nonzero(rt <= t_mid + 1e-9)[0][-1])
    link = json.loads(browser.evaluate("JSON.stringify(Array.from(" + SCENE + ".data[8].y))"))
    assert link[0] == pytest.approx(rp[r, 1], abs=0.2)
    assert link[1] == pytest.approx(data.obstacle_positions_m[0, i, 1], abs=0.2)
    label = browser.evaluate("document.getElementById('replay-label').textContent")
    assert label == f"t = {t_mid:.1f} s"
    shot1 = browser.screenshot()
    fraction, colours = non_blank(shot1)
    assert fraction > 0.01 and colours > 20, (fraction, colours)
    # the 3-D view (left) holds coloured pixels: the zones, tracks and aircraft drawn by WebGL
    left = shot1[:, : int(0.55 * shot1.shape[1])].astype(int)
    saturated = (left.max(axis=2) - left.min(axis=2)) > 60
    assert saturated.mean() > 0.005, saturated.mean()
    # the pixels changed where the plot is
    changed = np.any(shot0.astype(int) != shot1.astype(int), axis=2).mean()
    assert changed > 0.002
    assert browser.errors() == []
    print(f"replay usable after {usable:.2f} s, 3-D view drawn after {scene_s:.2f} s")
    # generous: CI machines are shared; the paper-b goal (2 s) is measured in docs/replay.md
    assert scene_s < 30.0


def test_play_button_advances_the_time(browser, page):
    path, _ = page
    open_replay(browser, path)
    start = json.loads(browser.evaluate("JSON.stringify(" + SCENE + ".data[0].x)"))
    browser.evaluate("document.getElementById('replay-speed').value='30';"
                     "document.getElementById('replay-play').click()")
    browser.evaluate("new Promise(r => setTimeout(r, 700))", await_promise=True)
    value = int(browser.evaluate("+document.getElementById('replay-time').value"))
    browser.evaluate("document.getElementById('replay-play').click()")     # pause
    assert value > 0
    assert browser.evaluate("document.getElementById('replay-play').textContent").endswith(
        "play")
    # playing moved the 3-D aircraft too
    assert json.loads(browser.evaluate("JSON.stringify(" + SCENE + ".data[0].x)")) != start
    assert browser.errors() == []


def test_the_panels_work_before_the_3d_view_and_it_opens_at_the_sliders_time(browser, page):
    """The page is usable once the 2-D panels are drawn; a slider move made before the 3-D
    view exists is where the 3-D view opens."""
    path, data = page
    open_replay(browser, path, hold_scene=True)
    assert browser.evaluate("document.body.dataset.replay") == "interactive"
    assert browser.evaluate("document.querySelectorAll('#replay-scene .gl-container canvas')"
                            ".length") == 0
    assert browser.evaluate("document.getElementById('replay-scene-note').hidden") is False
    assert browser.evaluate("document.querySelectorAll('#replay-panels .xy .scatterlayer "
                            ".trace').length") >= 5
    n = int(browser.evaluate("+document.getElementById('replay-time').max")) + 1
    k = (3 * n) // 4
    browser.evaluate(f"(function(){{var s=document.getElementById('replay-time');"
                     f"s.value='{k}';s.dispatchEvent(new Event('input'));}})()")
    browser.evaluate("new Promise(r => setTimeout(r, 200))", await_promise=True)
    t_k = float(browser.evaluate(f"JSON.parse(document.getElementById('replay-data')"
                                 f".textContent).t[{k}]"))
    cursors = json.loads(browser.evaluate("JSON.stringify(" + PANELS
                                          + ".layout.shapes.map(s => s.x0))"))
    assert cursors == [pytest.approx(t_k)] * 4
    assert browser.evaluate("document.getElementById('replay-label').textContent") == \
        f"t = {t_k:.1f} s"
    browser.evaluate("window.replayDrawScene()", await_promise=True)
    browser.evaluate("window.replaySceneReady.then(() => true)", await_promise=True)
    assert browser.evaluate("document.body.dataset.replay") == "ready"
    assert browser.evaluate("window.replaySceneFrame()") == k
    i = int(np.argmin(np.abs(data.t_s - t_k)))
    aircraft = json.loads(browser.evaluate("JSON.stringify([" + SCENE + ".data[0].x[0], "
                                           + SCENE + ".data[0].y[0]])"))
    assert aircraft == [pytest.approx(data.position_m[i, 0], abs=0.2),
                        pytest.approx(data.position_m[i, 1], abs=0.2)]
    assert browser.evaluate("document.querySelectorAll('#replay-scene .gl-container canvas')"
                            ".length") >= 1
    assert browser.errors() == []


def test_a_run_without_obstacles_or_plans_opens_without_errors(browser, tmp_path):
    from splinecas.simulation import SimulationResult

    r = synthetic_result("paper-b")
    empty = SimulationResult(_without_obstacles(r.scenario), r.t_s, r.state, r.inputs,
                             r.replans)
    path = write_replay_html(ReplayData.from_result(empty), tmp_path / "replay.html")
    usable, scene_s = open_replay(browser, path)
    assert usable <= scene_s
    browser.evaluate("window.replayDraw(50).then(() => true)", await_promise=True)
    assert browser.evaluate("document.getElementById('replay-label').textContent") != \
        "t = 0.0 s"
    assert browser.errors() == []


def _without_obstacles(scenario):
    import dataclasses

    return dataclasses.replace(scenario, obstacles=())
