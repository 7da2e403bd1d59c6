#!/usr/bin/env python3
"""The default suite's time, beside a fixed yardstick measured in the same run.

This machine's speed moves: the same 1e8-step Python loop took 1.1 s and, minutes later,
2.2-2.7 s of wall time (with half of that as CPU time: the host lends the VM less). A suite
time alone cannot tell a slower suite from a slower host, so this prints, for one run:

1. the yardstick before: fixed pure-Python work (``sum(range(10**7))``), timed in two
   processes at once (one per core, as the suite's two workers run), the median of 7 each;
2. the suite (``python -m pytest -n auto`` unless other arguments are given): pytest's
   own figure, the wall time, and the CPU it took from ``/proc/stat`` (user, system, idle:
   idle is a core waiting, for a child, a browser or the last worker);
3. the yardstick after. Compare suite times only between runs whose yardsticks agree: the
   suite does not scale in proportion to it (measured: 122.4 s at 0.115/0.120 s, 161.4 s at
   0.232/0.127 s; its idle waits do not slow down with the host, and the host can change speed
   during the run), so no "suite / yardstick" figure is printed.

    python tools/bench_suite.py                  # the README's test command
    python tools/bench_suite.py -- -n auto -x     # other pytest arguments
    python tools/bench_suite.py --yardstick       # the yardstick alone (.ci/run prints it)
"""

from __future__ import annotations

import os
import platform
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
WORK = """import time
for _ in range(7):
    t = time.perf_counter()
    sum(range(10**7))
    print(time.perf_counter() - t)
"""


def yardstick(cores: int = 2) -> float:
    """The fixed work's time (s): the median over ``cores`` processes run at once, 7 times each."""
    procs = [subprocess.Popen([sys.executable, "-c", WORK], stdout=subprocess.PIPE, text=True) for _ in range(cores)]
    times = [float(x) for p in procs for x in p.communicate()[0].split()]
    return statistics.median(times)


def cpu_jiffies() -> list[int]:
    """The first line of ``/proc/stat``: user, nice, system, idle, iowait, irq, softirq, steal
    (in clock ticks: ``SC_CLK_TCK`` a second)."""
    return [int(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:9]]


def main(argv: list[str]) -> int:
    if argv[:1] == ["--yardstick"]:
        print(f"yardstick: {yardstick():.3f} s (sum(range(10**7)), two processes at once; "
              f"load average {os.getloadavg()[0]:.2f}; see tools/bench_suite.py)")
        return 0
    args = argv[1:] if argv[:1] == ["--"] else argv
    args = args or ["-n", "auto"]
    print(f"machine: {platform.node()} {platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, load average {os.getloadavg()[0]:.2f}")
    y0 = yardstick()
    print(f"yardstick before: {y0:.3f} s")
    j0, w0 = cpu_jiffies(), time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", *args], cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - w0
    tick = os.sysconf("SC_CLK_TCK")
    d = [(b - a) / tick for a, b in zip(j0, cpu_jiffies(), strict=True)]
    y1 = yardstick()
    tail = [line for line in r.stdout.splitlines() if re.search(r"\d+ (passed|failed)", line)]
    print(f"suite: {tail[-1].strip('= ') if tail else 'no summary line'} (pytest exit {r.returncode})")
    print(f"  wall {wall:.1f} s; CPU user {d[0] + d[1]:.1f} s, system {d[2]:.1f} s, idle {d[3] + d[4]:.1f} s, "
          f"steal {d[7]:.1f} s (both cores)")
    print(f"yardstick after: {y1:.3f} s")
    if r.returncode:
        print(r.stdout[-3000:], r.stderr[-2000:], sep="\n")
    return r.returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
