"""How fast Python runs and how tightly a sleep-paced loop keeps time, here.

For comparing the tools/vcan-vm guest with its host. The rig's own loop (sleep, then
spin, with the project's scheduler) is measured by tools/bench_loop.py; this one is
deliberately bare: ``time.sleep`` only, no spin, no project code.

Run it on the host and inside the VM, and compare::

    python tools/vcan/bench_vm.py
    tools/vcan-vm -- python tools/vcan/bench_vm.py --can vcan0

Three measurements, printed one a line as ``name key=value ...``:

- ``busy``: a fixed pure-Python loop (integer arithmetic, ``--busy-n`` iterations),
  best of ``--repeat`` runs, in seconds; the host/guest ratio of the two is the
  guest's slowdown for interpreter-bound code.
- ``deadline``: a loop paced like python-can's periodic sender, against absolute
  deadlines (``due += period; sleep(due - now)``) at ``--rate-hz`` for
  ``--seconds``; lateness of each wake-up after its deadline, p50/p99/max in
  microseconds, and how many wake-ups came more than one period late.
- ``can`` (with ``--can CHANNEL``): one-way latency on a SocketCAN channel, send on one
  bus, blocking receive on a second bus in the same thread, p50/p99/max in
  microseconds, from ``time.perf_counter`` (not the kernel timestamp).
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable, Sequence


def busy_loop(n: int) -> int:
    """A fixed amount of interpreter work: ``n`` iterations of integer arithmetic."""
    acc = 0
    for i in range(n):
        acc = (acc + i * i) % 1_000_003
    return acc


def time_busy(n: int, repeat: int, clock: Callable[[], float] = time.perf_counter) -> float:
    """Best of ``repeat`` runs of :func:`busy_loop`, in seconds."""
    best = float("inf")
    for _ in range(repeat):
        t0 = clock()
        busy_loop(n)
        best = min(best, clock() - t0)
    return best


def deadline_lateness(
    period_s: float,
    duration_s: float,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> list[float]:
    """Run a loop paced on absolute deadlines; return each wake-up's lateness in seconds.

    Deadlines are ``start + k * period_s``; a late wake-up does not move later
    deadlines (errors do not accumulate). Lateness is ``clock()`` after the sleep minus
    the deadline, so never negative on a monotonic clock that ``sleep`` respects.
    """
    lateness: list[float] = []
    start = clock()
    due = start
    end = start + duration_s
    while due < end:
        due += period_s
        delay = due - clock()
        if delay > 0:
            sleep(delay)
        lateness.append(clock() - due)
    return lateness


def percentile(sorted_values: Sequence[float], q: float) -> float:
    """Nearest-rank percentile of already sorted values, ``q`` in [0, 100]."""
    k = max(0, min(len(sorted_values) - 1, round(q / 100 * len(sorted_values)) - 1))
    return sorted_values[k]


def summary_us(values_s: Sequence[float]) -> str:
    v = sorted(values_s)
    return (
        f"p50_us={percentile(v, 50) * 1e6:.0f} p99_us={percentile(v, 99) * 1e6:.0f} "
        f"max_us={v[-1] * 1e6:.0f} mean_us={statistics.fmean(v) * 1e6:.0f}"
    )


def can_latency(channel: str, frames: int) -> list[float]:
    """One-way send-to-receive latency on a SocketCAN channel, in seconds per frame."""
    import can  # only this measurement needs python-can

    out: list[float] = []
    with (
        can.Bus(interface="socketcan", channel=channel) as tx,
        can.Bus(interface="socketcan", channel=channel) as rx,
    ):
        msg = can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False)
        for _ in range(frames):
            t0 = time.perf_counter()
            tx.send(msg)
            got = rx.recv(timeout=1.0)
            t1 = time.perf_counter()
            if got is None:
                raise TimeoutError(f"no frame back on {channel} within 1 s")
            out.append(t1 - t0)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--busy-n", type=int, default=2_000_000)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--rate-hz", type=float, default=1000.0)
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--can", metavar="CHANNEL", help="also measure SocketCAN latency")
    parser.add_argument("--frames", type=int, default=2000)
    args = parser.parse_args(argv)

    busy_s = time_busy(args.busy_n, args.repeat)
    print(f"busy n={args.busy_n} best_s={busy_s:.4f} "
          f"ns_per_iter={busy_s / args.busy_n * 1e9:.1f}", flush=True)  # fmt: skip

    period_s = 1.0 / args.rate_hz
    lateness = deadline_lateness(period_s, args.seconds)
    missed = sum(1 for x in lateness if x > period_s)
    print(f"deadline rate_hz={args.rate_hz:g} seconds={args.seconds:g} n={len(lateness)} "
          f"{summary_us(lateness)} over_one_period={missed}", flush=True)  # fmt: skip

    if args.can:
        lat = can_latency(args.can, args.frames)
        print(f"can channel={args.can} frames={args.frames} {summary_us(lat)}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
