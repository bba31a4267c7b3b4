"""``/docs`` renders and sends a request in a real headless browser with no network but
loopback (issue 15): the Swagger UI files ship in the package, no CDN is asked.

Chromium (Debian's ``chromium`` package, which ``scripts/test.sh`` installs when missing and
root) is driven over its DevTools protocol with the ``websockets`` client that
``uvicorn[standard]`` brings.  Every host but 127.0.0.1 resolves to nothing, and every URL
the page fetched is checked to be the service's own.
"""

from __future__ import annotations

import itertools
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from websockets.sync.client import ClientConnection, connect

from support.ports import free_port, wait_http

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="chromium is not installed (apt-get install chromium)"
)


@pytest.fixture(scope="module")
def service() -> Iterator[str]:
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    with tempfile.TemporaryFile() as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "graspose.serve_cli", "serve", "--port", str(port)],
            cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
            env={**os.environ, "GRASPOSE_WORKERS": "1"},
        )  # fmt: skip
        try:
            wait_http(f"{url}/readyz", proc=proc)
            yield url
        finally:
            proc.terminate()
            proc.wait(timeout=30)


class Browser:
    """One headless Chromium page, driven with DevTools protocol commands."""

    def __init__(self, ws: ClientConnection) -> None:
        self.ws = ws
        self.ids = itertools.count(1)
        self.events: list[dict[str, Any]] = []

    def call(self, method: str, **params: Any) -> dict[str, Any]:
        msg_id = next(self.ids)
        self.ws.send(json.dumps({"id": msg_id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv(timeout=30))
            if msg.get("id") == msg_id:
                if "error" in msg:
                    raise AssertionError(f"{method}: {msg['error']}")
                out: dict[str, Any] = msg.get("result", {})
                return out
            self.events.append(msg)

    def js(self, expression: str) -> Any:
        res = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        return res.get("result", {}).get("value")

    def wait_for(self, expression: str, timeout_s: float = 30.0) -> Any:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            value = self.js(expression)
            if value:
                return value
            time.sleep(0.2)
        raise AssertionError(f"timed out waiting for {expression}")


@pytest.fixture()
def browser(tmp_path: Path) -> Iterator[Browser]:
    assert CHROMIUM is not None
    port = free_port()
    proc = subprocess.Popen(
        [CHROMIUM, "--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run",
         f"--remote-debugging-port={port}", f"--user-data-dir={tmp_path / 'profile'}",
         # no network: every name but loopback resolves to nothing
         "--host-resolver-rules=MAP * ~NOTFOUND , EXCLUDE 127.0.0.1", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 30
        page = None
        while page is None and time.monotonic() < deadline:
            try:
                targets = httpx.get(f"http://127.0.0.1:{port}/json/list", timeout=1).json()
                page = next((t for t in targets if t.get("type") == "page"), None)
            except (httpx.HTTPError, ValueError):
                time.sleep(0.2)
        assert page is not None, "chromium did not open its DevTools port"
        with connect(page["webSocketDebuggerUrl"], max_size=None) as ws:
            yield Browser(ws)
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def test_docs_render_and_send_a_request_offline(service: str, browser: Browser) -> None:
    browser.call("Network.enable")
    browser.call("Page.enable")
    browser.call("Page.navigate", url=f"{service}/docs")
    paths = browser.wait_for(
        "Array.from(document.querySelectorAll('.opblock-summary-path'))"
        ".map(e => e.textContent.trim())"
    )
    assert "/v1/poses" in paths and "/healthz" in paths

    # open GET /healthz, "Try it out", "Execute": the answer is drawn in the page
    browser.js(
        "const op = Array.from(document.querySelectorAll('.opblock'))"
        ".find(b => b.querySelector('.opblock-summary-path').textContent.trim() === '/healthz');"
        "op.querySelector('.opblock-summary-control').click(); 1"
    )
    browser.wait_for("document.querySelector('.opblock.is-open .try-out__btn') !== null")
    browser.js("document.querySelector('.opblock.is-open .try-out__btn').click(); 1")
    browser.wait_for("document.querySelector('.opblock.is-open .execute') !== null")
    browser.js("document.querySelector('.opblock.is-open .execute').click(); 1")
    live = ".opblock.is-open .live-responses-table tr.response"
    status = browser.wait_for(
        f"(document.querySelector('{live} .response-col_status') || {{}}).textContent"
    )
    assert status.strip().startswith("200")
    body = browser.js(f"document.querySelector('{live} pre').textContent")
    assert json.loads(body) == {"status": "ok"}

    fetched = [
        e["params"]["request"]["url"]
        for e in browser.events
        if e.get("method") == "Network.requestWillBeSent"
    ]
    assert any(u.endswith("/static/swagger-ui/swagger-ui-bundle.js") for u in fetched)
    elsewhere = [u for u in fetched if not u.startswith((service, "data:"))]  # data: is inline
    assert not elsewhere, elsewhere
