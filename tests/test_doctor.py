"""``cabs-rig doctor``: its keys, its verdicts from injected timing samples, the socketcan probe
on canned ``ip -json -details -statistics link show`` output."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time

import pytest

import can
from cabs_rig.cli import main
from cabs_rig.hil.doctor import can_probe, parse_ip_link, report, verdict
from cabs_rig.hil.scheduler import FakeClock

KEYS = {"verdict", "reason", "remedy", "rate_hz", "timing", "realtime", "cpu", "numba_cache", "can", "hashes"}
TIMING_KEYS = {"p50_us", "p99_us", "p999_us", "max_us", "missed", "stalls", "seconds"}


class BadClock(FakeClock):
    """A fake clock whose waits come back late: ``late_ns`` every cycle, and ``stall_ns``
    once at wait number ``at``."""

    def __init__(self, late_ns: int = 0, at: int = -1, stall_ns: int = 0) -> None:
        super().__init__()
        self.late_ns, self.at, self.stall_ns, self.n = late_ns, at, stall_ns, 0

    def wait_until(self, deadline_ns: int, spin_ns: int) -> int:
        self.n += 1
        t = super().wait_until(deadline_ns, spin_ns) + self.late_ns + (self.stall_ns if self.n == self.at else 0)
        self.t = t
        return t


def test_doctor_json_has_its_keys(capsys):
    assert main(["doctor", "--json", "--seconds", "0.2"]) in (0, 1)
    r = json.loads(capsys.readouterr().out)
    assert set(r) >= KEYS and set(r["timing"]) >= TIMING_KEYS
    assert r["verdict"] in ("yes", "marginal", "no") and isinstance(r["remedy"], list)
    assert set(r["realtime"]) == {"sched_fifo", "mlockall", "preempt_rt"}
    assert all("granted" in v and "reason" in v for v in r["realtime"].values())
    assert {"governors", "isolated"} <= set(r["cpu"]) and {"path", "writable"} <= set(r["numba_cache"])
    assert r["can"]["interface"] == "virtual" and {"dbc", "config", "rig_config"} <= set(r["hashes"])


def test_a_clean_sample_says_yes(base):
    r = report(base, seconds=0.5, clock=FakeClock())
    assert r["verdict"] == "yes" and r["timing"]["missed"] == 0 and r["timing"]["p99_us"] == 0
    assert r["remedy"] == []


def test_a_stall_past_the_limit_says_no(base):
    r = report(base, seconds=0.5, clock=BadClock(at=100, stall_ns=15_000_000))
    assert r["verdict"] == "no" and "stalled for 16.0 ms, past the run's stall limit (10 ms)" in r["reason"]
    assert r["timing"]["stalls"] == 1 and r["timing"]["longest_gap_ms"] == pytest.approx(16.0, abs=0.01)
    assert any("--realtime" in x or "CAP_SYS_NICE" in x for x in r["remedy"])
    assert any("loop.rate_hz" in x for x in r["remedy"])


def test_missed_cycles_under_the_limit_are_marginal(base):
    # 7 ms between two cycles: under the 10 ms limit
    r = report(base, seconds=0.5, clock=BadClock(at=100, stall_ns=6_000_000))
    assert r["verdict"] == "marginal" and r["timing"]["missed"] == 6 and r["timing"]["stalls"] == 0


def test_a_late_p99_says_no(base):
    r = report(base, seconds=0.3, clock=BadClock(late_ns=300_000))  # every cycle 300 us late: over 250 us
    assert r["verdict"] == "no" and "over a quarter of the 1000 us period" in r["reason"]


def test_doctor_exit_codes(capsys, monkeypatch):
    import cabs_rig.hil.doctor as d

    real = d.report

    def fake(cfg, **kw):
        return real(cfg, **{**kw, "clock": BadClock(at=10, stall_ns=20_000_000)})

    monkeypatch.setattr(d, "report", fake)
    assert main(["doctor", "--seconds", "0.1"]) == 1
    assert capsys.readouterr().out.startswith("verdict      no: the bare loop stalled")
    assert main(["doctor", "--seconds", "0"]) == 2


VCAN = json.dumps([{
    "ifindex": 4, "ifname": "vcan0", "flags": ["NOARP", "UP", "LOWER_UP"], "mtu": 72, "qdisc": "noqueue",
    "operstate": "UNKNOWN", "linkmode": "DEFAULT", "group": "default", "txqlen": 1000, "link_type": "none",
    "promiscuity": 0, "allmulti": 0, "min_mtu": 0, "max_mtu": 0, "linkinfo": {"info_kind": "vcan"},
    "num_tx_queues": 1, "num_rx_queues": 1,
    "stats64": {"rx": {"bytes": 6400, "packets": 800, "errors": 0, "dropped": 0, "over_errors": 0, "multicast": 0},
                "tx": {"bytes": 6400, "packets": 800, "errors": 0, "dropped": 0, "carrier_errors": 0,
                       "collisions": 0}}}])

CAN0 = json.dumps([{
    "ifindex": 3, "ifname": "can0", "flags": ["NOARP", "UP", "LOWER_UP", "ECHO"], "mtu": 16, "qdisc": "pfifo_fast",
    "operstate": "UP", "linkmode": "DEFAULT", "group": "default", "txqlen": 10, "link_type": "can",
    "linkinfo": {"info_kind": "can", "info_data": {
        "ctrlmode": [], "state": "ERROR-ACTIVE", "berr_counter": {"tx": 0, "rx": 3}, "restart_ms": 100,
        "bittiming": {"bitrate": 1000000, "sample_point": "0.750", "tq": 125, "prop_seg": 2, "phase_seg1": 3,
                      "phase_seg2": 2, "sjw": 1, "brp": 1}, "clock": 8000000},
        "info_xstats": {"restarts": 0, "bus_error": 2, "arbitration_lost": 0, "error_warning": 0,
                        "error_passive": 0, "bus_off": 0}},
    "stats64": {"rx": {"bytes": 80000, "packets": 10000, "errors": 2, "dropped": 0},
                "tx": {"bytes": 60000, "packets": 10000, "errors": 0, "dropped": 0}}}])


def test_the_socketcan_probe_on_a_vcan():
    c = parse_ip_link(VCAN, "vcan0")
    assert c["exists"] and c["up"] and c["kind"] == "vcan"
    assert c["bitrate"] is None and c["state"] is None and c["berr_counter"] is None and c["bus_errors"] is None
    assert c["rx_errors"] == 0


def test_the_socketcan_probe_on_a_real_can():
    c = parse_ip_link(CAN0, "can0")
    assert c["exists"] and c["up"] and c["bitrate"] == 1_000_000 and c["state"] == "ERROR-ACTIVE"
    assert c["berr_counter"] == {"tx": 0, "rx": 3}
    assert c["bus_errors"] == 2 and c["bus_off"] == 0 and c["rx_errors"] == 2


def test_the_socketcan_probe_finds_a_missing_or_down_interface():
    assert parse_ip_link("[]", "can9")["exists"] is False
    down = json.loads(CAN0)
    down[0]["flags"] = ["NOARP", "ECHO"]
    c = can_probe("socketcan", "can0", run_ip=lambda argv: json.dumps(down))
    assert c["up"] is False
    timing = {"stalls": 0, "p99_us": 1.0, "missed": 0, "stall_limit_ms": 10.0, "longest_gap_ms": 1.0}
    assert verdict(timing, 1000.0, c)[:2] == ("no", "CAN interface can0 is down")
    assert verdict(timing, 1000.0, parse_ip_link("[]", "can9"))[0] == "no"
    calls = []
    can_probe("socketcan", "vcan0", run_ip=lambda argv: calls.append(argv) or VCAN)
    assert calls == [["-json", "-details", "-statistics", "link", "show", "vcan0"]]


def test_run_on_a_real_interface_refuses_a_no_and_warns_a_marginal(capsys, monkeypatch, tmp_path):
    import cabs_rig.hil.doctor as d

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(d, "short_preflight", lambda cfg, seconds=1.0: d.Short("no", "injected: 16 ms stall",
                                                                            ["use a PREEMPT_RT kernel"]))
    argv = ["run", "-i", "socketcan", "-c", "vcan-none", "--arm", "--unit-serial", "SN1", "--operator", "tester",
            "--set", "loop.connect_timeout_s=0.2"]
    assert main(argv) == 2  # refused before the bus opens
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "refusing to arm: the preflight says no: injected: 16 ms stall" in err
    assert "what to do: use a PREEMPT_RT kernel" in err and "--accept-timing" in err
    assert main([*argv, "--accept-timing"]) == 8  # accepted: the bus (which does not exist here) is opened
    assert "warning: armed with --accept-timing although the preflight said no" in capsys.readouterr().err
    monkeypatch.setattr(d, "short_preflight", lambda cfg, seconds=1.0: d.Short("marginal", "injected: 6 missed", []))
    assert main([*argv, "--require-rt"]) == 2
    assert "--require-rt and the preflight says marginal: injected: 6 missed" in capsys.readouterr().err
    assert main(argv) == 8
    assert "warning: preflight: marginal: injected: 6 missed" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


@pytest.mark.real_preflight
def test_the_real_short_preflight_says_yes_on_a_clean_clock(base, monkeypatch):
    import cabs_rig.hil.doctor as d

    monkeypatch.setattr(d, "RealClock", FakeClock)
    assert d.short_preflight(base, seconds=0.2).verdict == "yes"
    assert d.preflight_gate(base) is None


def test_accept_timing_is_recorded_in_the_recording(tmp_path, monkeypatch, capsys):
    """A "real" bus (python-can's config names it, so --arm and the preflight apply) that is
    the virtual one, with no rig on it: refused on the injected "no"; with --accept-timing it
    arms, opens the bus and the recording, and ends when nothing answers (exit 3), the
    recording kept with what was accepted."""
    import cabs_rig.hil.doctor as d
    from cabs_rig.recording.reader import open_recording

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(d, "short_preflight", lambda cfg, seconds=1.0: d.Short("no", "injected: 16 ms stall", []))
    conf = tmp_path / "can.ini"
    conf.write_text("[default]\ninterface = virtual\nchannel = accept-timing\n")
    argv = ["run", "--can-config", str(conf), "--arm", "--unit-serial", "SN1", "--operator", "tester",
            "--prototype", "none", "--set", "loop.connect_timeout_s=0.1",
            "-o", "r.mcap"]
    assert main(argv) == 2 and not (tmp_path / "r.mcap").exists()
    capsys.readouterr()
    assert main([*argv, "--accept-timing"]) == 3
    meta = open_recording(tmp_path / "r.mcap").metadata
    assert meta["accepted_timing"] == "armed with --accept-timing although the preflight said no: injected: 16 ms stall"


# --- the bus, the rig and the adapters ------------------------------------------------------


def _rig_node(channel: str, info: dict, started: threading.Event) -> threading.Thread:
    """A test rig node on python-can's virtual ``channel``: once a second bus is on the channel
    (doctor's), it sends a second of the rig's traffic stamped as the DBC's cycle times say
    (RigMeasurement every 1 ms, RigStatus 10 ms, RigTemps 50 ms, RigInfo 1 s: at 0 and 1 s)."""
    from can.interfaces import virtual

    from cabs_rig.can.bus import encode_message
    from cabs_rig.can.codec import load_codec

    codec = load_codec()

    def frame(name: str, k: int, t: float) -> can.Message:
        m = codec.message(name)
        values = info if name == "RigInfo" else {}
        na = [x for x in m._names if x not in values and x not in ("crc", "counter")]
        msg = encode_message(codec, name, values, k % 15, not_available=na)
        msg.timestamp = t
        return msg

    def send() -> None:
        bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
        try:
            while len(virtual.channels.get(channel, [])) < 2:
                time.sleep(0.002)
            t0 = 1000.0
            frames = [(t0 + k * 1e-3, frame("RigMeasurement", k, t0 + k * 1e-3)) for k in range(1001)]
            frames += [(t0 + k * 1e-2, frame("RigStatus", k, t0 + k * 1e-2)) for k in range(101)]
            frames += [(t0 + k * 5e-2, frame("RigTemps", k, t0 + k * 5e-2)) for k in range(21)]
            frames += [(t0 + k, frame("RigInfo", k, t0 + k)) for k in range(2)]
            for _, msg in sorted(frames, key=lambda x: x[0]):
                bus.send(msg)
        finally:
            bus.shutdown()
            started.set()

    th = threading.Thread(target=send)
    th.start()
    return th


def _info(base, **over) -> dict:
    from cabs_rig.can.codec import load_codec

    return {"brake_system": 0, "config_hash": base.rig_hash(), "dbc_hash": load_codec().dbc_hash,
            "sw_version_major": 0, "sw_version_minor": 2, "sw_version_patch": 0, **over}


@pytest.mark.parametrize("channel", ["doctor-rig"])
def test_doctor_reads_a_rig_on_the_virtual_bus(base, channel):
    from cabs_rig.can.bus import resolve_bus
    from cabs_rig.can.codec import BrakeSystem
    from cabs_rig.commands.doctor import _doctor_text

    info = _info(base, brake_system=int(BrakeSystem[base.get("system").upper()]))
    done = threading.Event()
    th = _rig_node(channel, info, done)
    try:
        r = report(base, seconds=0.1, clock=FakeClock(), target=resolve_bus(interface="virtual", channel=channel),
                   listen_s=0.4)
    finally:
        th.join()
    b = r["bus"]
    assert b["opened"] and b["state"] == "active" and channel in b["channel_info"]
    m = b["heard"]["messages"]
    assert m["RigMeasurement"]["count"] == 1001 and m["RigMeasurement"]["rate_hz"] == pytest.approx(1000, rel=1e-6)
    assert m["RigStatus"]["rate_hz"] == pytest.approx(100, rel=1e-6) and m["RigTemps"]["rate_hz"] == pytest.approx(20)
    assert m["RigInfo"]["count"] == 2 and m["RigInfo"]["rate_hz"] == pytest.approx(1.0)
    assert all(x["status"] == "ok" for x in m.values()) and m["RigInfo"]["dbc_hz"] == 1.0
    got = b["heard"]["rig_info"]
    assert got["config_hash"] == base.rig_hash() and got["sw_version_minor"] == 2
    assert b["rig_info_problems"] == [] and r["verdict"] == "yes"
    text = _doctor_text(r)
    assert (f"RigInfo    brake system {base.get('system')}, rig config hash {base.rig_hash():#06x}, DBC hash "
            f"{r['hashes']['dbc']}, firmware 0.2.0") in text
    assert "RigMeasurement  0x110    1001 frames      1000 Hz  (DBC 1000 Hz, from the rig)  ok" in text
    assert ": match" in text


def test_doctor_says_what_a_rig_info_mismatch_is(base):
    from cabs_rig.can.bus import resolve_bus

    done = threading.Event()
    th = _rig_node("doctor-mismatch", _info(base, config_hash=0x1234, brake_system=1), done)
    try:
        r = report(base, seconds=0.1, clock=FakeClock(), listen_s=0.4,
                   target=resolve_bus(interface="virtual", channel="doctor-mismatch"))
    finally:
        th.join()
    assert r["verdict"] == "no" and r["reason"].startswith("RigInfo mismatch: brake system original fitted, config "
                                                           "expects cabs; rig config hash 0x1234, expected")
    assert any("loop.expect_config_hash" in x for x in r["remedy"])


def test_an_unknown_interface_is_a_usage_error_with_a_suggestion(capsys):
    assert main(["doctor", "-i", "peak", "--seconds", "0.05"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown interface (did you mean pcan?)" in err and "socketcan" in err
    assert main(["doctor", "-i", "sockectan"]) == 2
    assert "did you mean socketcan?" in capsys.readouterr().err


def test_without_an_interface_doctor_lists_the_adapters_python_can_detects(capsys, monkeypatch):
    import can as pycan

    asked = []
    real = pycan.detect_available_configs

    def spy(interfaces=None, **kw):
        asked.append(list(interfaces))
        return real(interfaces=interfaces, **kw)

    monkeypatch.setattr(pycan, "detect_available_configs", spy)
    assert main(["doctor", "--json", "--seconds", "0.05"]) in (0, 1)
    r = json.loads(capsys.readouterr().out)
    a = r["adapters"]
    assert asked and {"socketcan", "pcan", "kvaser", "vector", "slcan", "gs_usb"} <= set(asked[0])
    assert not {"udp_multicast", "socketcand", "virtual"} & set(asked[0])  # no network probes, no fake buses
    assert isinstance(a["found"], list) and (a["found"] or a["reason"] == "no adapter found")
    assert r["bus"] is None  # no bus named: nothing opened


def test_real_interfaces_get_real_bring_up_advice(base):
    from cabs_rig.can.bus import resolve_bus

    r = report(base, seconds=0.05, clock=FakeClock(), listen_s=0.0, run_ip=lambda argv: "[]",
               target=resolve_bus(interface="socketcan", channel="can7"))
    assert r["verdict"] == "no" and r["reason"] == "CAN interface can7 does not exist"
    text = " ".join(r["remedy"])
    assert "sudo ip link set can7 up type can bitrate 1000000 restart-ms 100" in text and "vcan" not in text
    v = report(base, seconds=0.05, clock=FakeClock(), listen_s=0.0, run_ip=lambda argv: "[]",
               target=resolve_bus(interface="socketcan", channel="vcan7"))
    assert "tools/vcan-setup" in " ".join(v["remedy"])
    p = report(base, seconds=0.05, clock=FakeClock(), listen_s=0.0,
               target=resolve_bus(interface="pcan", channel="PCAN_USBBUS1"))
    assert p["verdict"] == "no" and "cannot open CAN interface 'pcan'" in p["reason"]
    assert any("PCAN-Basic" in x and "cabs-rig[rig]" in x for x in p["remedy"])
    assert any("-i socketcan" in x for x in p["remedy"]) and "pcan" in p["needs"]


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root: root may lock any amount, another user its limit")
@pytest.mark.parametrize("user", ["root", "nobody"])
def test_the_mlockall_probe_answers_as_mlockall_itself(user):
    # the probe locks on fault (nothing read in: 3.4 s -> 0.1 s in a large process); the
    # kernel's answer must be the one run --realtime's MCL_CURRENT gets: granted to root
    # (CAP_IPC_LOCK), refused to an unprivileged user past its 64 KiB limit
    drop = "os.setgid(65534); os.setuid(65534)" if user == "nobody" else ""
    code = f"""
import ctypes, json, os, resource
from cabs_rig.hil.doctor import _try_mlockall
libc = ctypes.CDLL(None, use_errno=True)
resource.setrlimit(resource.RLIMIT_MEMLOCK, (65536, 65536))
{drop}
probe = _try_mlockall()
r = libc.mlockall(1); e = ctypes.get_errno(); libc.munlockall()
print(json.dumps([probe, [r == 0, os.strerror(e) if r else ""]]))
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    probe, plain = json.loads(r.stdout)
    if user == "root" and not plain[0]:
        pytest.skip(f"root here has no CAP_IPC_LOCK ({plain[1]})")
    assert probe == plain and probe[0] is (user == "root"), (probe, plain)
