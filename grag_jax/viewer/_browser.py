"""Headless Chromium driven over its DevTools protocol: load the viewer, take screenshots.

Used by the browser test and by the benchmark that takes the README's screenshot. It needs the
system's Chromium (Debian's ``chromium`` package) and talks to it through one websocket with
the ``websockets`` package (a dependency of viser); WebGL runs in software (SwiftShader).
"""

from __future__ import annotations

import base64
import io
import json
import os
import shutil
import signal
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np

__all__ = ["HeadlessChromium", "chromium_path"]

CHROMIUM_FLAGS = (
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
)

# viser warns in a toast that WebGL runs in software; pictures are taken without it.
_HIDE_TOASTS = (
    "document.querySelectorAll('[class*=\"Notification-root\"]')"
    ".forEach(e => { e.style.display = 'none'; })"
)


def chromium_path() -> str | None:
    """The Chromium executable on PATH, or None."""
    return shutil.which("chromium") or shutil.which("chromium-browser")


class HeadlessChromium:
    """One headless Chromium page at ``url`` with a ``width`` x ``height`` viewport.

    A context manager: the browser and its fresh profile folder are removed on exit.
    """

    def __init__(self, url: str, *, width: int = 900, height: int = 600, timeout: float = 30.0):
        from websockets.sync.client import connect

        exe = chromium_path()
        if exe is None:
            raise RuntimeError("chromium is not installed (Debian: apt-get install chromium)")
        self._profile = tempfile.TemporaryDirectory(prefix="grag-jax-chromium-")
        profile = Path(self._profile.name)
        self.proc = subprocess.Popen(
            [exe, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", url],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            # Its own process group: Chromium's helpers (crash handler, renderers) outlive
            # the main process for a moment and keep writing to the profile; close() ends
            # the whole group before removing it.
            start_new_session=True,
        )
        self.ws = None
        port_file = profile / "DevToolsActivePort"
        deadline = time.monotonic() + timeout
        while not (port_file.is_file() and port_file.read_text().strip()):
            if time.monotonic() > deadline or self.proc.poll() is not None:
                self.close()
                raise RuntimeError("chromium did not open its DevTools endpoint")
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
            pages = [t for t in json.load(r) if t["type"] == "page"]
        self.ws = connect(pages[0]["webSocketDebuggerUrl"], max_size=1 << 27, open_timeout=10)
        self._id = 0
        self.call(
            "Emulation.setDeviceMetricsOverride",
            width=width,
            height=height,
            deviceScaleFactor=1,
            mobile=False,
        )

    def call(self, method: str, **params) -> dict:
        """Send one DevTools command and return its result."""
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv(timeout=60))
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg["result"]

    def hide_toasts(self) -> None:
        """Remove the page's notification toasts (viser's software-WebGL warning)."""
        self.call("Runtime.evaluate", expression=_HIDE_TOASTS)

    def screenshot(self) -> np.ndarray:
        """The page as an [H, W, 3] uint8 image."""
        from PIL import Image

        data = base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])
        return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))

    def settle(
        self, *, unlike: np.ndarray | None = None, timeout: float = 40.0, steady_shots: int = 3
    ) -> np.ndarray:
        """A screenshot once ``steady_shots`` in a row agree (and, given ``unlike``, differ).

        Several agreeing shots, not two: on a loaded machine the software renderer can hold a
        half-loaded scene still for one interval while the rest of it is still arriving.
        """
        deadline = time.monotonic() + timeout
        last = self.screenshot()
        agreeing = 1
        while time.monotonic() < deadline:
            time.sleep(0.4)
            shot = self.screenshot()
            steady = np.abs(shot.astype(int) - last).max(axis=-1).mean() < 0.5
            agreeing = agreeing + 1 if steady else 1
            changed = unlike is None or changed_pixels(shot, unlike).sum() > 50
            if agreeing >= steady_shots and changed:
                return shot
            last = shot
        raise TimeoutError("the page did not settle")

    def close(self) -> None:
        if self.ws is not None:
            self.ws.close()
            self.ws = None
        _signal_group(self.proc.pid, signal.SIGTERM)
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass
        # Helpers that ignored SIGTERM, or are still exiting, would recreate files in the
        # profile while it is being removed.
        _signal_group(self.proc.pid, signal.SIGKILL)
        self.proc.wait()
        deadline = time.monotonic() + 5.0
        while _group_alive(self.proc.pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        self._profile.cleanup()

    def __enter__(self) -> HeadlessChromium:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _signal_group(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass  # the group has already exited


def _group_alive(pgid: int) -> bool:
    """Whether any process of the group is left (zombies of other parents count)."""
    try:
        os.killpg(pgid, 0)
    except (ProcessLookupError, PermissionError):
        return False
    return True


def changed_pixels(a: np.ndarray, b: np.ndarray, threshold: int = 40) -> np.ndarray:
    """[H, W] mask of pixels whose colour differs by more than ``threshold`` in some channel."""
    return np.abs(a.astype(int) - b).max(axis=-1) > threshold
