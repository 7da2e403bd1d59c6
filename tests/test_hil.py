"""The HIL loop on a fake clock in lockstep: agreement with sim, the sequence, every
supervisor transition driven by the prototype's fault injection, RigInfo checks."""

from __future__ import annotations

import argparse
import itertools

import pytest

import can
from cabs_rig import config
from cabs_rig.can.codec import HostMode, RigState
from cabs_rig.contract import Phase, Reason
from cabs_rig.hil.faults import parse_fault
from cabs_rig.hil.runner import run_hil
from cabs_rig.hil.scheduler import FakeClock
from cabs_rig.sim import simulate

_n = itertools.count()


def bus_args() -> argparse.Namespace:
    return argparse.Namespace(interface="virtual", channel=f"test-hil-{next(_n)}", bitrate=None, can_config=None)


def hil(cfg, faults=(), prototype_cfg=None, on_host=None, firmware=None):
    fl = [f for spec in faults for f in parse_fault(spec)]
    return run_hil(cfg, bus_args=bus_args(), faults=fl, prototype_cfg=prototype_cfg, clock=FakeClock(),
                   install_signals=False, on_host=on_host, prototype_firmware=firmware)


@pytest.mark.parametrize("system", ["cabs", "original", "eabs"])
@pytest.mark.parametrize("surface", ["dry", "wet"])
def test_run_agrees_with_sim(base, system, surface):
    cfg = config.apply_sets(base, [f"system={system}", f"road.surface={surface}"])
    r = hil(cfg)
    s = simulate(cfg, history=False).summary
    assert r.exit_code == 0, r.summary["exit_text"]
    run = r.summary
    assert abs(run["stop_distance_m"] - s["stop_distance_m"]) / s["stop_distance_m"] < 0.02
    assert run["wheel_locked"] == s["wheel_locked"]
    assert abs(run["peak_skid_ratio"] - s["peak_skid_ratio"]) < 0.03
    for k in ("stop_time_s", "mean_decel_m_s2", "lock_time_s", "max_brake_torque_nm", "max_cbd_temp_c",
              "cbd_disengage_speed_kmh", "energy_balance_error", "normal_load_n", "system", "road"):
        assert k in run
    assert run["energy_balance_error"] is None and "energy_balance_error" in run["unavailable"]


def test_sequence_spin_up_steady_brake_release(fast):
    phases, wheel_at_run = [], []

    def watch(host):
        model = host.model
        inner = model.step

        def step(inp):
            out = inner(inp)
            if not phases or phases[-1] != out.phase:
                phases.append(out.phase)
                if out.phase == "running":
                    wheel_at_run.append(model.meas["wheel_speed_rad_s"])
            return out

        model.step = step

    r = hil(fast, on_host=watch)
    assert r.exit_code == 0
    assert phases == ["idle", "armed", "running", "stopping", "done"]
    v0 = 30 / 3.6
    assert wheel_at_run[0] * 0.2435 == pytest.approx(v0, rel=0.01)  # spun up and steady before braking
    assert r.prototype.state == RigState.IDLE  # done commands idle


def _safe_seen_by_rig(r):
    return r.prototype.host_mode == HostMode.SAFE or r.prototype.state in (RigState.SAFE, RigState.FAULT)


@pytest.mark.parametrize("fault, reason, words", [
    ("silence@0.3", Reason.RX_TIMEOUT, "no valid RigMeasurement"),
    ("delay@0.3+0.2:30", Reason.RX_TIMEOUT, "no valid RigMeasurement"),
    ("bad_crc@0.3", Reason.E2E, "E2E errors in a row"),
    ("counter_freeze@0.3", Reason.E2E, "E2E errors in a row"),
    ("out_of_range@0.3:tyre_force_n", Reason.MEASUREMENT, "tyre_force_n"),
    ("not_available@0.3:wheel_speed_rad_s", Reason.MEASUREMENT, "wheel_speed_rad_s"),
])
def test_fault_drives_supervisor_to_safe(fast, fault, reason, words, rig_node):
    r = hil(fast, faults=[fault], firmware=rig_node)
    assert r.exit_code == int(reason), r.summary["exit_text"]
    assert words in r.summary["exit_text"]
    assert r.host.model.phase == Phase.SAFE
    assert r.prototype.host_mode == HostMode.SAFE  # the rig got the safe command


def test_rig_limit_is_a_rig_fault(fast, rig_node):
    # The host checks the plan against its limits before arming; the rig's own limit is the
    # net behind it: a rig that limits lower than the host knows (accepted by its hash) faults.
    rig = config.apply_sets(fast, ["rig.limits.max_wheel_speed_rad_s=20"])
    host = config.apply_sets(fast, [f"loop.expect_config_hash={rig.rig_hash()}"])
    r = hil(host, prototype_cfg=rig, firmware=rig_node)
    assert r.exit_code == int(Reason.RIG_FAULT) and "overspeed" in r.summary["exit_text"]
    assert r.prototype.state == RigState.FAULT


def test_plan_past_a_rig_limit_is_refused_before_arming(fast):
    from cabs_rig.errors import ConfigError

    with pytest.raises(ConfigError, match=r"rig.limits.max_wheel_speed_rad_s") as e:
        hil(config.apply_sets(fast, ["rig.limits.max_wheel_speed_rad_s=20"]))
    assert e.value.key == "test.initial_speed_kmh"


def test_counter_skip_is_counted_not_fatal(fast, rig_node):
    r = hil(fast, faults=["counter_skip@0.3"], firmware=rig_node)
    assert r.exit_code == 0
    assert r.host.rx.e2e["RigMeasurement"].jumps == 1


def test_drop_loses_frames_counted(fast, rig_node):
    r = hil(fast, faults=["drop@0.3+0.5:0.2"], firmware=rig_node)
    assert r.host.rx.e2e["RigMeasurement"].lost > 20
    # the fault's RNG is seeded (rig.noise_seed): two frames dropped in a row never make three E2E
    # errors, and a counter step of up to 3 is accepted, so the stop completes
    assert r.exit_code == 0, r.summary["exit_text"]


def test_flood_does_not_disturb_the_host(fast):
    r = hil(fast, faults=["flood@0.2+0.5"])
    assert r.exit_code == 0
    assert r.prototype.sent > 8 * 400


def test_stuck_signal_holds_its_value(fast):
    seen = []

    def watch(host):
        inner = host.gather

        def gather(k, now):
            inp = inner(k, now)
            if host.model.phase == Phase.RUNNING and inp.meas_new:
                seen.append(inp.wheel_speed_rad_s)
            return inp

        host.gather = gather

    r = hil(fast, faults=["stuck@0.2+0.3:wheel_speed_rad_s"], on_host=watch)
    window = seen[210:490]
    assert len(set(window)) == 1 and len(set(seen[:150])) > 50
    assert r.exit_code == 0


def test_missed_cycles_go_safe(fast):
    def stall(host):
        inner = host.model.step
        clock = {}

        def step(inp):
            out = inner(inp)
            if host.model.phase == Phase.RUNNING and "done" not in clock:
                clock["done"] = True
                host.timing.missed_streak = 0
                stall.clock.advance(10_000_000)  # a 10 ms stall inside a cycle
            return out

        host.model.step = step

    fc = FakeClock()
    stall.clock = fc
    r = run_hil(fast, bus_args=bus_args(), clock=fc, install_signals=False, on_host=stall, pace="realtime")
    assert r.exit_code == int(Reason.MISSED_CYCLES)
    assert "stall: 11.0 ms without a HostCommand (limit 10 ms" in r.summary["exit_text"]


def test_bus_error_goes_safe_and_counts_failed_sends(fast):
    def breaker(host):
        bus = host.tx.bus
        real_send = bus.send

        def send(msg, timeout=None):
            if host.model.phase in (Phase.RUNNING, Phase.SAFE) and host.model.cycles > 1500:
                raise can.CanOperationError("link down")
            return real_send(msg, timeout)

        bus.send = send

    r = hil(fast, on_host=breaker)
    assert r.exit_code == int(Reason.BUS_ERROR)
    assert r.host.tx.failed >= 100  # the safe command keeps trying for 100 ms, every failure counted


def test_exception_in_step_is_internal_error_and_safe(fast):
    def boom(host):
        inner = host.model._readout

        def bad(*a):
            if host.model.distance_m > 5.0:
                raise ZeroDivisionError("injected")
            return inner(*a)

        host.model._readout = bad

    r = hil(fast, on_host=boom)
    assert r.exit_code == int(Reason.INTERNAL) and "injected" in r.summary["exit_text"]
    assert r.prototype.host_mode == HostMode.SAFE


@pytest.mark.parametrize("sig", [Reason.SIGINT, Reason.SIGTERM])
def test_signal_goes_safe_with_its_code(fast, sig):
    def later(host):
        inner = host.gather

        def gather(k, now):
            if k == 2500:
                host.signal = int(sig)
            return inner(k, now)

        host.gather = gather

    r = hil(fast, on_host=later)
    assert r.exit_code == int(sig)
    assert r.prototype.host_mode == HostMode.SAFE


def test_riginfo_mismatch_refuses_to_arm(fast, rig_node):
    other = config.apply_sets(fast, ["brakes.p1_ratio=3.5"])
    r = hil(fast, prototype_cfg=other, firmware=rig_node)
    assert r.exit_code == 2
    assert "arming refused" in r.summary["exit_text"] and "config hash" in r.summary["exit_text"]
    assert r.prototype.state != RigState.ARMED and r.prototype.x[0] == 0.0  # the wheel never moved


def test_riginfo_system_mismatch(fast, rig_node):
    r = hil(fast, prototype_cfg=config.apply_sets(fast, ["system=original"]), firmware=rig_node)
    assert r.exit_code == 2 and "brake system original fitted" in r.summary["exit_text"]


def test_expected_hash_can_be_given(fast):
    other = config.apply_sets(fast, ["brakes.p1_ratio=3.0"])
    r = hil(config.apply_sets(fast, [f"loop.expect_config_hash={other.rig_hash()}"]), prototype_cfg=other)
    assert r.exit_code == 0


def test_a_few_missed_cycles_are_time_the_vehicle_still_travels(fast):
    """Cycles missed (below the limit) are stepped over, not lost: the stop distance holds."""
    ref = hil(fast).summary["stop_distance_m"]
    fc = FakeClock()

    def stall(host):
        inner = host.model.step
        running = [0]

        def step(inp):
            out = inner(inp)
            if host.model.phase == Phase.RUNNING:
                running[0] += 1
                if 500 <= running[0] < 520 and running[0] % 5 == 0:
                    fc.advance(3_000_000)  # 3 ms stalls: 2 or 3 cycles missed each time
            return out

        host.model.step = step

    r = run_hil(fast, bus_args=bus_args(), clock=fc, install_signals=False, on_host=stall, pace="realtime")
    assert r.exit_code == 0 and r.timing["missed_cycles"] >= 8
    assert abs(r.summary["stop_distance_m"] - ref) / ref < 0.005


def test_a_bus_timestamp_in_unix_time_is_kept_even_when_the_frame_waited():
    """A frame that waited in the socket (the writer starting on a slow machine) keeps its own
    receive time, so a stale measurement is never made to look fresh; a stamp on another clock
    (time since boot), or one ahead of ours, is replaced by ours."""
    from types import SimpleNamespace

    from cabs_rig.hil.host import Host

    epoch0 = 1_797_000_000 * 10**9
    h = SimpleNamespace(epoch_ns=lambda t: epoch0 + t, bus_timestamps=True)
    now = 50 * 10**9
    ours = epoch0 + now
    for waited_s in (0.0, 0.002, 12.0, 3600.0):
        ts = (ours - int(waited_s * 1e9)) / 1e9
        assert abs(Host._rx_epoch(h, ts, now) - int(ts * 1e9)) < 1000, waited_s
    for other in (1234.5, 0.0, (ours + 11 * 10**9) / 1e9, (ours - 2 * 86_400 * 10**9) / 1e9):
        assert Host._rx_epoch(h, other, now) == ours, other
    h.bus_timestamps = False
    assert Host._rx_epoch(h, (ours - 10**6) / 1e9, now) == ours


def test_the_host_reads_riginfo_simulated_as_the_data_source(clean, fast, monkeypatch):
    # the embedded prototype says it is a simulation; the host records what RigInfo said
    assert clean["data_source"] == "simulated rig" and clean["rig_info"]["simulated"] is True
    assert clean["rig_info"]["brake_system"] == "cabs" and clean["rig_info"]["dbc_hash"]
    from cabs_rig.hil.prototype import Prototype

    monkeypatch.setattr(Prototype, "simulated", False)  # a test node that says it is hardware
    r = hil(fast)
    assert r.exit_code == 0 and r.summary["data_source"] == "rig" and r.summary["rig_info"]["simulated"] is False


_PLAIN = (int, float, str, bool, type(None), bytes)


def _numpy_in(value, where):
    """The paths of the values in ``value`` that are not plain Python (a numpy scalar is a
    ``float`` subclass: only the exact types pass)."""
    if isinstance(value, dict):
        return [p for k, v in value.items() for p in _numpy_in(v, f"{where}.{k}")]
    if isinstance(value, (list, tuple)):
        return [p for i, v in enumerate(value) for p in _numpy_in(v, f"{where}[{i}]")]
    return [] if type(value) in _PLAIN else [f"{where}: {type(value).__name__}"]


@pytest.mark.parametrize("lever", ["profile", "decel-target"])
def test_the_recorder_is_handed_plain_python_values(clean_run, fast, lever):
    # what the loop hands the recorder is pickled for the writer: one numpy scalar in a batch
    # made every writer import numpy to read it (0.1-0.2 s of each recording's start)
    from nodes import Tap, lockstep

    if lever == "profile":
        tap = clean_run.recorder
    else:
        cfg = config.apply_sets(fast, ["test.initial_speed_kmh=20", "test.target_decel_m_s2=3"])
        res, _ = lockstep(cfg, recorder=Tap())
        assert res.exit_code == 0, res.summary["exit_text"]
        tap = res.recorder
    assert len(tap.records) > 1000
    bad = [p for ch, msg in tap.records for p in _numpy_in(msg, ch)]
    assert not bad, sorted(set(bad))[:10]
    assert all(type(f[4]) is bytes for f in tap.frames)


def test_the_loop_runs_with_the_collector_off_and_keeps_a_callers_freeze(fast):
    import gc

    cfg = config.apply_sets(fast, ["test.initial_speed_kmh=20"])
    seen = []

    def watch(host):
        seen.append((gc.isenabled(), gc.get_freeze_count() if len(seen) < 3 else 1))  # (it walks the list)

    # a caller's freeze (this session's: tests/conftest.py) is left as it was
    gc.collect()
    gc.freeze()
    assert gc.get_freeze_count() > 0
    assert hil(cfg).exit_code == 0
    assert gc.get_freeze_count() > 0 and gc.isenabled()  # (less the frozen objects freed meanwhile)
    # nothing frozen before: the loop freezes what exists, and thaws it after
    gc.unfreeze()
    try:
        r = run_hil(cfg, bus_args=bus_args(), clock=FakeClock(), install_signals=False, on_host_cycle=watch)
        assert r.exit_code == 0
        assert gc.get_freeze_count() == 0 and gc.isenabled()
        assert seen and all(not on and frozen > 0 for on, frozen in seen), seen[:3]
    finally:
        gc.collect()
        gc.freeze()
