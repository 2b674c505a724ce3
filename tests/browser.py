"""Headless Chromium over the DevTools protocol (CDP), for the tests of the HTML replay (tests/test_replay.py).

:func:`chromium` finds the browser (``GMMLOCO_CHROMIUM`` or ``chromium`` / ``chromium-browser`` /
``google-chrome`` on PATH; CI installs Debian's ``chromium``); :class:`Browser` starts it with a fresh
profile and software WebGL (SwiftShader) and talks to its first page through the ``websockets`` client.
The page's console errors, uncaught exceptions and network requests are recorded as events arrive.
"""

from __future__ import annotations

import base64
import io
import json
import os
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

FLAGS = ("--headless", "--no-sandbox", "--no-first-run", "--no-default-browser-check", "--disable-extensions",
         "--disable-background-networking", "--disable-component-update", "--disable-sync", "--mute-audio",
         "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--hide-scrollbars", "--remote-debugging-port=0")


def chromium() -> str | None:
    """The Chromium executable, or None."""
    given = os.environ.get("GMMLOCO_CHROMIUM")
    if given:
        return given
    return next((p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p), None)


class Browser:
    """One headless Chromium with one page; use as a context manager."""

    def __init__(self, exe: str, width: int = 1000, height: int = 700, timeout: float = 60.0):
        from websockets.sync.client import connect

        self.profile = Path(tempfile.mkdtemp(prefix="gmmloco-chromium-"))
        self._log = open(self.profile / "chromium-stderr.log", "wb")  # noqa: SIM115 - closed in close()
        self.proc = subprocess.Popen([exe, *FLAGS, f"--window-size={width},{height}", f"--user-data-dir={self.profile}",
                                      "about:blank"], stdout=subprocess.DEVNULL, stderr=self._log)
        self.timeout = timeout
        self.console: list[str] = []  # console errors/warnings and uncaught exceptions of the page
        self.requests: list[str] = []  # URLs the page asked for
        self._id = 0
        try:
            port = self._port()
            end = time.monotonic() + self.timeout
            while not (pages := [t for t in json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list",
                                                                               timeout=10)) if t["type"] == "page"]):
                if time.monotonic() > end:
                    raise TimeoutError("chromium opened no page")
                time.sleep(0.1)
            self.ws = connect(pages[0]["webSocketDebuggerUrl"], max_size=None, open_timeout=10)
            for domain in ("Page", "Runtime", "Log", "Network"):
                self.call(f"{domain}.enable")
        except BaseException:
            self.close()
            raise

    def _port(self) -> int:
        active = self.profile / "DevToolsActivePort"
        end = time.monotonic() + self.timeout
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                text = (self.profile / "chromium-stderr.log").read_text(errors="replace")
                raise RuntimeError(f"chromium exited with {self.proc.returncode}: {text[-800:]}")
            if active.exists() and active.read_text().strip():
                return int(active.read_text().split()[0])
            time.sleep(0.1)
        raise TimeoutError("chromium did not open its DevTools port")

    def _event(self, msg: dict[str, Any]) -> None:
        method, p = msg.get("method"), msg.get("params", {})
        if method == "Runtime.consoleAPICalled" and p["type"] in ("error", "assert", "warning"):
            self.console.append(f"console.{p['type']}: " + " ".join(str(a.get("value", a.get("description")))
                                                                     for a in p.get("args", [])))
        elif method == "Runtime.exceptionThrown":
            d = p["exceptionDetails"]
            self.console.append(f"exception: {d.get('exception', {}).get('description') or d.get('text')}")
        elif method == "Log.entryAdded" and p["entry"]["level"] == "error":
            self.console.append(f"log: {p['entry'].get('text')} {p['entry'].get('url', '')}")
        elif method == "Network.requestWillBeSent":
            self.requests.append(p["request"]["url"])

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        self._id += 1
        my = self._id
        self.ws.send(json.dumps({"id": my, "method": method, "params": params}))
        end = time.monotonic() + self.timeout
        while True:
            msg = json.loads(self.ws.recv(timeout=max(0.1, end - time.monotonic())))
            if msg.get("id") == my:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self._event(msg)

    def evaluate(self, expression: str) -> Any:
        """The value of a JavaScript expression in the page (promises awaited)."""
        r = self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expression}: {r['exceptionDetails'].get('exception', {}).get('description')}")
        return r["result"].get("value")

    def wait_for(self, expression: str, timeout: float | None = None) -> Any:
        end = time.monotonic() + (timeout or self.timeout)
        while time.monotonic() < end:
            value = self.evaluate(expression)
            if value:
                return value
            time.sleep(0.1)
        raise TimeoutError(f"{expression} stayed false; console: {self.console}")

    def goto(self, url: str) -> None:
        """Load ``url`` and wait until its document (not the one before) has loaded."""
        self.call("Page.navigate", url=url)
        self.wait_for(f"location.href === {json.dumps(url)} && document.readyState === 'complete'")

    def next_frames(self, n: int = 2) -> None:
        """Wait until the page has painted ``n`` more animation frames."""
        self.evaluate(f"new Promise(r => {{ let k = {int(n)}; const f = () => --k ? requestAnimationFrame(f) : r(1); "
                      "requestAnimationFrame(f); })")

    def screenshot(self, clip: dict[str, float] | None = None):
        """The page (or ``clip``: x, y, width, height in CSS pixels) as an RGB numpy array."""
        import numpy as np
        from PIL import Image

        params: dict[str, Any] = {"format": "png"}
        if clip is not None:
            params["clip"] = {**clip, "scale": 1}
        png = base64.b64decode(self.call("Page.captureScreenshot", **params)["data"])
        return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)

    def close(self) -> None:
        ws = getattr(self, "ws", None)
        if ws is not None:
            ws.close()
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
