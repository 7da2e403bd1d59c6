"""One thread, many nodes: a deadline scheduler with an injected clock.

The interpreter lock's switch interval is 5 ms, so a second Python thread beside a 1 kHz
loop makes it miss cycles by milliseconds. Every node that lives in this process (the host,
the embedded prototype) therefore runs its cycles from one :class:`Scheduler`, each on its
own absolute deadlines (``next = start + k * period``, as python-can's periodic sender
does), so errors never accumulate.

Waiting sleeps until ``spin_ns`` before the deadline, then spins: ``time.sleep`` here wakes
50-200 us late and sometimes by milliseconds. The clock and the sleep are injected, so the
tests run on a :class:`FakeClock` in lockstep.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Protocol


class Clock(Protocol):
    def now_ns(self) -> int: ...

    def sleep(self, seconds: float) -> None: ...


class RealClock:
    """``time.monotonic_ns`` and ``time.sleep``; :meth:`epoch_ns` maps it to Unix time."""

    def __init__(self) -> None:
        self._mono0 = time.monotonic_ns()
        self._epoch0 = time.time_ns()

    def now_ns(self) -> int:
        return time.monotonic_ns()

    def sleep(self, seconds: float) -> None:
        time.sleep(seconds)

    def epoch_ns(self, mono_ns: int) -> int:
        return self._epoch0 + (mono_ns - self._mono0)


class FakeClock:
    """A clock that only moves when slept on: the scheduler runs in lockstep, instantly."""

    def __init__(self, start_ns: int = 0, epoch0_ns: int = 1_767_225_600_000_000_000) -> None:
        self.t = start_ns
        self._epoch0 = epoch0_ns - start_ns

    def now_ns(self) -> int:
        return self.t

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            self.t += int(round(seconds * 1e9))

    def epoch_ns(self, mono_ns: int) -> int:
        return self._epoch0 + mono_ns

    def advance(self, ns: int) -> None:
        self.t += ns


class Node(Protocol):
    """A periodic participant: ``cycle`` runs once per period at its deadline. A node may
    carry its own ``spin_ns`` (how long to spin before its deadline) instead of the
    scheduler's."""

    name: str
    period_ns: int

    def cycle(self, k: int, deadline_ns: int, now_ns: int) -> None: ...


@dataclass
class Timing:
    """Per-node loop timing: lateness of each cycle's start past its deadline."""

    cycles: int = 0
    missed: int = 0
    missed_streak: int = 0
    max_missed_streak: int = 0
    lateness_ns: list[int] = field(default_factory=list)
    busy_ns: int = 0

    def percentile_us(self, q: float) -> float:
        if not self.lateness_ns:
            return 0.0
        s = sorted(self.lateness_ns)
        i = min(len(s) - 1, max(0, int(round(q / 100.0 * (len(s) - 1)))))
        return s[i] / 1e3


@dataclass
class _Entry:
    node: Node
    k: int
    next_ns: int
    timing: Timing


class Scheduler:
    """Run nodes on their deadlines until :meth:`stop` or ``should_stop()``.

    ``spin_ns``: how long before a deadline the wait stops sleeping and spins (0: sleep
    only). A cycle that starts more than one period late counts the periods it skipped as
    missed, and its deadlines skip ahead (never run twice to catch up).
    """

    def __init__(self, clock: Clock, spin_ns: int = 200_000, keep_lateness: bool = True) -> None:
        self.clock = clock
        self.spin_ns = spin_ns
        self.keep_lateness = keep_lateness
        self._entries: list[_Entry] = []
        self._stop = False
        self.start_ns = 0

    def add(self, node: Node, offset_ns: int = 0) -> Timing:
        """Add a node whose first deadline is ``offset_ns`` after the start."""
        t = Timing()
        self._entries.append(_Entry(node, 0, offset_ns, t))
        return t

    def timing(self, node: Node) -> Timing:
        for e in self._entries:
            if e.node is node:
                return e.timing
        raise KeyError(node.name)

    def stop(self) -> None:
        self._stop = True

    def _wait_until(self, deadline_ns: int, spin_ns: int) -> int:
        clock = self.clock
        now = clock.now_ns()
        remaining = deadline_ns - now
        if remaining > spin_ns:
            clock.sleep((remaining - spin_ns) / 1e9)
            now = clock.now_ns()
        while now < deadline_ns:
            if isinstance(clock, FakeClock):
                clock.t = deadline_ns
                return deadline_ns
            now = clock.now_ns()
        return now

    def run(self, should_stop: Callable[[], bool] | None = None) -> None:
        """Run until :meth:`stop` is called (by a node or a signal handler) or ``should_stop()``."""
        self._stop = False
        self.start_ns = self.clock.now_ns()
        for e in self._entries:
            e.next_ns += self.start_ns
        while not self._stop and not (should_stop is not None and should_stop()):
            e = min(self._entries, key=lambda en: en.next_ns)
            spin = getattr(e.node, "spin_ns", None)
            now = self._wait_until(e.next_ns, self.spin_ns if spin is None else spin)
            period = e.node.period_ns
            late = now - e.next_ns
            t = e.timing
            skipped = late // period if late >= period else 0
            if skipped:
                t.missed += skipped
                t.missed_streak += skipped
                t.max_missed_streak = max(t.max_missed_streak, t.missed_streak)
                e.k += skipped
                e.next_ns += skipped * period
                late -= skipped * period
            else:
                t.missed_streak = 0
            t.cycles += 1
            if self.keep_lateness:
                t.lateness_ns.append(now - e.next_ns)
            e.node.cycle(e.k, e.next_ns, now)
            t.busy_ns += self.clock.now_ns() - now
            e.k += 1
            e.next_ns += period
