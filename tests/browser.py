"""Headless Chromium driven over the DevTools protocol (a real browser, no mocks).

`open_page(html, screenshot)` loads a local page in Debian's `chromium` (`--headless=new`),
records console errors, exceptions, failed and non-local requests, measures every <img>, and
writes a full-page screenshot. `BrowserUnavailableError` says why when the browser is missing or
does not start, so that a test can skip with that reason.
"""

from __future__ import annotations

import base64
import contextlib
import json
import re
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

STARTUP_S = 30.0
LOAD_S = 30.0
WIDTH_PX = 1200  # the window's width for the page and its screenshot


class BrowserUnavailableError(Exception):
    """Chromium is not installed here, or it would not start."""


@dataclass
class PageCheck:
    """What the browser saw on a page."""

    console_errors: list[str] = field(default_factory=list)
    failed_requests: list[str] = field(default_factory=list)
    requests: list[str] = field(default_factory=list)
    images: list[dict[str, Any]] = field(default_factory=list)
    size: tuple[int, int] = (0, 0)  # the page's full width and height (CSS px)


def find_chromium() -> str:
    """The browser's executable, or BrowserUnavailableError."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    raise BrowserUnavailableError("no chromium on PATH (Debian: apt-get install chromium)")


class _Session:
    """One DevTools websocket, one attached page target (flat sessions)."""

    def __init__(self, ws_url: str) -> None:
        import websocket

        self.ws = websocket.create_connection(ws_url, timeout=LOAD_S, suppress_origin=True)
        self.next_id = 0
        self.events: list[dict[str, Any]] = []
        self.session: str | None = None

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        self.next_id += 1
        msg: dict[str, Any] = {"id": self.next_id, "method": method, "params": params}
        if self.session is not None and not method.startswith(("Target.", "Browser.")):
            msg["sessionId"] = self.session
        self.ws.send(json.dumps(msg))
        while True:
            reply = json.loads(self.ws.recv())
            if reply.get("id") == self.next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            self.events.append(reply)

    def wait_for(self, method: str, timeout_s: float) -> None:
        end = time.monotonic() + timeout_s
        if any(e.get("method") == method for e in self.events):
            return
        while time.monotonic() < end:
            event = json.loads(self.ws.recv())
            self.events.append(event)
            if event.get("method") == method:
                return
        raise TimeoutError(f"no {method} within {timeout_s} s")


def open_page(html: Path, screenshot: Path) -> PageCheck:
    """Load `html` in headless Chromium, check it and write a full-page PNG `screenshot`."""
    exe = find_chromium()
    profile = Path(tempfile.mkdtemp(prefix="mboreplay-chromium-"))
    cmd = [exe, "--headless=new", "--remote-debugging-port=0", f"--user-data-dir={profile}",
           "--no-sandbox", "--disable-gpu", "--no-first-run", "--no-default-browser-check",
           "--disable-extensions", "--disable-background-networking", "about:blank"]
    try:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                text=True)
    except OSError as err:
        shutil.rmtree(profile, ignore_errors=True)
        raise BrowserUnavailableError(f"{exe} does not start: {err}") from None
    try:
        ws_url = _devtools_url(proc)
        return _inspect(ws_url, html, screenshot)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        shutil.rmtree(profile, ignore_errors=True)


def _devtools_url(proc: subprocess.Popen[str]) -> str:
    assert proc.stderr is not None
    end = time.monotonic() + STARTUP_S
    seen = []
    while time.monotonic() < end:
        line = proc.stderr.readline()
        if not line:
            if proc.poll() is not None:
                break
            continue
        seen.append(line.strip())
        m = re.search(r"DevTools listening on (ws://\S+)", line)
        if m:
            return m.group(1)
    tail = " | ".join(seen[-3:]) or "no output"
    raise BrowserUnavailableError(f"chromium did not start its DevTools server: {tail}")


IMAGES_JS = """JSON.stringify(Array.from(document.images).map(i => ({
  src: i.getAttribute('src'), complete: i.complete,
  width: i.naturalWidth, height: i.naturalHeight})))"""


def _inspect(ws_url: str, html: Path, screenshot: Path) -> PageCheck:
    s = _Session(ws_url)
    try:
        target = s.call("Target.createTarget", url="about:blank")["targetId"]
        s.session = s.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        for domain in ("Page", "Runtime", "Log", "Network"):
            s.call(f"{domain}.enable")
        s.call("Emulation.setDeviceMetricsOverride", width=WIDTH_PX, height=900,
               deviceScaleFactor=1, mobile=False)
        s.events.clear()
        s.call("Page.navigate", url=html.resolve().as_uri())
        s.wait_for("Page.loadEventFired", LOAD_S)
        images = json.loads(s.call("Runtime.evaluate", expression=IMAGES_JS,
                                   returnByValue=True)["result"]["value"])
        metrics = s.call("Page.getLayoutMetrics")
        size = metrics.get("cssContentSize") or metrics["contentSize"]
        width, height = int(size["width"]), int(size["height"])
        s.call("Emulation.setDeviceMetricsOverride", width=max(width, WIDTH_PX),
               height=height, deviceScaleFactor=1, mobile=False)
        shot = s.call("Page.captureScreenshot", format="png", captureBeyondViewport=True)
        screenshot.write_bytes(base64.b64decode(shot["data"]))
        check = PageCheck(images=images, size=(width, height))
        for e in s.events:
            method, params = e.get("method"), e.get("params", {})
            if method == "Runtime.consoleAPICalled" and params.get("type") in ("error",
                                                                              "assert"):
                check.console_errors.append(json.dumps(params.get("args")))
            elif method == "Runtime.exceptionThrown":
                check.console_errors.append(json.dumps(params.get("exceptionDetails")))
            elif method == "Log.entryAdded" and params["entry"].get("level") == "error":
                check.console_errors.append(params["entry"].get("text", ""))
            elif method == "Network.requestWillBeSent":
                check.requests.append(params["request"]["url"])
            elif method == "Network.loadingFailed":
                check.failed_requests.append(f"{params.get('errorText')} ({params.get('type')})")
            elif method == "Network.responseReceived":
                status = params["response"].get("status", 0)
                if status >= 400:
                    check.failed_requests.append(f"{status} {params['response']['url']}")
        with contextlib.suppress(Exception):  # the browser may close the socket first
            s.call("Browser.close")
        return check
    finally:
        s.ws.close()
