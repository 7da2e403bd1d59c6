"""``cabs-rig run`` and ``cabs-rig prototype``: the nodes on a bus, one scheduler, no threads."""

from __future__ import annotations

import ctypes
import gc
import os
import signal
import sys
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field
from typing import IO, Any

from cabs_rig.can.bus import BusTarget, open_bus, resolve_bus
from cabs_rig.can.codec import load_codec
from cabs_rig.config import Config
from cabs_rig.contract import Phase, Reason
from cabs_rig.errors import UsageError
from cabs_rig.hil.faults import Fault
from cabs_rig.hil.host import Host, HostTime
from cabs_rig.hil.host_model import HostModel
from cabs_rig.hil.limits import check_plan
from cabs_rig.hil.options import SessionOptions, StopSequencer
from cabs_rig.hil.prototype import RX_MESSAGES as RIG_RX
from cabs_rig.hil.prototype import TX_MESSAGES as RIG_TX
from cabs_rig.hil.prototype import Prototype
from cabs_rig.hil.scheduler import Pace, RealClock, Scheduler, Timing
from cabs_rig.model.readout import R_SKID

SIGNALS = {signal.SIGINT: Reason.SIGINT, signal.SIGTERM: Reason.SIGTERM}


def request_realtime() -> list[str]:
    """Ask for SCHED_FIFO and locked memory; returns what was refused (empty: all granted)."""
    refused = []
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
    except (PermissionError, OSError, AttributeError) as err:
        refused.append(f"SCHED_FIFO refused ({err})")
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(3) != 0:  # MCL_CURRENT | MCL_FUTURE
            refused.append(f"mlockall refused ({os.strerror(ctypes.get_errno())})")
    except (OSError, AttributeError) as err:
        refused.append(f"mlockall unavailable ({err})")
    return refused


@dataclass
class RunResult:
    summary: dict[str, Any]
    exit_code: int
    timing: dict[str, Any] = field(default_factory=dict)
    host: Host | None = None
    prototype: Prototype | None = None
    prototype_timing: Timing | None = None
    target: BusTarget | None = None
    recorder: Any = None


def timing_figures(t: Timing, wall_s: float, cpu_s: float) -> dict[str, Any]:
    """The host loop's timing for the summary's ``loop`` (lateness is wall-clock lateness)."""
    return {
        "cycles": t.cycles, "missed_cycles": t.missed, "max_missed_streak": t.max_missed_streak,
        "lateness_p50_us": t.percentile_us(50), "lateness_p99_us": t.percentile_us(99),
        "lateness_p999_us": t.percentile_us(99.9), "lateness_max_us": t.percentile_us(100),
        "late_cycles": t.late_cycles, "max_behind_ms": t.max_behind_ns / 1e6, "slips": t.slips,
        "slip_s": t.slip_ns / 1e9,
        "wall_s": wall_s, "cpu_share": cpu_s / wall_s if wall_s > 0 else None,
        "busy_mean_us": t.busy_ns / t.cycles / 1e3 if t.cycles else None,
        "busy_p50_us": t.busy_percentile_us(50), "busy_p99_us": t.busy_percentile_us(99),
    }


def default_pace(target: BusTarget, embed_prototype: bool) -> Pace:
    """``paced`` when every node closing the loop lives in this process (the embedded
    prototype), ``realtime`` otherwise."""
    return Pace.PACED if embed_prototype and target.virtual else Pace.REALTIME


def check_embedded(target: BusTarget, embed_prototype: bool) -> None:
    """The embedded simulated prototype runs only on python-can's virtual interface (exit 2)."""
    if embed_prototype and not target.virtual:
        raise UsageError(f"the embedded simulated prototype runs only on python-can's virtual interface, "
                         f"not on '{target.interface}': give --prototype none and a rig (or 'cabs-rig prototype')")


def check_pace(pace: Pace, target: BusTarget, embed_prototype: bool) -> None:
    """``paced`` and ``fast`` need every node in this process: refused on a real interface,
    or without the embedded prototype (exit 2)."""
    if pace == Pace.REALTIME:
        return
    if not target.virtual or not embed_prototype:
        where = f"interface '{target.interface}'" if not target.virtual else "a run without the embedded prototype"
        raise UsageError(f"--pace {pace.value} runs a simulation (simulated time, no cycle skipped) and needs every "
                         f"node in this process: not on {where}; use --pace realtime")


class StatusLine:
    """One live status line on a terminal, refreshed at 10 Hz; silent otherwise."""

    def __init__(self, stream: IO[str] | None) -> None:
        self.stream = stream
        self.on = stream is not None and hasattr(stream, "isatty") and stream.isatty()
        self.next_ns = 0

    def update(self, host: HostModel, now_ns: int, late_us: float, pace: str = "realtime") -> None:
        if not self.on or now_ns < self.next_ns or self.stream is None:
            return
        self.next_ns = now_ns + 100_000_000
        m = host.meas
        skid = f"{host.readout[R_SKID]:5.3f}" if host.phase == Phase.RUNNING else "    -"
        # paced and fast run simulated time: the wall clock is behind schedule, not late
        late = f"late {late_us:7.1f} us" if pace == "realtime" else f"behind schedule {late_us / 1e3:7.1f} ms"
        wait = getattr(host, "waiting", None)
        if wait and host.phase == Phase.ARMED:  # cooling or the interval: a phase of its own on the line
            self.stream.write(f"\r{pace:8s} {wait[:100]:100s} {late} ")
            self.stream.flush()
            return
        self.stream.write(f"\r{pace:8s} {host.phase.value:9s} v {host.speed_m_s * 3.6:6.2f} km/h  wheel "
                          f"{(m['wheel_speed_rad_s'] or 0.0) * host.radius * 3.6:6.2f} km/h  skid {skid}  "
                          f"p1 {m.get('pressure1_bar') or 0.0:5.1f} p2 {m.get('pressure2_bar') or 0.0:5.1f} bar  "
                          f"{late} ")
        self.stream.flush()

    def close(self) -> None:
        if self.on and self.stream is not None:
            self.stream.write("\n")
            self.stream.flush()


def warm_up(cfg: Config) -> None:
    """Call every compiled function once before the loop starts (loading numba's cache
    takes tens of milliseconds on first call: it must not land in a cycle)."""
    import numpy as np

    from cabs_rig.model.kernel import profile_value, road_segment
    from cabs_rig.model.lever_control import lever_control_step, new_control
    from cabs_rig.model.readout import new_readout, readout_step
    from cabs_rig.model.rig import MODE_RUN, initial_state, rig_cycle
    from cabs_rig.model.tyre import kd_coefficients
    from cabs_rig.model.vehicle import vehicle_step
    from cabs_rig.params import build_params

    p = build_params(cfg)
    x = initial_state(p, 10.0)
    rig_cycle(x, p, 1e-3, 2, MODE_RUN, 100.0, 10.0, *kd_coefficients(0.2, 0.6, 0.5), np.zeros(3))
    vehicle_step(10.0, 0.0, 100.0, 100.0, 1e-3, 0.01)
    readout_step(new_readout(), 0.0, 1e-3, 10.0, 40.0, 0.25, 0.5, 0.003)
    profile_value(0.5, np.array([0.0, 1.0]), np.array([0.0, 1.0]), 2)
    road_segment(0, 0.5, 10.0, np.array([0.0, 1.0]), np.array([-1.0, -1.0]), 2)
    lever_control_step(new_control(), 100.0, 50.0, 1e-3, 0.5, 10.0, 600.0, 20000.0)


def run_hil(cfg: Config, options: SessionOptions | None = None, stops: StopSequencer | None = None,
            **flat: Any) -> RunResult:
    """Run one dyno test: host (and the embedded prototype on the same virtual bus).

    ``options``: the session's bus, pace, embedded prototype and hooks
    (:class:`~cabs_rig.hil.options.SessionOptions`), or the same as flat keywords
    (``bus_args=``, ``embed_prototype=``, ``pace=``, ``clock=``, ``faults=``, ...; see
    :meth:`~cabs_rig.hil.options.SessionOptions.of`). ``stops``: the stops to run and their
    recorders (:class:`~cabs_rig.hil.options.StopSequencer`; default one stop, its recorder
    from the flat ``recorder=`` or ``recorder_factory(target)``, made and started once the
    buses are open, so a bus that fails to open leaves no recording).

    The plan is checked against the rig's limits before any bus opens
    (:func:`~cabs_rig.hil.limits.check_plan`); the embedded prototype runs only on
    python-can's ``virtual`` interface. A campaign runs several stops in one session:
    the sequencer's ``next_stop(host, summary)`` is called each time a stop has finished
    (the rig idle, or safe); it returns the next stop's config (the host's model continues
    from the last one, a new recording starts, and the schedule is rebased past the pause)
    or None to end. Returns the summary and the exit code.
    """
    if stops is None:
        stops = StopSequencer(flat.pop("recorder", None), flat.pop("recorder_factory", None))
    if options is None:
        options = SessionOptions.of(**flat)
    elif flat:
        raise TypeError(f"run_hil: give the options object or flat keywords, not both ({', '.join(flat)})")
    codec = load_codec()
    target, pace = _prepare(cfg, options, codec)
    clock = options.pace.clock if options.pace.clock is not None else RealClock()
    warm_up(cfg)
    if options.pace.realtime:
        for r in request_realtime():
            print(f"warning: --realtime: {r}", file=sys.stderr)
    with ExitStack() as stack:
        hbus = open_bus(target, receive_ids=codec.frame_ids(RIG_TX))
        stack.callback(hbus.shutdown)
        # from the bus's opening on, a signal is the loop's: it commands the safe state,
        # the recording is closed and the summary printed (not an exception out of here)
        signals = SignalRelay(stack) if options.hooks.install_signals else None
        pbus = None
        if options.bus.embed_prototype:
            pbus = open_bus(target, receive_ids=codec.frame_ids(RIG_RX))
            stack.callback(pbus.shutdown)
        stops.start(target, blocking=pace != Pace.REALTIME)
        sched = Scheduler(clock, spin_ns=int(cfg.get("loop.spin_us") * 1000), pace=pace)
        host = Host(cfg, hbus, codec=codec, sink=stops if stops.records else None,
                    time=HostTime(clock.epoch_ns, bus_timestamps=pace == Pace.REALTIME,
                                  wall_ns=clock.now_ns if pace == Pace.REALTIME else None))
        host.timing = sched.add(host)
        if signals is not None:
            signals.watch(host)
        loop = SessionLoop(host, stops, sched, cfg, pace, LostPolicy(host, abort=target.real),
                           StatusLine(options.hooks.status), options.hooks.on_host_cycle)
        proto, proto_timing = _embed(options, cfg, pbus, codec, sched, host)
        for node in options.hooks.extra_nodes:
            sched.add(node, offset_ns=getattr(node, "offset_ns", 0))
        if options.hooks.on_host is not None:
            options.hooks.on_host(host)
        wall, cpu = loop.run()
        return loop.result(wall, cpu, proto, proto_timing, target)


def _prepare(cfg: Config, options: SessionOptions, codec: Any) -> tuple[BusTarget, Pace]:
    """The bus and the pace, checked (with the plan) before anything opens (exit 2)."""
    bus_args = options.bus.args
    embed = options.bus.embed_prototype
    target = bus_args if isinstance(bus_args, BusTarget) else resolve_bus(bus_args, codec=codec)
    check_embedded(target, embed)
    pace = default_pace(target, embed) if options.pace.pace is None else Pace(options.pace.pace)
    check_pace(pace, target, embed)
    check_plan(cfg, codec)
    return target, pace


def _embed(options: SessionOptions, cfg: Config, pbus: Any, codec: Any, sched: Scheduler,
           host: Host) -> tuple[Prototype | None, Timing | None]:
    """The embedded simulated prototype on its bus and the scheduler (None without one)."""
    if pbus is None:
        return None, None
    po = options.prototype
    proto = Prototype(po.cfg or cfg, pbus, codec=codec, faults=list(po.faults), firmware=po.firmware)
    temps = {k: v for k, v in (po.temps_c or {}).items() if v is not None}
    if temps:
        from cabs_rig.model import layout as L

        for key, slot in (("disc1", L.X_DISC1_TEMP_C), ("disc2", L.X_DISC2_TEMP_C), ("cbd", L.X_CBD_TEMP_C)):
            if temps.get(key) is not None:
                proto.x[slot] = float(temps[key])
    # a simulated rig needs no sub-millisecond punctuality: it sleeps, it does not spin
    proto.spin_ns = 0
    # half a host period after the host: the rig applies the command the host just
    # sent and its reply is waiting at the host's next cycle; the two never collide
    return proto, sched.add(proto, offset_ns=host.period_ns // 2)


class SignalRelay:
    """SIGINT and SIGTERM, from the bus's opening on, handed to the host (its supervisor
    commands the safe state); one that came before the host exists is handed to it when
    it does. The old handlers come back when ``stack`` closes."""

    def __init__(self, stack: ExitStack) -> None:
        self.caught = 0
        self.hosts: list[Host] = []
        old = {s: signal.signal(s, self._on_signal) for s in SIGNALS}
        stack.callback(lambda: [signal.signal(s, h) for s, h in old.items()])

    def _on_signal(self, signum: int, frame: Any) -> None:
        self.caught = int(SIGNALS[signal.Signals(signum)])
        for h in self.hosts:
            h.signal = self.caught

    def watch(self, host: Host) -> None:
        host.signal = self.caught
        self.hosts.append(host)


class SessionLoop:
    """The scheduler's run and what happens after each host cycle: the recorder flushed
    and its loss heard, the sequencer's sampling, the status line, and, when a stop has
    finished in a session of several, the next stop."""

    def __init__(self, host: Host, stops: StopSequencer, sched: Scheduler, cfg: Config, pace: Pace,
                 lost_policy: LostPolicy, line: StatusLine, on_host_cycle: Callable[[Host], None] | None) -> None:
        self.host = host
        self.stops = stops
        self.sched = sched
        self.cfg = cfg
        self.pace = pace
        self.lost_policy = lost_policy
        self.line = line
        self.on_host_cycle = on_host_cycle
        sched.after_cycle = self.after_cycle

    def after_cycle(self, node: Any, k: int) -> bool:
        host = self.host
        if node is host:
            recorder = self.stops.recorder
            if recorder is not None:
                recorder.flush_cycle()
                lost = getattr(recorder, "lost", None)
                if lost is not None and self.lost_policy.heard is None:
                    self.lost_policy.hear(lost, recorder.loss_line())
            self.stops.cycle(host)
            if self.on_host_cycle is not None:
                self.on_host_cycle(host)
            clock = self.sched.clock
            self.line.update(host.model, clock.now_ns(), host.timing.last_late_ns / 1e3, self.pace.value)
            if host.finished and self.stops.sequential:
                return self._stop_finished()
        return host.finished

    def _stop_finished(self) -> bool:
        self.line.close()
        summary = stop_summary_of(self.host, self.cfg, self.pace, self.sched.clock, self.sched)
        following = self.stops.next_stop(self.host, summary)
        if following is None:
            return True
        # the rig is idle: a new stop, a new recording; the pause is not a stall
        self.lost_policy.reset()
        self.host.next_stop(following)
        self.sched.new_stop()
        self.sched.rebase()
        return False

    def run(self) -> tuple[float, float]:
        """Run the scheduler; the wall and CPU seconds (simulated time: the simulated seconds, no CPU)."""
        clock = self.sched.clock
        wall0, cpu0 = time.monotonic(), time.process_time()
        # No collector pauses inside the loop: what exists now is frozen out of its reach,
        # and the loop's own garbage is acyclic (freed by reference counting). Against wall-clock
        # deadlines (realtime, paced) the garbage is collected first (not frozen with the
        # rest); without deadlines (a simulated clock, or --pace fast) a pause costs nothing,
        # and a full collection of a big process (a test session: about 0.25 s) would be most
        # of a short stop's CPU.
        # A caller that froze objects itself (a test session freezes its imports) keeps its
        # freeze: unfreeze() would thaw everything, not only what this froze; the collector
        # is off for the loop all the same.
        if not clock.simulated and self.pace is not Pace.FAST:
            gc.collect()
        freezing = gc.get_freeze_count() == 0
        if freezing:
            gc.freeze()
        gc.disable()
        try:
            self.sched.run()
        finally:
            gc.enable()
            if freezing:
                gc.unfreeze()
            self.line.close()
        wall, cpu = time.monotonic() - wall0, time.process_time() - cpu0
        if clock.simulated:
            return (clock.now_ns() - self.sched.start_ns) / 1e9, 0.0
        return wall, cpu

    def result(self, wall: float, cpu: float, proto: Prototype | None, proto_timing: Timing | None,
               target: BusTarget) -> RunResult:
        """The session's summary (the last stop's, with the loop's timing) and exit code."""
        host = self.host
        timing = timing_figures(host.timing, wall, cpu)
        summary = host.summary()
        m = host.model
        summary["loop"] = loop_summary(m, self.cfg, self.pace, timing)
        code = int(m.reason) if m.reason is not None else 0
        if self.lost_policy.heard is not None:
            summary["recording_lost"] = self.lost_policy.heard
            code = code or int(Reason.RECORDING_LOST)
        return RunResult(summary, code, timing, host, proto, proto_timing, target, self.stops.recorder)


class LostPolicy:
    """What a run does when its recording is lost (the writer died, the disk filled, the file
    vanished), heard within a cycle of the writer's knowing it.

    Simulated (the embedded prototype): the stop goes on in memory, so its summary is
    still right, and the run ends with exit 10 (``recording_lost``). On a real rig
    (``abort``): the stop is aborted to the safe state at once, exit 10. A stop that nobody
    can prove happened cannot be a test result, and every further second of braking costs
    wear and heat that would have to be spent again for the re-run; the safe state is the
    rig's answer to every fault that leaves it blind to the record, as it is to one that
    leaves it blind to the bus.
    """

    def __init__(self, host: Host, *, abort: bool) -> None:
        self.host = host
        self.abort = abort
        self.heard: dict[str, Any] | None = None

    def hear(self, lost: dict[str, Any], line: str) -> None:
        """The recorder says its recording is lost: lost its record, line it in one line."""
        self.heard = dict(lost, phase=self.host.model.phase.value, policy="abort" if self.abort else "go on")
        if self.abort:
            self.host.recording_lost = line

    def reset(self) -> None:
        """A new stop, a new recording."""
        self.heard = None
        self.host.recording_lost = ""


def loop_summary(m: HostModel, cfg: Config, pace: Pace, timing: dict[str, Any]) -> dict[str, Any]:
    """The summary's ``loop``: the timing figures and the stall counts."""
    return {"rate_hz": cfg.get("loop.rate_hz"), "pace": pace.value, **timing,
            "stalls": m.stalls, "longest_gap_ms": m.longest_gap_ns / 1e6,
            "stalls_while_braking": m.stalls_while_braking, "stall_limit_ms": m.stall_limit_ns / 1e6}


def stop_summary_of(host: Host, cfg: Config, pace: Pace, clock: Any, sched: Scheduler) -> dict[str, Any]:
    """A finished stop's summary in a session of several (the loop's timing so far)."""
    wall = (clock.now_ns() - sched.stop_start_ns) / 1e9
    summary = host.summary()
    summary["loop"] = loop_summary(host.model, cfg, pace, timing_figures(host.timing, wall, 0.0))
    summary["exit_code"] = int(host.model.reason) if host.model.reason is not None else 0
    return summary


def run_prototype(cfg: Config, *, bus_args: Any, faults: list[Fault], duration_s: float | None,
                  clock: Any = None, announce: Callable[[str], None] | None = None,
                  firmware: str | None = None) -> dict[str, Any]:
    """``cabs-rig prototype``: the rig node alone on any interface, until a signal or
    ``duration_s``. ``announce`` gets one line once the bus is open (interface, rate, system);
    returns what happened: frames sent and received, the faults applied, why it ended.
    ``firmware``: the protocol side is the compiled rig firmware at that path."""
    codec = load_codec()
    clock = clock if clock is not None else RealClock()
    stop = {"signal": ""}
    warm_up(cfg)

    def on_signal(signum: int, frame: Any) -> None:
        stop["signal"] = signal.Signals(signum).name

    old = {s: signal.signal(s, on_signal) for s in SIGNALS}
    try:
        target = bus_args if isinstance(bus_args, BusTarget) else resolve_bus(bus_args, codec=codec)
        with open_bus(target, receive_ids=codec.frame_ids(RIG_RX)) as bus:
            proto = Prototype(cfg, bus, codec=codec, faults=faults, firmware=firmware)
            if announce is not None:
                announce(f"prototype on {target.describe()}: {proto.period_ns and 1e9 / proto.period_ns:g} Hz, "
                         f"system {cfg.get('system')}, " + (f"firmware {firmware}, " if firmware else "")
                         + f"{len(faults)} fault{'s' if len(faults) != 1 else ''} scheduled"
                         + (f", for {duration_s:g} s" if duration_s is not None else ", until SIGINT or SIGTERM"))
            sched = Scheduler(clock, spin_ns=int(cfg.get("loop.spin_us") * 1000))
            sched.add(proto)
            t_end = None if duration_s is None else clock.now_ns() + int(duration_s * 1e9)
            sched.run(should_stop=lambda: bool(stop["signal"]) or (t_end is not None and clock.now_ns() >= t_end))
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    received = {name: sum(v for k, v in counts.items()) for name, counts in proto.rx.by_message.items()}
    return {
        "interface": target.describe(), "rate_hz": 1e9 / proto.period_ns, "system": cfg.get("system"),
        "frames_sent": proto.sent, "frames_received": sum(received.values()), "received_by_message": received,
        "rx": dict(proto.rx.counts), "send_errors": proto.tx.failed, "receive_errors": proto.rx.recv_errors,
        "faults_applied": sorted(proto.faults_applied), "faults_scheduled": [str(f) for f in faults],
        "state": proto.state.name.lower(), "fault_bits": proto.fault_bits,
        "ended": stop["signal"] or (f"duration {duration_s:g} s reached" if duration_s is not None else "stopped"),
        "internal_errors": proto.internal_errors,
        "firmware": firmware,
    }
