"""Faults under load: ``python bench/load.py [--duration S] [--rate R] [--quick] [--out FILE]``.

Starts one real redis-server and two ``graspose serve`` replicas on it (subprocesses, one
solver worker each, each on its own free port; the pieces of
:mod:`graspose_bench.service`) and drives an **open-loop** load at a fixed arrival rate:
request ``i`` is due at ``t0 + i / rate`` whether or not earlier ones have been answered, and
its latency is measured from that due time (no coordinated omission).  The stream mixes memory
hits (a pool of re-grasps of a few parts at nominal placements, each reading re-sent as it
was: the memory answers exact repeats, docs/memory.md) and misses (fresh random grasps),
``options.mode: memory``, spread over both replicas.

The client behaves like a real one: on a refused / dropped connection or a 503 it fails over
to the other replica (``POST /v1/poses`` is idempotent), honouring ``Retry-After`` when both
refuse, and keeps a replica that refused a connection out of rotation for a second.  A request
is an error only if it ultimately fails, or gets a 5xx other than 503.

Faults: Redis is killed (SIGKILL) at 1/3 of the run and restarted on the same port a few
seconds later (it comes back empty); a replica is killed with SIGKILL at 2/3 and restarted a
few seconds later.  Reported per phase (before / Redis down / Redis back / replica down /
after): requests, completed, errors, retries, failovers, p50 / p99 latency, the hit rate (the
answers' ``source``) and what ``/readyz`` said.  Writes JSON and a markdown table.
"""

from __future__ import annotations

import argparse
import asyncio
import concurrent.futures
import contextlib
import itertools
import json
import math
import os
import platform
import random
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
from graspose_bench.service import (
    Redis,
    Server,
    _pct,
    distinct_requests,
    realistic_stream,
)

PHASES = ("before", "redis_down", "redis_back", "replica_down", "after")
CONNECTIONS = 16  # per replica, see Client


@dataclass
class Config:
    duration_s: float = 60.0
    rate: float = 50.0
    miss_share: float = 0.25
    pool: int = 120  # re-grasps the hits are drawn from
    redis_outage_s: float = 5.0
    replica_down_s: float = 3.0  # from SIGKILL to the restart command (then: until ready)
    request_deadline_s: float = 10.0
    attempts: int = 4
    seed: int = 7
    faults: bool = True  # False: the same load without faults (a baseline)


@dataclass
class Outcome:
    due: float  # scheduled send time, seconds from t0
    latency_s: float = math.nan
    status: int = 0  # final HTTP status, 0: no answer
    source: str = ""
    attempts: int = 0
    failovers: int = 0
    causes: list[str] = field(default_factory=list)  # why each retry happened
    error: str = ""


# ------------------------------------------------------------------ workload


def workload(cfg: Config, n: int, seed: int) -> tuple[list[bytes], list[bool]]:
    """``n`` request bodies (JSON bytes) and whether each was meant as a miss."""
    rng = random.Random(seed)
    pool = realistic_stream(cfg.pool, seed=seed, noise=0.0)
    is_miss = [rng.random() < cfg.miss_share for _ in range(n)]
    fresh = iter(distinct_requests(sum(is_miss), seed=seed + 1))
    bodies = [json.dumps(next(fresh) if miss else rng.choice(pool)).encode() for miss in is_miss]
    return bodies, is_miss


# ------------------------------------------------------------------- cluster


def _env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if not k.startswith("GRASPOSE_")}


def wait_ready(url: str, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    # one client for every poll: ``httpx.get`` builds a client (and an SSL context) per call,
    # which at 20 polls/s costs a third of a core
    with httpx.Client(timeout=1.0) as c:
        while time.monotonic() < deadline:
            with contextlib.suppress(httpx.HTTPError):
                if c.get(url + "/readyz").status_code == 200:
                    return
            time.sleep(0.1)
    raise RuntimeError(f"{url} did not become ready")


def kill(proc: subprocess.Popen[bytes]) -> None:
    """SIGKILL, like a crash or the OOM killer, and reap it."""
    proc.kill()
    proc.wait(10)


def solver_workers(pid: int) -> list[int]:
    """The spawn-context solver workers of process ``pid`` (Linux ``/proc``)."""
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        with contextlib.suppress(OSError):
            for child in (task / "children").read_text().split():
                cmdline = Path(f"/proc/{child}/cmdline").read_bytes()
                if b"spawn_main" in cmdline:
                    out.append(int(child))
    return out


def kill_replica(server: Server) -> None:
    """SIGKILL a replica and its solver workers, as when its container dies.

    (A bare ``graspose serve`` killed alone used to leave its solver worker running; workers
    now exit within about 0.5 s of their parent's death, but the container kills them at
    once, and so does this.)
    """
    workers = solver_workers(server.proc.pid)
    kill(server.proc)
    for pid in workers:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)


def tree_cpu_s(pid: int) -> float | None:
    """CPU seconds (user + system) used so far by ``pid`` and its solver workers (``/proc``);
    None once ``pid`` is gone."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for p in (pid, *solver_workers(pid)):
        try:
            fields = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            if p == pid:
                return None
            continue
        if p == pid and fields[0] == "Z":
            return None
        total += (int(fields[11]) + int(fields[12])) / tick
    return total


def restart_redis(redis: Redis) -> None:
    """The same redis-server command line again (same port, same empty folder)."""
    redis.proc = subprocess.Popen(
        redis.proc.args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            r = subprocess.run(
                ["redis-cli", "-p", str(redis.port), "PING"],
                capture_output=True, timeout=2, check=False,
            )  # fmt: skip
            if r.stdout.startswith(b"PONG"):
                return
        except (OSError, subprocess.TimeoutExpired):
            pass
        time.sleep(0.05)
    raise RuntimeError("redis-server did not come back")


def restart_replica(server: Server) -> None:
    """The same ``graspose serve`` command line again (same port), until it is ready."""
    server.proc = subprocess.Popen(server.proc.args, env=_env(), stdout=subprocess.DEVNULL)
    wait_ready(server.url)


# -------------------------------------------------------------------- client


class Client:
    """One keep-alive httpx client per replica, with failover, as a real client would do."""

    def __init__(self, urls: list[str], cfg: Config) -> None:
        # A few connections per replica, and requests beyond them wait on a semaphore (their
        # wait counts in their latency): httpcore's pool does O(connections^2 + queued x
        # connections) work per request (encode/httpcore#1035), so hundreds of connections or
        # a deep queue inside httpx would make the load generator eat the machine's cores.
        limits = httpx.Limits(max_connections=CONNECTIONS, max_keepalive_connections=CONNECTIONS)
        timeout = httpx.Timeout(cfg.request_deadline_s, connect=1.0)
        self.clients = [httpx.AsyncClient(base_url=u, limits=limits, timeout=timeout) for u in urls]
        self.slots = [asyncio.Semaphore(CONNECTIONS) for _ in urls]
        self.cfg = cfg
        self.down_until = [0.0] * len(urls)
        self.examples: dict[str, str] = {}  # one exception message per retry cause

    def note(self, out: Outcome, cause: str, exc: BaseException) -> None:
        out.causes.append(cause)
        chain: list[str] = []
        e: BaseException | None = exc
        while e is not None and len(chain) < 5:  # down to the OSError and its errno
            chain.append(f"{type(e).__name__}: {e}")
            e = e.__cause__ or e.__context__
        self.examples.setdefault(cause, " <- ".join(chain)[:400])

    async def close(self) -> None:
        for c in self.clients:
            await c.aclose()

    def _order(self, i: int) -> list[int]:
        """Replicas to try, round robin, those recently refusing connections last."""
        n = len(self.clients)
        order = [(i + k) % n for k in range(n)]
        now = time.monotonic()
        return sorted(order, key=lambda r: self.down_until[r] > now)

    async def post(self, i: int, body: bytes, out: Outcome, t0: float) -> None:
        order = self._order(i)
        end = t0 + out.due + self.cfg.request_deadline_s
        last = -1
        refused_by_all = 0
        for attempt in range(self.cfg.attempts):
            replica = order[attempt % len(order)]
            if last >= 0 and replica != last:
                out.failovers += 1
            last = replica
            out.attempts += 1
            try:
                async with self.slots[replica]:
                    r = await self.clients[replica].post(
                        "/v1/poses", content=body, headers={"content-type": "application/json"}
                    )
            except (httpx.ConnectError, httpx.ConnectTimeout) as exc:
                self.down_until[replica] = time.monotonic() + 1.0
                self.note(out, "refused" if isinstance(exc, httpx.ConnectError) else "connect", exc)
                continue
            except (httpx.RemoteProtocolError, httpx.ReadError, httpx.WriteError) as exc:
                self.note(out, "dropped", exc)  # e.g. the replica died with the request in flight
                continue
            except httpx.TimeoutException as exc:
                self.note(out, "timeout", exc)
                continue
            if r.status_code == 503:
                out.causes.append("503")
                refused_by_all += 1
                if refused_by_all >= len(order):  # everyone is busy: wait as told, then again
                    wait = min(float(r.headers.get("retry-after", "1")), 1.0)
                    if time.monotonic() + wait >= end:
                        break
                    await asyncio.sleep(wait)
                    refused_by_all = 0
                continue
            out.status = r.status_code
            out.latency_s = time.monotonic() - (t0 + out.due)
            if r.status_code == 200:
                out.source = str(r.json().get("source", ""))
            else:
                out.error = f"{r.status_code}: {r.text[:200]}"
            return
        out.latency_s = time.monotonic() - (t0 + out.due)
        out.error = "gave up after " + ",".join(out.causes)


# ----------------------------------------------------------------------- run


async def _poll_ready(urls: list[str], t0: float, stop: asyncio.Event) -> list[tuple[float, int]]:
    """``/readyz`` of every replica twice a second: (time, how many answered 200)."""
    seen: list[tuple[float, int]] = []
    async with httpx.AsyncClient(timeout=0.5) as c:
        while not stop.is_set():
            ok = 0
            for u in urls:
                with contextlib.suppress(httpx.HTTPError):
                    ok += (await c.get(u + "/readyz")).status_code == 200
            seen.append((time.monotonic() - t0, ok))
            await asyncio.sleep(0.5)
    return seen


async def run_load(cfg: Config, redis: Redis, servers: list[Server]) -> dict[str, Any]:
    n = int(cfg.duration_s * cfg.rate)
    print(f"generating {n} request bodies ...", flush=True)
    bodies, is_miss = workload(cfg, n, cfg.seed)
    warm, _ = workload(Config(miss_share=0.0, pool=cfg.pool), 2 * cfg.pool, cfg.seed)
    client = Client([s.url for s in servers], cfg)
    for k, b in enumerate(warm):  # the pool's grasps are in the memory before the run
        out = Outcome(due=0.0)
        await client.post(k, b, out, time.monotonic())
        if out.status != 200:
            raise RuntimeError(f"warm-up failed: {out.error}")

    events: dict[str, float] = {}
    outcomes = [Outcome(due=i / cfg.rate) for i in range(n)]
    t0 = time.monotonic() + 0.2

    cpu_marks: list[CpuMark] = []

    def cpu_mark() -> None:
        per_pid: dict[int, float] = {}
        for srv in servers:
            used = tree_cpu_s(srv.proc.pid)
            if used is not None:
                per_pid[srv.proc.pid] = used
        cpu_marks.append((time.monotonic() - t0, per_pid, time.process_time()))

    def mark(name: str) -> None:
        cpu_mark()
        events[name] = round(time.monotonic() - t0, 3)
        print(f"  t={events[name]:6.2f} s  {name}", flush=True)

    async def faults() -> None:
        if not cfg.faults:
            for name in ("redis_killed", "redis_restarted", "replica_killed", "replica_ready"):
                events[name] = cfg.duration_s + 1.0  # every request falls in "before"
            return
        victim = servers[1]
        await asyncio.sleep(max(0.0, t0 + cfg.duration_s / 3 - time.monotonic()))
        mark("redis_killed")
        await asyncio.to_thread(kill, redis.proc)
        await asyncio.sleep(cfg.redis_outage_s)
        await asyncio.to_thread(restart_redis, redis)
        mark("redis_restarted")
        await asyncio.sleep(max(0.0, t0 + 2 * cfg.duration_s / 3 - time.monotonic()))
        mark("replica_killed")
        await asyncio.to_thread(kill_replica, victim)
        await asyncio.sleep(cfg.replica_down_s)
        mark("replica_restarting")
        await asyncio.to_thread(restart_replica, victim)
        mark("replica_ready")

    cpu0 = time.process_time()
    cpu_mark()
    stop = asyncio.Event()
    poller = asyncio.create_task(_poll_ready([s.url for s in servers], t0, stop))
    fault_task = asyncio.create_task(faults())
    tasks: list[asyncio.Task[None]] = []
    lag_max = 0.0
    for i, out in enumerate(outcomes):
        due = t0 + out.due
        delay = due - time.monotonic()
        if delay > 0:
            await asyncio.sleep(delay)
        lag_max = max(lag_max, time.monotonic() - due)
        tasks.append(asyncio.create_task(client.post(i, bodies[i], out, t0)))
    await asyncio.gather(*tasks)
    await fault_task
    cpu_mark()
    stop.set()
    ready = await poller
    await client.close()
    return {
        "events": events,
        "phases": summarize(outcomes, is_miss, events, ready),
        "first_hit_after_redis_restart_s": first_hit_after(outcomes, events["redis_restarted"]),
        "timeline": timeline(outcomes, ready),
        "total": summarize_one(outcomes, is_miss, ready),
        "scheduler_max_lag_ms": round(lag_max * 1000, 2),
        "client_cpu_s": round(time.process_time() - cpu0, 2),
        "cpu_cores_used": cores_used(cpu_marks),
        "retry_examples": client.examples,
        "server_stats": [httpx.get(s.url + "/v1/memory/stats", timeout=5).json() for s in servers],
    }


def phase_of(t: float, events: dict[str, float]) -> str:
    bounds = [events["redis_killed"], events["redis_restarted"], events["replica_killed"],
              events["replica_ready"]]  # fmt: skip
    for name, b in zip(PHASES, bounds, strict=False):
        if t < b:
            return name
    return PHASES[-1]


CpuMark = tuple[float, dict[int, float], float]  # (t, CPU s per replica pid, client CPU s)


def cores_used(marks: list[CpuMark]) -> list[dict[str, float]]:
    """Between consecutive marks (start, each fault, end): cores used by servers and client.

    Servers: both replicas' processes and their solver workers (a killed replica's CPU until
    its kill is lost, so that interval reads low).
    """
    rows: list[dict[str, float]] = []
    for (ta, sa, ca), (tb, sb, cb) in itertools.pairwise(marks):
        dt = max(tb - ta, 1e-9)
        server_s = sum(v - sa.get(pid, 0.0) for pid, v in sb.items())
        rows.append({
            "from_s": round(max(ta, 0.0), 2),
            "to_s": round(tb, 2),
            "servers": round(server_s / dt, 2),
            "client": round((cb - ca) / dt, 2),
        })  # fmt: skip
    return rows


def first_hit_after(outs: list[Outcome], t: float) -> float:
    """Seconds from ``t`` to the due time of the first memory hit sent after it."""
    later = [o.due for o in outs if o.due >= t and o.source == "memory"]
    return round(min(later) - t, 2) if later else math.nan


def timeline(outs: list[Outcome], ready: list[tuple[float, int]]) -> list[dict[str, Any]]:
    """Per second of the run: requests, errors, retried, hit rate, p99, ready replicas."""
    rows: list[dict[str, Any]] = []
    seconds = int(max((o.due for o in outs), default=0.0)) + 1
    for sec in range(seconds):
        sel = [o for o in outs if sec <= o.due < sec + 1]
        ok = [o for o in sel if o.status == 200]
        polls = [k for t, k in ready if sec <= t < sec + 1]
        rows.append({
            "t": sec,
            "requests": len(sel),
            "errors": sum(1 for o in sel if o.status == 0 or o.status >= 500),
            "retried": sum(1 for o in sel if o.attempts > 1),
            "hit_rate": round(sum(o.source == "memory" for o in ok) / len(ok), 3) if ok else None,
            "p99_ms": round(_pct([o.latency_s * 1000 for o in ok], 99), 1) if ok else None,
            "ready_replicas": round(sum(polls) / len(polls), 2) if polls else None,
        })  # fmt: skip
    return rows


def summarize_one(
    outs: list[Outcome], is_miss: list[bool], ready: list[tuple[float, int]]
) -> dict[str, Any]:
    ok = [o for o in outs if o.status == 200]
    lat_ms = [o.latency_s * 1000.0 for o in ok]
    causes: dict[str, int] = {}
    for o in outs:
        for c in o.causes:
            causes[c] = causes.get(c, 0) + 1
    hits = sum(o.source == "memory" for o in ok)
    ready_mean = sum(k for _, k in ready) / len(ready) if ready else math.nan
    return {
        "requests": len(outs),
        "meant_as_misses": sum(is_miss),
        "completed": len(ok),
        "errors": sum(1 for o in outs if o.status == 0 or o.status >= 500),
        "client_errors": sum(1 for o in outs if 400 <= o.status < 500),
        "retried_requests": sum(1 for o in outs if o.attempts > 1),
        "retries": sum(max(0, o.attempts - 1) for o in outs),
        "failovers": sum(o.failovers for o in outs),
        "retry_causes": causes,
        "p50_ms": round(_pct(lat_ms, 50), 2),
        "p99_ms": round(_pct(lat_ms, 99), 2),
        "max_ms": round(max(lat_ms), 2) if lat_ms else math.nan,
        "hit_rate": round(hits / len(ok), 4) if ok else math.nan,
        "readyz_polls": len(ready),
        "ready_replicas_mean": round(ready_mean, 2),
        "error_samples": [o.error for o in outs if o.error][:5],
    }


def summarize(
    outs: list[Outcome],
    is_miss: list[bool],
    events: dict[str, float],
    ready: list[tuple[float, int]],
) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for name in PHASES:
        idx = [i for i, o in enumerate(outs) if phase_of(o.due, events) == name]
        r = [p for p in ready if phase_of(p[0], events) == name]
        out[name] = {
            "from_s": round(outs[idx[0]].due, 2) if idx else math.nan,
            "to_s": round(outs[idx[-1]].due, 2) if idx else math.nan,
            **summarize_one([outs[i] for i in idx], [is_miss[i] for i in idx], r),
        }
    return out


# ------------------------------------------------------------------- report


def to_markdown(res: dict[str, Any]) -> str:
    cfg, m = res["config"], res["machine"]
    lines = [
        "# Faults under load",
        "",
        f"Command: `{res['command']}`  ",
        f"Machine: {m['cpus']} cores, {m['platform']}, Python {m['python']}. One redis-server, "
        "two `graspose serve` replicas (one uvicorn process and one solver worker each) and "
        "the load generator, all on these cores.  ",
        f"Load: open loop, {cfg['rate']:g} req/s for {cfg['duration_s']:g} s, "
        f"{cfg['miss_share'] * 100:.0f} % fresh grasps (misses), the rest the readings of "
        f"{cfg['pool']} re-grasps sent again as they were; latency from the scheduled send time.  ",
        "Faults (s from the start): "
        + ", ".join(f"{k} {v:.1f}" for k, v in res["events"].items())
        + ".",
        "",
        "| phase | s | requests | completed | errors | retried | failovers | p50 ms | "
        "p99 ms | max ms | hit rate | replicas ready (/readyz) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    rows = [*res["phases"].items(), ("total", res["total"])]
    for name, p in rows:
        span = f"{p['from_s']:.0f}–{p['to_s']:.0f}" if "from_s" in p else ""
        lines.append(
            f"| {name} | {span} | {p['requests']} | {p['completed']} | {p['errors']} | "
            f"{p['retried_requests']} | {p['failovers']} | {p['p50_ms']:.1f} | "
            f"{p['p99_ms']:.1f} | {p['max_ms']:.0f} | {p['hit_rate'] * 100:.1f} % | "
            f"{p['ready_replicas_mean']:.2f} of 2 |"
        )
    t = res["total"]
    lines += [
        "",
        f"Retry causes: {t['retry_causes'] or 'none'}; client errors (4xx): "
        f"{t['client_errors']}; scheduler's largest lag: {res['scheduler_max_lag_ms']} ms; "
        f"load generator CPU {res['client_cpu_s']} s; "
        f"first memory hit {res['first_hit_after_redis_restart_s']} s after Redis was back.",
        "",
        "Cores used (servers = both replicas and their solver workers; client = this load "
        "generator): "
        + "; ".join(
            f"{c['from_s']:.0f}–{c['to_s']:.0f} s: {c['servers']:.2f} + {c['client']:.2f}"
            for c in res["cpu_cores_used"]
        )
        + f".  Load average (1 min) before / after: {m['loadavg_1m_before_after']}.",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--duration", type=float, default=None, help="seconds of load (60; quick 30)")
    ap.add_argument("--rate", type=float, default=None, help="requests/s (50; quick 30)")
    ap.add_argument("--miss-share", type=float, default=0.25, help="share of fresh grasps")
    ap.add_argument("--quick", action="store_true", help="a short run (smoke)")
    ap.add_argument("--no-faults", action="store_true", help="the same load, no faults")
    ap.add_argument("--out", default="bench/results/load.json", help="JSON file (and .md beside)")
    args = ap.parse_args(argv)
    cfg = Config(
        duration_s=args.duration or (30.0 if args.quick else 60.0),
        rate=args.rate or (30.0 if args.quick else 50.0),
        miss_share=args.miss_share,
        pool=60 if args.quick else 120,
        redis_outage_s=3.0 if args.quick else 5.0,
        faults=not args.no_faults,
    )
    res = run(cfg)
    res["command"] = " ".join(["python bench/load.py", *(sys.argv[1:] if argv is None else argv)])
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2) + "\n")
    md = to_markdown(res)
    out.with_suffix(".md").write_text(md)
    print(md)
    return 0 if res["total"]["errors"] == 0 else 1


def run(cfg: Config) -> dict[str, Any]:
    """Start the cluster, run the load with its faults, stop everything; the results."""
    load_before = round(os.getloadavg()[0], 2)
    redis = Redis()
    servers: list[Server] = []
    try:
        started = time.monotonic()
        # both replicas start at once (each waits for its own /readyz)
        with concurrent.futures.ThreadPoolExecutor(2) as ex:
            futures = [ex.submit(Server, redis.url) for _ in range(2)]
        servers = [f.result() for f in futures if f.exception() is None]
        if len(servers) < 2:
            raise RuntimeError("a replica did not start")
        print(f"cluster up in {time.monotonic() - started:.1f} s: redis :{redis.port}, "
              f"replicas {[s.port for s in servers]}", flush=True)  # fmt: skip
        results = asyncio.run(run_load(cfg, redis, servers))
    finally:
        for s in servers:
            s.stop()
        redis.stop()
    return {
        "machine": {
            "cpus": os.cpu_count(),
            "loadavg_1m_before_after": [load_before, round(os.getloadavg()[0], 2)],
            "platform": platform.platform(),
            "python": platform.python_version(),
        },
        "config": cfg.__dict__,
        **results,
    }


if __name__ == "__main__":
    sys.exit(main())
