"""The viewer in a real browser: headless Chromium loads the page and draws hand and object.

Chromium is driven through its DevTools protocol (a websocket): the test waits for the page to
connect and the scene to settle, takes a screenshot, then hides the hand (and then the object)
from the server and checks that the pixels that change are many and of the right colour: the
canvas shows the layers, not a blank page. Skips when Chromium or viser is missing, except in
CI (``CI`` set), where a missing browser is a failure.
"""

from __future__ import annotations

import base64
import io
import json
import os
import shutil
import socket
import subprocess
import time
import urllib.request

import numpy as np
import pytest

pytest.importorskip("viser", reason="the viewer extra (viser) is not installed")

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
if CHROMIUM is None:
    if os.environ.get("CI"):
        pytest.fail("chromium is not installed (.ci/run installs it with apt)", pytrace=False)
    pytest.skip("chromium is not installed (apt-get install chromium)", allow_module_level=True)

FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--use-gl=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--remote-allow-origins=*",
    "--remote-debugging-port=0",
    "--window-size=640,480",
]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class DevTools:
    """The smallest DevTools client: one page, request/response by id."""

    def __init__(self, url: str, profile):
        from websockets.sync.client import connect

        self.proc = subprocess.Popen(
            [CHROMIUM, *FLAGS, f"--user-data-dir={profile}", url],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        port_file = profile / "DevToolsActivePort"
        deadline = time.monotonic() + 30
        while not port_file.is_file() or not port_file.read_text().strip():
            if time.monotonic() > deadline or self.proc.poll() is not None:
                self.close()
                raise RuntimeError("chromium did not start its DevTools endpoint")
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
            pages = [t for t in json.load(r) if t["type"] == "page"]
        self.ws = connect(pages[0]["webSocketDebuggerUrl"], max_size=1 << 27, open_timeout=10)
        self._id = 0
        self.call(
            "Emulation.setDeviceMetricsOverride",
            width=900,
            height=600,
            deviceScaleFactor=1,
            mobile=False,
        )

    def call(self, method: str, **params):
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv(timeout=30))
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg["result"]

    def screenshot(self) -> np.ndarray:
        from PIL import Image

        data = base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])
        return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))

    def close(self) -> None:
        if getattr(self, "ws", None) is not None:
            self.ws.close()
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def settle(browser: DevTools, *, unlike: np.ndarray | None = None, timeout: float = 40.0):
    """Screenshot once two in a row agree (and, with ``unlike``, differ from that image)."""
    deadline = time.monotonic() + timeout
    last = browser.screenshot()
    while time.monotonic() < deadline:
        time.sleep(0.4)
        shot = browser.screenshot()
        steady = np.abs(shot.astype(int) - last).max(axis=-1).mean() < 0.5
        changed = unlike is None or (np.abs(shot.astype(int) - unlike).max(axis=-1) > 40).sum() > 50
        if steady and changed:
            return shot
        last = shot
    raise AssertionError("the page did not settle")


def test_viewer_draws_hand_and_object_in_chromium(small_result, tmp_path):
    from grag_jax.viewer import ViewerApp, load_scene, start_server

    seq, res = small_result
    server = start_server("127.0.0.1", free_port())
    app = ViewerApp(load_scene([res], seq), server)
    profile = tmp_path / "profile"
    profile.mkdir()
    browser = DevTools(f"http://127.0.0.1:{server.get_port()}", profile)
    try:
        deadline = time.monotonic() + 30
        while not server.get_clients():
            assert time.monotonic() < deadline, "the page never connected to the viewer"
            time.sleep(0.2)
        full = settle(browser)
        app.part_toggles["hand"].value = False
        no_hand = settle(browser, unlike=full)
        app.part_toggles["hand"].value = True
        app.part_toggles["object"].value = False
        no_object = settle(browser, unlike=full)
    finally:
        browser.close()
        app.close()
    hand = np.abs(full.astype(int) - no_hand).max(axis=-1) > 40
    obj = np.abs(full.astype(int) - no_object).max(axis=-1) > 40
    assert hand.sum() > 400, f"only {hand.sum()} hand pixels"
    assert obj.sum() > 400, f"only {obj.sum()} object pixels"
    # The hand is drawn in the result's orange: red well above blue where it was.
    r, g, b = full[hand].astype(int).mean(axis=0)
    assert r > b + 40, (r, g, b)
    # The object's splats carry the asset's own colours, not one flat colour.
    assert full[obj].std(axis=0).mean() > 20
