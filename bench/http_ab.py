"""HTTP layer A/B: uvicorn on asyncio + h11 against uvloop + httptools (``uvicorn[standard]``).

One server per variant (subprocess, embedded store), keep-alive over loopback: the p50 of
300 ``GET /healthz`` and of 60 repeated memory hits of the example pentagon request, twice
each, alternating.  Prints one line per run and writes ``bench/results/http_ab.json``; run
``python bench/http_ab.py``.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import httpx
from report import free_port, wait_ready

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples/requests/two_finger_two_link__pentagon.json"


SERVER = """
import sys, uvicorn
from graspose.app.settings import Settings
from graspose.rest import create_app
loop, http, port = sys.argv[1], sys.argv[2], int(sys.argv[3])
app = create_app(Settings())
uvicorn.run(app, host="127.0.0.1", port=port, loop=loop, http=http, log_level="warning")
"""


def run(loop: str, http: str) -> dict[str, float]:
    port = free_port()
    p = subprocess.Popen([sys.executable, "-c", SERVER, loop, http, str(port)])
    url = f"http://127.0.0.1:{port}"
    try:
        wait_ready(url, p)
        with httpx.Client(base_url=url) as c:
            body = json.loads(
                (ROOT / "examples/requests/two_finger_two_link__pentagon.json").read_text()
            )
            body.setdefault("options", {})["mode"] = "memory"
            c.post("/v1/poses", json=body)
            out: dict[str, float] = {}
            calls: list[tuple[str, Callable[[], httpx.Response]]] = [
                ("healthz", lambda: c.get("/healthz")),
                ("hit", lambda: c.post("/v1/poses", json=body)),
            ]
            for name, call in calls:
                ts = []
                for _ in range(300 if name == "healthz" else 60):
                    t0 = time.perf_counter()
                    r = call()
                    ts.append((time.perf_counter() - t0) * 1e3)
                    assert r.status_code == 200
                out[name] = round(statistics.median(ts), 3)
            return out
    finally:
        p.terminate()
        p.wait()


def main() -> None:
    runs: list[dict[str, object]] = []
    for _ in range(2):
        for name, loop, http in (
            ("asyncio+h11", "asyncio", "h11"),
            ("uvloop+httptools", "uvloop", "httptools"),
        ):
            p50 = run(loop, http)
            print(name, p50)
            runs.append({"variant": name, "p50_ms": p50})
    out = ROOT / "bench/results/http_ab.json"
    out.write_text(
        json.dumps({"command": "python bench/http_ab.py", "runs": runs}, indent=1) + "\n"
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
