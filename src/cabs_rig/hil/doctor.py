"""``cabs-rig doctor``: can this machine hold the loop, and is the rig reachable?

A preflight before a test campaign (and, in a short form, before ``run`` arms a real
interface). It measures and reports:

- **timing**: a bare deadline loop (the scheduler with a node that does nothing, the idea of
  rt-tests' ``cyclictest``; ``tools/bench_loop.py`` runs the same one) at ``loop.rate_hz``
  for a few seconds: lateness p50, p99, p99.9 and max, missed cycles, and *stalls*, cycles
  that started later than the run's stall limit (half the rig's host timeout, 10 ms);
- **realtime**: whether SCHED_FIFO and mlockall are granted (tried, then undone), and why not;
  whether the kernel is PREEMPT_RT;
- **cpu**: the frequency governor of each CPU and the isolated cores, where ``/sys`` shows them;
- **numba_cache**: its folder and whether it is writable;
- **can**: for socketcan, the interface from ``ip -json -details -statistics link show``: up,
  bit rate, state, error counters (a vcan has none of the last three);
- **bus** (any python-can interface named with ``-i`` or ``--can-config``): the bus opened
  read-only (nothing is ever sent on it), python-can's ``bus.state``, its channel info,
  the error counters the interface exposes (pcan's status, kvaser's statistics, the error
  frames seen), and a listen of ``--listen`` seconds for our DBC's frames: RigInfo's brake
  system, hashes and software version against what this config expects, and every rig
  message's frame rate against the DBC's cycle time;
- **adapters** (without ``-i``): what ``can.detect_available_configs()`` finds;
- **hashes**: the DBC's and the config's.

Verdict (thresholds): ``no`` when the bus cannot be opened, a real interface is missing,
down, bus-off or at another bit rate, nothing answers on it, RigInfo does not match, or
when the bare loop stalls past the stall limit or its p99 lateness is over a quarter of the
period; ``marginal`` when it misses cycles but stays under the limit, or a rig message runs
off its cycle time, or error frames were seen; ``yes`` otherwise. Each comes with the reason
and what to do about it. Exit codes: 0 yes, 1 marginal or no, 2 usage.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import gc
import json
import logging
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path
from typing import IO, Any

from cabs_rig.config import Config
from cabs_rig.contract import percentile
from cabs_rig.hil.limits import stall_limit_s
from cabs_rig.hil.scheduler import Clock, RealClock, Scheduler, Timing

__all__ = ["BareLoop", "bare_loop", "bring_up_advice", "bus_facts", "can_probe", "cpu_facts", "detect_adapters",
           "listen", "parse_ip_link", "preflight_gate", "realtime_facts", "report", "rig_verdict", "timing_facts",
           "verdict"]

SYS_CPU = Path("/sys/devices/system/cpu")


class _Probe:
    """The bare loop's node: does nothing but note when each cycle started."""

    name = "bare"

    def __init__(self, period_ns: int) -> None:
        self.period_ns = period_ns
        self.starts: list[int] = []

    def cycle(self, k: int, deadline_ns: int, now_ns: int) -> None:
        self.starts.append(now_ns)


@dataclass
class BareLoop:
    """What the bare loop measured: its :class:`Timing` and each cycle's start (ns)."""

    timing: Timing
    starts: list[int]

    @property
    def gaps_ns(self) -> list[int]:
        """Time between consecutive cycle starts: a stall shows as one long gap."""
        s = self.starts
        return [b - a for a, b in pairwise(s)]


def bare_loop(rate_hz: float, seconds: float, *, spin_us: float = 200.0, clock: Clock | None = None) -> BareLoop:
    """The bare deadline loop: the scheduler at ``rate_hz`` with a node that does nothing,
    for ``seconds`` (realtime pace: lateness is the machine's). ``clock`` injects the time
    (tests inject a bad one)."""
    clock = clock if clock is not None else RealClock()
    sched = Scheduler(clock, spin_ns=int(spin_us * 1000))
    probe = _Probe(int(round(1e9 / rate_hz)))
    timing = sched.add(probe)
    end = None

    def done(node: Any, k: int) -> bool:
        nonlocal end
        if end is None:
            end = probe.starts[0] + int(seconds * 1e9)
        return clock.now_ns() >= end

    sched.after_cycle = done
    was = gc.isenabled()
    if not clock.simulated:  # a pause costs a simulated clock nothing (hil/runner.py)
        gc.collect()
    gc.disable()
    try:
        sched.run()
    finally:
        if was:
            gc.enable()
    return BareLoop(timing, probe.starts)


def timing_facts(loop: BareLoop, rate_hz: float, stall_limit_ms: float) -> dict[str, Any]:
    """The ``timing`` part of the report: lateness percentiles (us), missed cycles, and the
    stalls (gaps between two cycle starts at or past ``stall_limit_ms``)."""
    t = loop.timing
    late = sorted(t.lateness_ns)

    def us(q: float) -> float:
        v = percentile(late, q)
        return 0.0 if v is None else v / 1e3

    gaps = loop.gaps_ns
    limit_ns = stall_limit_ms * 1e6
    span = (loop.starts[-1] - loop.starts[0]) / 1e9 if len(loop.starts) > 1 else 0.0
    return {"p50_us": us(50), "p99_us": us(99), "p999_us": us(99.9), "max_us": us(100), "missed": t.missed,
            "max_missed_streak": t.max_missed_streak, "stalls": sum(1 for g in gaps if g >= limit_ns),
            "stall_limit_ms": stall_limit_ms, "longest_gap_ms": max(gaps, default=0) / 1e6,
            "cycles": t.cycles, "seconds": round(span, 6)}


def _try_fifo() -> tuple[bool, str]:
    try:
        before = os.sched_getscheduler(0)
        param = os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, before, param)
        return True, ""
    except (PermissionError, OSError, AttributeError) as err:
        return False, getattr(err, "strerror", None) or str(err)


MCL_CURRENT, MCL_ONFAULT = 1, 4


def _try_mlockall() -> tuple[bool, str]:
    """Whether this process may lock its memory (``mlockall``), tried and undone.

    With ``MCL_ONFAULT`` (Linux 4.4 on): the kernel checks the same permission and the same
    limit (``RLIMIT_MEMLOCK`` against the whole mapping, unless ``CAP_IPC_LOCK``) as for
    ``MCL_CURRENT`` alone, without first reading every mapped page in. That read-in is what
    ``run --realtime`` wants; for the question it cost 3.4 s in a large process (a test
    session beside a Dask client), 0.3 s here for 1 GB. A kernel without it (EINVAL):
    ``MCL_CURRENT`` alone."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_ONFAULT) != 0:
            err = ctypes.get_errno()
            if err != errno.EINVAL or libc.mlockall(MCL_CURRENT) != 0:
                return False, os.strerror(ctypes.get_errno())
        libc.munlockall()
        return True, ""
    except (OSError, AttributeError) as err:
        return False, str(err)


def realtime_facts(uname_version: str | None = None,
                   realtime_file: Path = Path("/sys/kernel/realtime")) -> dict[str, Any]:
    """SCHED_FIFO, mlockall (each tried and undone) and PREEMPT_RT, with reasons."""
    fifo, why_fifo = _try_fifo()
    lock, why_lock = _try_mlockall()
    version = os.uname().version if uname_version is None else uname_version
    rt_flag = realtime_file.read_text().strip() == "1" if realtime_file.exists() else False
    preempt_rt = "PREEMPT_RT" in version or rt_flag
    return {
        "sched_fifo": {"granted": fifo, "reason": why_fifo or None},
        "mlockall": {"granted": lock, "reason": why_lock or None},
        "preempt_rt": {"granted": preempt_rt,
                       "reason": None if preempt_rt else f"uname -v says {version!r} (no PREEMPT_RT)"},
    }


def cpu_facts(sys_cpu: Path = SYS_CPU) -> dict[str, Any]:
    """Each CPU's frequency governor and the isolated cores (``None`` where ``/sys`` does not say)."""
    governors: dict[str, str] = {}
    for g in sorted(sys_cpu.glob("cpu[0-9]*/cpufreq/scaling_governor")):
        try:
            governors[g.parent.parent.name] = g.read_text().strip()
        except OSError:
            continue
    iso = sys_cpu / "isolated"
    try:
        isolated = iso.read_text().strip() if iso.exists() else None
    except OSError:
        isolated = None
    return {"governors": governors or None, "isolated": isolated if isolated else ([] if iso.exists() else None)}


def parse_ip_link(text: str, name: str) -> dict[str, Any]:
    """The ``can`` part of the report from ``ip -json -details -statistics link show NAME``."""
    try:
        links = json.loads(text)
    except ValueError:
        return {"interface": name, "exists": False, "reason": "ip printed no JSON"}
    link = next((x for x in links if x.get("ifname") == name), None) if isinstance(links, list) else None
    if link is None:
        return {"interface": name, "exists": False, "reason": f"no interface {name}"}
    info = link.get("linkinfo") or {}
    data = info.get("info_data") or {}
    xstats = info.get("info_xstats") or {}
    stats = link.get("stats64") or link.get("stats") or {}
    berr = data.get("berr_counter")
    return {
        "interface": name, "exists": True, "kind": info.get("info_kind"),
        "up": "UP" in (link.get("flags") or []),
        "operstate": link.get("operstate"),
        "bitrate": (data.get("bittiming") or {}).get("bitrate"),
        "state": data.get("state"),
        "berr_counter": {"tx": berr.get("tx"), "rx": berr.get("rx")} if isinstance(berr, dict) else None,
        "bus_errors": xstats.get("bus_error"), "bus_off": xstats.get("bus_off"),
        "error_passive": xstats.get("error_passive"), "error_warning": xstats.get("error_warning"),
        "restarts": xstats.get("restarts"),
        "rx_errors": (stats.get("rx") or {}).get("errors"), "tx_errors": (stats.get("tx") or {}).get("errors"),
        "rx_dropped": (stats.get("rx") or {}).get("dropped"),
    }


def can_probe(interface: str | None, channel: Any,
              run_ip: Callable[[list[str]], str] | None = None) -> dict[str, Any]:
    """The ``can`` part of the report for the interface a run would open."""
    if interface in (None, "virtual"):
        return {"interface": "virtual", "exists": True, "up": True,
                "reason": "python-can's in-process bus: nothing to probe"}
    if interface != "socketcan":
        return {"interface": interface, "exists": None,
                "reason": "ip's view is socketcan's; this interface's own state and counters are under bus"}
    name = str(channel or "can0")
    if run_ip is None:
        ip = shutil.which("ip") or "/usr/sbin/ip"

        def run_ip(argv: list[str]) -> str:
            r = subprocess.run([ip, *argv], capture_output=True, text=True, timeout=10)
            return r.stdout

    try:
        text = run_ip(["-json", "-details", "-statistics", "link", "show", name])
    except (OSError, subprocess.SubprocessError) as err:
        return {"interface": name, "exists": None, "reason": f"cannot run ip: {err}"}
    return parse_ip_link(text or "[]", name)


def verdict(timing: dict[str, Any], rate_hz: float, can: dict[str, Any] | None = None,
            realtime: dict[str, Any] | None = None, cpu: dict[str, Any] | None = None) -> tuple[str, str, list[str]]:
    """``(verdict, reason, remedies)`` from the measured facts (thresholds in the module docstring)."""
    period_us = 1e6 / rate_hz
    remedies: list[str] = []
    rt = realtime or {}
    if rt.get("sched_fifo", {}).get("granted"):
        remedies.append("run with --realtime (SCHED_FIFO and locked memory are granted here)")
    else:
        remedies.append("run as root or with CAP_SYS_NICE so that --realtime can have SCHED_FIFO")
    if not (cpu or {}).get("isolated"):
        remedies.append("isolate a core for the loop (isolcpus= or a cpuset) and keep other work off it")
    if not rt.get("preempt_rt", {}).get("granted"):
        remedies.append("use a PREEMPT_RT kernel")
    remedies.append(f"lower loop.rate_hz (now {rate_hz:g} Hz): the stall limit stays, the periods grow")
    if can is not None and can.get("exists") is False:
        name = str(can.get("interface"))
        return "no", f"CAN interface {name} does not exist", bring_up_advice("socketcan", name, "missing")
    if can is not None and can.get("exists") and can.get("up") is False:
        name = str(can.get("interface"))
        return "no", f"CAN interface {name} is down", bring_up_advice("socketcan", name, "down")
    limit_ms = timing["stall_limit_ms"]
    if timing["stalls"]:
        return "no", (f"the bare loop stalled for {timing['longest_gap_ms']:.1f} ms, past the run's stall limit "
                      f"({limit_ms:g} ms): a run would go safe (exit 7)"), remedies
    if timing["p99_us"] > period_us / 4:
        return "no", (f"the bare loop's p99 lateness is {timing['p99_us']:.0f} us, over a quarter of the "
                      f"{period_us:.0f} us period"), remedies
    if timing["missed"]:
        return "marginal", (f"the bare loop missed {timing['missed']} cycles (stalls up to "
                            f"{timing['longest_gap_ms']:.1f} ms), under the {limit_ms:g} ms stall limit: a run holds, "
                            f"with stalls recorded"), remedies
    return "yes", f"the bare loop held {rate_hz:g} Hz: p99 {timing['p99_us']:.0f} us, no cycle missed", []


# --- bring-up: the adapter, the bus, the rig ------------------------------------------------

#: Interfaces ``detect_available_configs`` is not asked about: ``virtual`` only lists this
#: process's own channels, ``udp_multicast`` is no adapter (and never used here), and
#: ``socketcand`` listens on the network for beacons for seconds.
DETECT_SKIP = frozenset({"virtual", "udp_multicast", "socketcand"})

#: What each python-can interface needs on the rig PC beyond python-can (the README's
#: "Bringing up a real rig" says it at length).
NEEDS = {
    "socketcan": "Linux only: the adapter's kernel driver (peak_usb, kvaser_usb, gs_usb, mcp251x, ...), iproute2's "
                 "ip; can-utils for candump; nothing from PyPI",
    "pcan": "PEAK's PCAN-Basic library (Windows: PCANBasic.dll from PEAK's driver package; Linux: libpcanbasic.so "
            "from PEAK's PCAN-Basic for Linux, over PEAK's own pcan driver) and, from PyPI, uptime "
            "(pip install 'cabs-rig[rig]') for timestamps in Unix time",
    "kvaser": "Kvaser's CANlib (Windows: Kvaser Drivers for Windows; Linux: linuxcan, libcanlib.so)",
    "vector": "Windows: Vector's XL Driver Library (vxlapi64.dll) and the channel assigned to an application in "
              "Vector Hardware Config",
    "slcan": "pyserial from PyPI (pip install 'cabs-rig[rig]'); the channel is the serial port "
             "(/dev/ttyACM0@115200, COM3)",
    "gs_usb": "gs_usb and pyusb from PyPI (pip install 'cabs-rig[rig]') and libusb; on Linux the kernel's gs_usb "
              "driver through socketcan is simpler",
}

UP = "sudo ip link set {name} up type can bitrate {bitrate} restart-ms 100"


def bring_up_advice(interface: str, channel: Any, problem: str, bitrate: int = 1_000_000) -> list[str]:
    """What to do about ``problem`` (``missing``, ``down``, ``bitrate``, ``bus-off``, ``passive``,
    ``open``, ``silent``, ``mismatch``) on a python-can ``interface`` and ``channel``: real
    bring-up steps for real hardware, ``tools/vcan-setup`` only for a vcan."""
    name = str(channel or "can0")
    up = UP.format(name=name, bitrate=bitrate)
    if interface == "socketcan" and name.startswith("vcan") and problem in ("missing", "down", "open"):
        return [f"create and raise it: sudo tools/vcan-setup (or sudo ip link add dev {name} type vcan && "
                f"sudo ip link set {name} up)"]
    if problem == "missing":
        return ["plug the adapter in and find its interface: ip -details link show type can; dmesg | grep -i can "
                "(the driver: peak_usb, kvaser_usb, gs_usb, mcp251x, ...)", f"bring it up: {up}",
                "the README's 'Bringing up a real rig' goes step by step"]
    if problem == "down":
        return [f"bring it up at the DBC's bit rate: {up}", "then check it: ip -details -statistics link show " + name]
    if problem == "bitrate":
        return [f"set the DBC's bit rate: sudo ip link set {name} down; {up}"]
    if problem in ("bus-off", "passive"):
        return ["check the wiring: CAN_H, CAN_L and ground to the rig, 120 ohm at each end of the bus (about 60 ohm "
                "between CAN_H and CAN_L with everything powered off), the same bit rate on every node",
                f"a bus-off controller restarts by itself with restart-ms 100 ({up}); watch the error counters: "
                f"ip -details -statistics link show {name}"]
    if problem == "silent":
        return ["is the rig powered, its controller running, on this adapter and channel?",
                f"is every node at the DBC's {bitrate} bit/s, and the bus terminated (120 ohm at each end)?",
                f"watch the raw bus: candump -td -e {name}" if interface == "socketcan"
                else "watch the raw bus with the adapter vendor's tool"]
    if problem == "mismatch":
        return ["load the same brake system, rig config and DBC on the rig as here (the hashes above), or accept "
                "the rig's config hash with --set loop.expect_config_hash=0xNNNN after checking why it differs"]
    needs = NEEDS.get(interface)
    out = [f"{interface} needs {needs}"] if needs else []
    if interface in ("pcan", "kvaser", "gs_usb"):
        out.append("on Linux the kernel driver through SocketCAN needs no vendor library: -i socketcan -c can0")
    return out


def detect_adapters(interfaces: list[str] | None = None) -> dict[str, Any]:
    """What ``can.detect_available_configs`` finds on ``interfaces`` (default: every
    interface python-can knows, but :data:`DETECT_SKIP`); python-can's import warnings for
    vendor modules that are not installed are kept out of the terminal."""
    import can

    names = interfaces if interfaces is not None else sorted(set(can.VALID_INTERFACES) - DETECT_SKIP)
    before = logging.root.manager.disable  # vendor modules log from loggers of their own names
    logging.disable(logging.CRITICAL)
    try:
        found = can.detect_available_configs(interfaces=names)
    except Exception as err:  # noqa: BLE001 - a backend's probe may raise anything: the report says so
        return {"asked": names, "found": [], "reason": f"detect_available_configs failed: {err}"}
    finally:
        logging.disable(before)
    rows = [{k: (v if isinstance(v, int | float | str | bool) or v is None else str(v)) for k, v in dict(c).items()}
            for c in found]
    return {"asked": names, "found": rows, "reason": None if rows else "no adapter found"}


def listen(bus: Any, codec: Any, seconds: float, now: Callable[[], float] = time.monotonic) -> dict[str, Any]:
    """Receive for ``seconds`` (nothing is sent): every frame counted, our DBC's decoded, the
    newest good RigInfo kept. Rates are from the frames' own timestamps (the kernel's or the
    adapter's), so a slow reader does not change them."""
    from cabs_rig.errors import CodecError

    end = now() + seconds
    seen: dict[str, dict[str, Any]] = {}
    foreign: dict[str, int] = {}
    error_frames = frames = 0
    info: dict[str, Any] | None = None
    while (left := end - now()) > 0:
        msg = bus.recv(timeout=min(left, 0.1))
        if msg is None:
            continue
        frames += 1
        if msg.is_error_frame:
            error_frames += 1
            continue
        m = None if (msg.is_extended_id or msg.is_remote_frame) else codec.by_id.get(msg.arbitration_id)
        if m is None:
            key = f"{msg.arbitration_id:#x}"
            foreign[key] = foreign.get(key, 0) + 1
            continue
        row = seen.setdefault(m.name, {"count": 0, "first": None, "last": None, "bad_crc": 0, "bad_length": 0})
        stamp = msg.timestamp or now()
        row["count"] += 1
        row["first"] = stamp if row["first"] is None else row["first"]
        row["last"] = stamp
        try:
            d = m.decode(msg.data)
        except CodecError:
            row["bad_length"] += 1
            continue
        if not d.crc_ok:
            row["bad_crc"] += 1
        elif m.name == "RigInfo":
            info = {**d.values, "not_available": sorted(d.not_available)}
    return {"seconds": seconds, "frames": frames, "error_frames": error_frames, "foreign_ids": foreign,
            "messages": _rates(seen, codec), "rig_info": info}


def _rates(seen: dict[str, dict[str, Any]], codec: Any) -> dict[str, dict[str, Any]]:
    """Each message seen (and each the rig sends, seen or not): count, rate against the DBC's cycle."""
    out: dict[str, dict[str, Any]] = {}
    for name in sorted(set(seen) | set(codec.sent_by("Rig")), key=lambda n: codec.message(n).frame_id):
        m = codec.message(name)
        row = seen.get(name) or {"count": 0, "first": None, "last": None, "bad_crc": 0, "bad_length": 0}
        n, span = row["count"], (row["last"] - row["first"]) if row["count"] > 1 else 0.0
        rate = (n - 1) / span if n >= 2 and span > 0 else None
        want = 1e3 / m.cycle_time_ms if m.cycle_time_ms else None
        if n == 0:
            status = "not seen"
        elif rate is None or want is None:
            status = "seen"
        else:
            status = "ok" if abs(rate / want - 1.0) <= RATE_TOLERANCE else "off its cycle"
        out[name] = {"id": f"{m.frame_id:#x}", "sender": "rig" if name in codec.sent_by("Rig") else "host",
                     "count": n, "rate_hz": None if rate is None else round(rate, 2), "dbc_hz": want,
                     "status": status, "bad_crc": row["bad_crc"], "bad_length": row["bad_length"]}
    return out


#: A rig message counts as on its cycle when its rate is within this fraction of the DBC's.
RATE_TOLERANCE = 0.10


def _bus_state(bus: Any) -> str | None:
    try:
        st = bus.state
    except Exception:  # noqa: BLE001 - not every backend implements it
        return None
    return str(getattr(st, "name", st)).lower()


def _counters(bus: Any) -> dict[str, Any]:
    """The error counters a backend exposes: pcan's ``status_string()``, kvaser's ``get_stats()``."""
    out: dict[str, Any] = {}
    for attr in ("status_string", "get_stats"):
        f = getattr(bus, attr, None)
        if callable(f):
            try:
                out[attr] = str(f())
            except Exception as err:  # noqa: BLE001
                out[attr] = f"failed: {err}"
    return out


def bus_facts(target: Any, codec: Any, cfg: Config, listen_s: float, **bus_kwargs: Any) -> dict[str, Any]:
    """Open ``target`` (a :class:`~cabs_rig.can.bus.BusTarget`) read-only, report its state,
    channel info and counters, listen ``listen_s`` seconds and check RigInfo against ``cfg``."""
    from cabs_rig.can.bus import open_bus
    from cabs_rig.config import expected_rig_hash
    from cabs_rig.errors import BusOpenError

    out: dict[str, Any] = {"interface": target.interface, "channel": target.channel, "source": target.source,
                           "real": target.real, "bitrate": target.config.get("bitrate"), "opened": False}
    try:
        bus = open_bus(target, **bus_kwargs)
    except BusOpenError as err:
        out["reason"] = str(err)
        return out
    with contextlib.ExitStack() as stack:
        stack.callback(bus.shutdown)
        out.update({"opened": True, "state": _bus_state(bus), "channel_info": str(bus.channel_info),
                    "counters": _counters(bus)})
        out["heard"] = listen(bus, codec, listen_s)
    info = out["heard"]["rig_info"]
    expect = (_system_number(cfg), expected_rig_hash(cfg.data), int(codec.dbc_hash))
    out["expected"] = {"brake_system": cfg.get("system"), "config_hash": f"{expect[1]:#06x}",
                       "dbc_hash": f"{expect[2]:#06x}"}
    if info is not None:
        from cabs_rig.hil.host_model import rig_info_problems

        got = [int(info.get(k, -1)) for k in ("brake_system", "config_hash", "dbc_hash")]
        out["rig_info_problems"] = rig_info_problems(got[0], got[1], got[2], expect)
    return out


def _system_number(cfg: Config) -> int:
    from cabs_rig.can.codec import BrakeSystem

    return int(BrakeSystem[str(cfg.get("system")).upper()])


def rig_verdict(bus: dict[str, Any] | None, can: dict[str, Any] | None,
                baudrate: int = 1_000_000) -> tuple[str, str, list[str]] | None:
    """The bus's and rig's part of the verdict, or ``None`` when there is nothing to say."""
    if bus is None:
        return None
    iface, ch = bus["interface"], bus["channel"]
    if not bus["opened"]:
        return "no", bus.get("reason") or "the bus did not open", bring_up_advice(iface, ch, "open", baudrate)
    c = can or {}
    if c.get("bitrate") and c["bitrate"] != baudrate:
        return ("no", f"{ch} runs at {c['bitrate']} bit/s, the DBC at {baudrate}",
                bring_up_advice(iface, ch, "bitrate", baudrate))
    if c.get("state") == "BUS-OFF":
        return "no", f"{ch} is bus-off", bring_up_advice(iface, ch, "bus-off", baudrate)
    heard = bus["heard"]
    rig = {n: r for n, r in heard["messages"].items() if r["sender"] == "rig"}
    hosts = sum(r["count"] for n, r in heard["messages"].items() if r["sender"] == "host")
    if hosts:
        return ("no", f"another host is on the bus: {hosts} frames of ours from a host (HostCommand, RoadCommand)",
                ["stop the other cabs-rig run (or whatever sends ids 0x100 and 0x130) before arming: two hosts "
                 "would command the rig in turn"])
    if bus.get("rig_info_problems"):
        return ("no", "RigInfo mismatch: " + "; ".join(bus["rig_info_problems"]),
                bring_up_advice(iface, ch, "mismatch", baudrate))
    if not any(r["count"] for r in rig.values()):
        if not bus["real"]:
            return None  # an in-process bus with nothing on it: the embedded prototype lives inside run
        return ("no", f"nothing from the rig on {iface} {ch} in {heard['seconds']:g} s ({heard['frames']} frames "
                f"of any kind, {heard['error_frames']} error frames)", bring_up_advice(iface, ch, "silent", baudrate))
    if heard["rig_info"] is None:
        return ("no", f"no good RigInfo in {heard['seconds']:g} s (the rig sends it every second)",
                bring_up_advice(iface, ch, "silent", baudrate))
    off = [f"{n} {r['rate_hz']:g} Hz (DBC {r['dbc_hz']:g} Hz)" for n, r in rig.items()
           if r["status"] == "off its cycle"]
    if c.get("state") in ("ERROR-PASSIVE", "ERROR-WARNING") or heard["error_frames"]:
        return ("marginal", f"the bus has errors: state {c.get('state') or bus.get('state')}, "
                f"{heard['error_frames']} error frames", bring_up_advice(iface, ch, "passive", baudrate))
    if off:
        return "marginal", "rig frames off their cycle time: " + ", ".join(off), [
            "check the rig controller's load and the bus load; candump -td shows the gaps"]
    return None


def preflight_gate(cfg: Config, *, require_rt: bool = False, accept_timing: bool = False,
                   out: IO[str] | None = None) -> str | None:
    """The short preflight before a real interface is armed (``run``, ``campaign``): ``no``
    refuses (``UsageError``, exit 2, with the reason and the remedy), ``marginal`` warns
    (refused too with ``require_rt``). ``accept_timing`` arms anyway: the returned text is
    the deviation to record (``None`` when nothing was overridden)."""
    from cabs_rig.errors import UsageError

    out = out if out is not None else sys.stderr
    pre = short_preflight(cfg)
    if pre.verdict == "yes" or (pre.verdict == "marginal" and not require_rt):
        if pre.verdict == "marginal":
            print(f"warning: preflight: marginal: {pre.reason}", file=out)
        return None
    if accept_timing:
        text = f"armed with --accept-timing although the preflight said {pre.verdict}: {pre.reason}"
        print(f"warning: {text}", file=out)
        return text
    remedy = "; ".join(pre.remedy[:2]) if pre.remedy else "see cabs-rig doctor"
    why = "--require-rt and the preflight says marginal" if pre.verdict == "marginal" else "the preflight says no"
    raise UsageError(f"refusing to arm: {why}: {pre.reason}; what to do: {remedy} (cabs-rig doctor measures it; "
                     f"--accept-timing arms anyway and is recorded)")


def report(cfg: Config, *, seconds: float = 3.0, target: Any = None, probe_only: bool = False, listen_s: float = 1.5,
           detect: bool = False, clock: Clock | None = None,
           run_ip: Callable[[list[str]], str] | None = None) -> dict[str, Any]:
    """Everything ``cabs-rig doctor --json`` prints. ``target`` (a resolved
    :class:`~cabs_rig.can.bus.BusTarget`, its backend's options in its config) is the bus a
    run would open: its interface is probed (``ip`` for socketcan, through ``run_ip``) and,
    unless ``probe_only``, it is opened read-only and listened to for ``listen_s`` seconds;
    without a target, python-can's virtual bus. ``seconds``: the bare loop's run (on
    ``clock``); ``detect`` lists the adapters python-can finds."""
    from cabs_rig.can.codec import load_codec
    from cabs_rig.model import _jit

    codec = load_codec()
    rate = float(cfg.get("loop.rate_hz"))
    limit_ms = 1e3 * stall_limit_s(cfg, codec)
    interface = None if target is None else target.interface
    can = can_probe(interface, None if target is None else target.channel, run_ip)
    bus = bus_facts(target, codec, cfg, listen_s) if target is not None and not probe_only else None
    t0 = time.monotonic()
    loop = bare_loop(rate, seconds, spin_us=float(cfg.get("loop.spin_us")), clock=clock)
    timing = timing_facts(loop, rate, limit_ms)
    timing["wall_s"] = round(time.monotonic() - t0, 3)
    rt = realtime_facts()
    cpu = cpu_facts()
    v, reason, remedy = verdict(timing, rate, can, rt, cpu)
    v, reason, remedy = _merge((v, reason, remedy), rig_verdict(bus, can, int(codec.baudrate or 1_000_000)),
                               can_said=can.get("exists") is False or can.get("up") is False)
    r = {
        "verdict": v, "reason": reason, "remedy": remedy, "rate_hz": rate, "timing": timing, "realtime": rt,
        "cpu": cpu, "numba_cache": {"path": str(_jit.CACHE_DIR), "writable": _jit.CACHE_WRITABLE,
                                    "reason": _jit.CACHE_PROBLEM or None},
        "can": can, "bus": bus,
        "hashes": {"dbc": f"{codec.dbc_hash:#06x}", "config": cfg.hash(), "rig_config": f"{cfg.rig_hash():#06x}",
                   "expected_rig_config": f"{expected_rig_hash_of(cfg):#06x}"},
        "needs": {interface: NEEDS[interface]} if interface in NEEDS else {},
    }
    if detect:
        r["adapters"] = detect_adapters()
    return r


_RANK = {"yes": 0, "marginal": 1, "no": 2}


def _merge(timing: tuple[str, str, list[str]], rig: tuple[str, str, list[str]] | None,
           can_said: bool) -> tuple[str, str, list[str]]:
    """One verdict from the machine's and the rig's: the worse wins; both reasons when equal.
    ``can_said``: the socketcan view already said the interface is missing or down."""
    if rig is None or can_said:
        return timing
    (v, reason, remedy), (rv, rreason, rremedy) = timing, rig
    if _RANK[rv] > _RANK[v]:
        return rv, rreason, [*rremedy, *(remedy if v != "yes" else [])]
    if _RANK[rv] == _RANK[v]:
        return v, f"{rreason}; and {reason}", [*rremedy, *remedy]
    return v, f"{reason} (and {rreason})", [*remedy, *rremedy]


def expected_rig_hash_of(cfg: Config) -> int:
    """The rig config hash ``run`` expects in RigInfo (``loop.expect_config_hash`` or the config's own)."""
    from cabs_rig.config import expected_rig_hash

    return expected_rig_hash(cfg.data)


@dataclass
class Short:
    """The short preflight ``run`` does before arming a real interface."""

    verdict: str
    reason: str
    remedy: list[str]


def short_preflight(cfg: Config, seconds: float = 1.0) -> Short:
    """A one-second bare loop and its verdict (no CAN probe: the run opens the bus next)."""
    rate = float(cfg.get("loop.rate_hz"))
    loop = bare_loop(rate, seconds, spin_us=float(cfg.get("loop.spin_us")))
    timing = timing_facts(loop, rate, 1e3 * stall_limit_s(cfg))
    v, reason, remedy = verdict(timing, rate, None, realtime_facts(), cpu_facts())
    return Short(v, reason, remedy)
