"""A real headless Chromium driven over the DevTools protocol, for the viewer tests and the
README's screenshots: one browser, one page, screenshots on demand (WebGL through SwiftShader,
software GL, so no GPU is needed).

    with HeadlessBrowser(width=1400, height=800) as browser:
        browser.open("http://127.0.0.1:8080")
        png = browser.screenshot()          # PNG bytes
"""

from __future__ import annotations

import base64
import json
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
"""The browser binary (Debian's ``chromium``), None when it is not installed."""
FLAGS = (
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--no-first-run",
    "--no-default-browser-check",
    "--hide-scrollbars",
    "--mute-audio",
)
"""Flags under which viser's WebGL draws here: software GL through ANGLE's SwiftShader."""


class HeadlessBrowser:
    """Chromium with a DevTools port; :meth:`open` a page, :meth:`screenshot` it."""

    def __init__(self, width: int = 1400, height: int = 800, timeout: float = 60.0) -> None:
        if CHROMIUM is None:
            raise FileNotFoundError("chromium is not installed")
        self.width, self.height, self.timeout = width, height, timeout
        self._profile = tempfile.TemporaryDirectory(prefix="mirascene-chromium-")
        self._proc = subprocess.Popen(
            [
                CHROMIUM,
                *FLAGS,
                f"--window-size={width},{height}",
                "--remote-debugging-port=0",
                f"--user-data-dir={self._profile.name}",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        self._port = self._devtools_port()
        self._ws = None
        self._id = 0

    def _devtools_port(self) -> int:
        """The port Chromium writes to ``DevToolsActivePort`` in its profile folder."""
        path = Path(self._profile.name) / "DevToolsActivePort"
        deadline = time.monotonic() + self.timeout
        while time.monotonic() < deadline and self._proc.poll() is None:
            lines = path.read_text().splitlines() if path.is_file() else []
            if lines and lines[0].strip().isdigit():
                return int(lines[0])
            time.sleep(0.1)
        self.close()
        raise RuntimeError("chromium did not open its DevTools port")

    def open(self, url: str) -> None:
        """Open ``url`` in a fresh tab and wait for its load event."""
        from websockets.sync.client import connect

        req = urllib.request.Request(f"http://127.0.0.1:{self._port}/json/new?{url}", method="PUT")
        with urllib.request.urlopen(req, timeout=self.timeout) as r:
            target = json.loads(r.read())
        if self._ws is not None:
            self._ws.close()
        self._ws = connect(target["webSocketDebuggerUrl"], max_size=None, open_timeout=30)
        self.call("Page.enable")
        self.call(
            "Emulation.setDeviceMetricsOverride",
            width=self.width,
            height=self.height,
            deviceScaleFactor=1,
            mobile=False,
        )
        self.call("Page.reload")
        self.wait_event("Page.loadEventFired")

    def call(self, method: str, **params) -> dict:
        """One DevTools command; returns its result (events before it are dropped)."""
        self._id += 1
        self._ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self._ws.recv(timeout=self.timeout))
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def wait_event(self, name: str) -> dict:
        while True:
            msg = json.loads(self._ws.recv(timeout=self.timeout))
            if msg.get("method") == name:
                return msg.get("params", {})

    def evaluate(self, expression: str):
        """The value of a JavaScript expression in the page."""
        res = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        return res.get("result", {}).get("value")

    def screenshot(self) -> bytes:
        """The page as PNG bytes."""
        return base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])

    def settled_screenshot(self, min_wait: float = 2.0, max_wait: float = 60.0) -> bytes:
        """A screenshot once two taken ``min_wait`` s apart agree (fade-ins and streamed
        meshes done), or after ``max_wait`` s."""
        time.sleep(min_wait)
        last, deadline = self.screenshot(), time.monotonic() + max_wait
        while time.monotonic() < deadline:
            time.sleep(min_wait)
            shot = self.screenshot()
            if shot == last:
                return shot
            last = shot
        return last

    def close(self) -> None:
        if self._ws is not None:
            self._ws.close()
            self._ws = None
        if self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        self._profile.cleanup()

    def __enter__(self) -> HeadlessBrowser:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
