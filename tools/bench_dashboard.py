#!/usr/bin/env python3
"""What the dashboard costs the loop: interleaved realtime runs with and without it.

    python tools/bench_dashboard.py [--runs 5] [--clients 1] [-- EXTRA RUN ARGS]

Each round runs ``cabs-rig run --pace realtime`` (the embedded prototype on the virtual bus,
the wall clock's deadlines, the stall policy on) three ways, in turn so that the machine's
mood is shared between them: ``plain`` without --dashboard; ``open`` with --dashboard and
``--clients`` headless WebSocket clients (aiohttp) reading the stream all through the run;
``idle`` with --dashboard and no client. From each run's summary it takes the host's
busy time per cycle (its median and mean: the host node's cycle, start to end, which
includes handing the cycle's records to the writer) and the wall-clock lateness (p99,
max) and the missed cycles; it prints every run, the medians over the runs of each way,
and the ratio open/plain against the target (within 10 %). Exits 1 if a run failed.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

TARGET = 0.10


def clients(url: str, n: int, stop: threading.Event, out: dict) -> None:
    import aiohttp

    async def one(i: int) -> None:
        async with aiohttp.ClientSession() as s, s.ws_connect(url.replace("http://", "ws://") + "ws") as ws:
            while not stop.is_set():
                try:
                    m = await ws.receive(timeout=0.5)
                except TimeoutError:
                    continue
                if m.type != aiohttp.WSMsgType.TEXT:
                    break
                json.loads(m.data)
                out["messages"] = out.get("messages", 0) + 1

    async def go() -> None:
        await asyncio.gather(*(one(i) for i in range(n)), return_exceptions=True)

    asyncio.run(go())


def run_once(way: str, out: Path, n_clients: int, extra: list[str]) -> dict:
    cmd = [sys.executable, "-m", "cabs_rig", "run", "--pace", "realtime", "--json", "-o", str(out), "--overwrite",
           *extra]
    if way != "plain":
        cmd += ["--dashboard", "0"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    got: dict = {}
    stop = threading.Event()
    watcher = None
    err_lines = []
    assert proc.stderr is not None
    if way != "plain":
        for line in proc.stderr:
            err_lines.append(line)
            if line.startswith("dashboard: http"):
                url = line.split()[1]
                if way == "open":
                    watcher = threading.Thread(target=clients, args=(url, n_clients, stop, got), daemon=True)
                    watcher.start()
                break
    stdout, stderr = proc.communicate(timeout=600)
    stop.set()
    if watcher is not None:
        watcher.join(10)
    try:
        s = json.loads(stdout)
    except ValueError:
        return {"way": way, "ok": False, "error": ("".join(err_lines) + stderr).strip().splitlines()[-1:]}
    lp = s["loop"]
    return {"way": way, "ok": proc.returncode == 0, "exit": s["exit_reason"], "busy_p50_us": lp["busy_p50_us"],
            "busy_mean_us": lp["busy_mean_us"], "late_p99_us": lp["lateness_p99_us"],
            "late_max_us": lp["lateness_max_us"], "missed": lp["missed_cycles"], "stalls": lp["stalls"],
            "messages": got.get("messages", 0), "dashboard": s.get("dashboard"),
            "writer_cpu_share": s["recording"].get("writer_cpu_share") or 0.0}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5, help="rounds (each: plain, open, idle); default 5")
    ap.add_argument("--clients", type=int, default=1, help="WebSocket clients for 'open' (default 1)")
    ap.add_argument("extra", nargs="*", help="more arguments for cabs-rig run (after --)")
    a = ap.parse_args()
    sys.stdout.reconfigure(line_buffering=True)  # a line per run as it ends, also into a file
    print(f"machine: {platform.node()} {platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}")
    print(f"cabs-rig run --pace realtime {' '.join(a.extra)}; {a.runs} rounds of plain / open ({a.clients} "
          f"client(s)) / idle, interleaved")
    rows: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="bench-dashboard-") as tmp:
        for r in range(a.runs):
            for way in ("plain", "open", "idle"):
                t = time.monotonic()
                res = run_once(way, Path(tmp) / f"{way}.mcap", a.clients, a.extra)
                res["round"] = r + 1
                rows.append(res)
                if not res["ok"]:
                    print(f"  round {r + 1} {way:5s} FAILED: {res.get('exit') or res.get('error')}")
                    continue
                d = res["dashboard"] or {}
                print(f"  round {r + 1} {way:5s} busy p50 {res['busy_p50_us']:6.1f} us mean {res['busy_mean_us']:6.1f} "
                      f"us | lateness p99 {res['late_p99_us']:7.1f} us max {res['late_max_us']:8.1f} us | missed "
                      f"{res['missed']:3d} stalls {res['stalls']:2d} | writer CPU {res['writer_cpu_share']:.0%} | "
                      f"{time.monotonic() - t:4.1f} s"
                      + (f" | {res['messages']} updates read, {d.get('dropped', 0)} dropped, feed "
                         f"{d.get('datagrams', 0)} datagrams" if way != "plain" else ""))
    ok = [x for x in rows if x["ok"]]
    print("medians over the rounds:")
    med = {}
    for way in ("plain", "open", "idle"):
        xs = [x for x in ok if x["way"] == way]
        if not xs:
            continue
        med[way] = {k: statistics.median(x[k] for x in xs) for k in ("busy_p50_us", "busy_mean_us", "late_p99_us",
                                                                     "late_max_us", "missed", "writer_cpu_share")}
        m = med[way]
        print(f"  {way:5s} ({len(xs)} runs): busy p50 {m['busy_p50_us']:.1f} us, mean {m['busy_mean_us']:.1f} us; "
              f"lateness p99 {m['late_p99_us']:.1f} us, max {m['late_max_us']:.0f} us; missed {m['missed']:.0f}; "
              f"writer CPU {m['writer_cpu_share']:.1%}")
    if "plain" in med and "open" in med:
        for key, what in (("busy_p50_us", "median host busy time per cycle"), ("late_p99_us", "p99 lateness")):
            ratio = med["open"][key] / med["plain"][key] if med["plain"][key] else float("nan")
            verdict = "OK" if ratio <= 1 + TARGET else "MISSED"
            print(f"  open / plain, {what}: {ratio:.3f} (target within {TARGET:.0%}) {verdict}")
    return 0 if len(ok) == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
