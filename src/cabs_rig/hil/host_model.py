"""The host's pure step: the supervisor, the vehicle (flywheel), the profiles, the readout.

:meth:`HostModel.step` maps a :class:`HostInput` (everything one cycle consumed: the newest
``RigMeasurement``, the rig's status and info, E2E verdicts, the loop's timing, signals,
bus and internal errors) to a :class:`HostOutput` (phase, mode, lever force, vehicle speed,
road), advancing the model's state; it touches no bus, no clock and no file, so the live
loop (:class:`~cabs_rig.hil.host.Host`), replay and campaigns all call it alike, and a
replay of the recorded inputs repeats it exactly. It steps the vehicle with the
simulator's own functions. Its state is in small parts (:mod:`cabs_rig.hil.stop_state`),
each declared carried over to a campaign's next stop or fresh for every stop.

Supervisor phases and the ``HostCommand`` mode they send::

    idle [-> tare -> check] -> armed -> running -> stopping -> done
      (idle, [idle, check,] armed, run, run + lever 0, idle)
       \\-------\\------\\---------\\--------\\----------\\--> safe   (safe: lever 0, road motor coasts)

With ``loop.prearm_checks`` the host first tares the rig's sensors at rest (``tare``: lever
force, pressures and tyre force averaged, their offsets subtracted from then on; an offset
or a drift past its limit refuses) and checks them against each other (``check``: a small
lever force at standstill, HostCommand mode check; the caliper pressures must match the
line pressure the hydraulic model gives for the measured lever force). While armed, the
wheel must follow the commanded spin-up; once steady it spins at the initial speed (the
discs cooling) until the initial brake temperature window (``test.ibt_max_c``) and the
stop-to-stop interval (``test.interval_s``) allow braking. A pre-arm refusal is a rig fault
(exit 6). A stop may hold a target deceleration (``test.target_decel_m_s2``) with the lever
controller of :mod:`cabs_rig.model.lever_control`, and may end at a speed (a snub).

Anything wrong (rx timeout, an E2E error streak, a measurement out of range or not
available, a rig fault bit, a stall past the limit, a bus error, an exception, SIGINT or
SIGTERM) commands the safe state for at least ``loop.safe_hold_s``, records why, and ends
with that reason's exit code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

import numpy as np

from cabs_rig.can.codec import BrakeSystem, Codec, HostMode, RigState, fault_names, load_codec
from cabs_rig.config import Config
from cabs_rig.contract import Phase, Reason
from cabs_rig.hil.stop_state import (
    Carried,
    Commands,
    Link,
    Part,
    Prearm,
    Readout,
    RigIdentity,
    StopPlan,
    StopStats,
    StopTemps,
    Supervisor,
    Tare,
    Thermal,
    Vehicle,
    View,
)
from cabs_rig.model.brakes import line_pressure_pa
from cabs_rig.model.kernel import profile_value, road_segment
from cabs_rig.model.lever_control import lever_control_step
from cabs_rig.model.readout import R_LOCK_TIME, R_LOCKED, R_PEAK, R_SKID, R_WHEEL_FILT, readout_step
from cabs_rig.model.vehicle import vehicle_step
from cabs_rig.params import KMH
from cabs_rig.summary import StopFigures, stop_summary

__all__ = ["HOST_MESSAGES", "MODE_OF_PHASE", "HostInput", "HostModel", "HostOutput", "commands", "rig_info_problems"]

MODE_OF_PHASE = {Phase.IDLE: HostMode.IDLE, Phase.TARE: HostMode.IDLE, Phase.CHECK: HostMode.CHECK,
                 Phase.ARMED: HostMode.ARMED, Phase.RUNNING: HostMode.RUN, Phase.STOPPING: HostMode.RUN,
                 Phase.DONE: HostMode.IDLE, Phase.SAFE: HostMode.SAFE}
#: The sensors the tare reads at rest: the HostInput field, its config limit key.
TARED = {"lever_force_n": "tare_max_lever_force_n", "pressure1_bar": "tare_max_pressure_bar",
         "pressure2_bar": "tare_max_pressure_bar", "tyre_force_n": "tare_max_tyre_force_n"}
#: What the host sends.
HOST_MESSAGES = ("HostCommand", "RoadCommand")


@dataclass
class HostInput:
    """Everything one host step consumes (recorded on ``/host/input`` for replay)."""

    k: int
    t_ns: int
    dt_s: float
    meas_new: bool = False
    meas_age_ns: int = 0  # how long before this cycle the measurement was received (its bus timestamp)
    meas_counter: int = -1
    host_counter_applied: int = -1
    wheel_speed_rad_s: float | None = None
    tyre_force_n: float | None = None
    pressure1_bar: float | None = None
    pressure2_bar: float | None = None
    meas_bad: list[str] = field(default_factory=list)  # signals not available / out of range
    e2e_errors: int = 0  # RigMeasurement frames this cycle with a bad CRC, a repeated or jumped counter, or undecodable
    e2e_ok: int = 0
    malformed: int = 0  # of e2e_errors: RigMeasurement frames that could not be decoded (wrong length, remote, FD)
    rig_state: int = -1
    fault_bits: int = 0
    lever_force_n: float | None = None
    cbd_temp_c: float | None = None
    disc1_temp_c: float | None = None  # RigTemps, when one arrived this cycle
    disc2_temp_c: float | None = None
    info_system: int = -1
    info_config_hash: int = -1
    info_dbc_hash: int = -1
    info_sw: list[int] = field(default_factory=list)
    info_simulated: int = -1  # RigInfo simulated: 1 a simulation of the rig, 0 hardware, -1 not available
    missed_streak: int = 0
    tx_gap_ns: int = 0  # time since the last HostCommand was sent, at this cycle's start (0: none sent yet)
    signal: int = 0
    bus_error: str = ""
    internal_error: str = ""  # an exception in the previous cycle's transmit or record, or in this gather
    recording_lost: str = ""  # a real rig's recording lost (the writer, the disk): the stop goes safe (exit 10)


@dataclass
class HostOutput:
    """What one host step decided."""

    phase: str
    mode: int
    lever_force_cmd_n: float
    vehicle_speed_m_s: float
    road: tuple[float, ...]  # (peak_slip, peak_mu, locked_mu)
    send_road: bool
    reason: int | None
    event: str | None
    warnings: tuple[str, ...] = ()  # events that do not change the phase (the lever clamp acting)



def rig_info_problems(system: int, config_hash: int, dbc_hash: int, expected: tuple[int, int, int]) -> list[str]:
    """What a RigInfo (brake system, rig config hash, DBC hash) differs in from what the host
    expects (``expected``: the same three), in words; empty when it matches. The host
    refuses to arm on any (``RigInfo mismatch``); ``cabs-rig doctor`` prints the same."""
    expect_system, expect_config, expect_dbc = expected
    problems = []
    if system != expect_system:
        names = {int(b): b.name.lower() for b in BrakeSystem}
        problems.append(f"brake system {names.get(system, system)} fitted, config expects {names[expect_system]}")
    if config_hash != expect_config:
        problems.append(f"rig config hash {config_hash:#06x}, expected {expect_config:#06x}")
    if dbc_hash != expect_dbc:
        problems.append(f"DBC hash {dbc_hash:#06x}, expected {expect_dbc:#06x}")
    return problems

class HostModel:
    """The host's state and its step (see the module docstring).

    ``codec`` gives the DBC hash the rig must report and the rig's host timeout the stall
    limit derives from (default: the packaged DBC). The state is in small parts
    (:mod:`cabs_rig.hil.stop_state`): the frozen :attr:`plan`, the parts a campaign's next
    stop takes over (:data:`~cabs_rig.hil.stop_state.CARRIED_OVER`: :attr:`identity`,
    :attr:`tare`, :attr:`thermal`) and the ones each stop starts afresh; :attr:`PARTS`
    lists them all.
    """

    #: Every part of the state, by attribute, with its type (Carried or Fresh).
    PARTS: ClassVar[dict[str, type[Part]]] = {
        "identity": RigIdentity, "tare": Tare, "thermal": Thermal, "sup": Supervisor, "link": Link,
        "vehicle": Vehicle, "command": Commands, "estimate": Readout, "heat": StopTemps, "checks": Prearm,
        "stats": StopStats}
    # the parts, typed (set from PARTS by __init__ and continue_from)
    identity: RigIdentity
    tare: Tare
    thermal: Thermal
    sup: Supervisor
    link: Link
    vehicle: Vehicle
    command: Commands
    estimate: Readout
    heat: StopTemps
    checks: Prearm
    stats: StopStats

    def __init__(self, cfg: Config, codec: Codec | None = None) -> None:
        self.plan = StopPlan.of(cfg, codec or load_codec())
        for name, cls in self.PARTS.items():
            setattr(self, name, cls.new(self.plan))

    # the old names, read-only: what the loop, the runner, the campaign and the tests read
    cfg: View[Config] = View("plan", "cfg")
    dt: View[float] = View("plan", "dt_s")
    period_ns: View[int] = View("plan", "period_ns")
    stall_limit_ns: View[int] = View("plan", "stall_limit_ns")
    phase: View[Phase] = View("sup", "phase")
    reason: View[Reason | None] = View("sup", "reason")
    reason_text: View[str] = View("sup", "reason_text")
    finished: View[bool] = View("sup", "finished")
    run_t0_ns: View[int | None] = View("sup", "run_t0_ns")
    waiting: View[str | None] = View("sup", "waiting")
    speed_m_s: View[float] = View("vehicle", "speed_m_s")
    distance_m: View[float] = View("vehicle", "distance_m")
    meas: View[dict[str, float | None]] = View("link", "meas")
    readout: View[np.ndarray] = View("estimate", "values")
    temps: View[dict[str, float | None]] = View("thermal", "temps")
    cycles: View[int] = View("stats", "cycles")
    stalls: View[int] = View("stats", "stalls")
    stalls_while_braking: View[int] = View("stats", "stalls_while_braking")
    longest_gap_ns: View[int] = View("stats", "longest_gap_ns")

    @property
    def radius(self) -> float:
        return self.plan.rig.radius_m

    def continue_from(self, prev: HostModel) -> None:
        """Carry on from ``prev``, the stop before on the same bus (a campaign): its carried
        parts (:data:`~cabs_rig.hil.stop_state.CARRIED_OVER`: the rig's RigInfo check, the
        tare's offsets, the last temperatures and when the last stop began braking) are
        copied, every other part starts afresh. The new stop starts idle and arms as soon as
        a fresh measurement and status arrive (no new pre-arm checks: the rig stayed at rest)."""
        self.plan = replace(self.plan, prearm=False)
        for name, cls in self.PARTS.items():
            part = getattr(prev, name)
            setattr(self, name, part.carried() if isinstance(part, Carried) else cls.new(self.plan))

    # ---- the deterministic step -------------------------------------------------------
    def _enter(self, phase: Phase, t_ns: int) -> None:
        sup = self.sup
        sup.phase = phase
        sup.phase_t_ns = t_ns

    def _enter_safe(self, t_ns: int, reason: Reason, text: str) -> None:
        sup = self.sup
        if sup.phase == Phase.SAFE:
            return
        sup.reason = reason
        sup.reason_text = text
        sup.safe_from = sup.phase
        sup.safe_at_run_s = None if sup.run_t0_ns is None else (t_ns - sup.run_t0_ns) / 1e9
        self._enter(Phase.SAFE, t_ns)

    def _in_phase_s(self, t_ns: int) -> float:
        t = self.sup.phase_t_ns
        return 0.0 if t is None else (t_ns - t) / 1e9

    def step(self, inp: HostInput) -> HostOutput:
        """Advance supervisor and vehicle by one cycle from ``inp``; deterministic."""
        t = inp.t_ns
        sup = self.sup
        if sup.t0_ns is None:
            sup.t0_ns = t
            sup.phase_t_ns = t
        before = sup.phase
        self._take(inp)
        sup.notes = []
        self._supervise(inp)
        phase = sup.phase
        event = None if phase == before else f"{before.value} -> {phase.value}"
        if event and phase == Phase.SAFE:
            event += f": {sup.reason_text}"
        if phase == Phase.RUNNING and sup.run_t0_ns is not None:
            event = self._brake(inp, event)
        return self._output(inp, True, event)

    def _take(self, inp: HostInput) -> None:
        """Take in what this cycle brought: the measurement (tared), the temperatures, the
        E2E verdicts, the status, the RigInfo."""
        t = inp.t_ns
        link = self.link
        off = self.tare.offsets
        if inp.meas_new:
            # the rx timeout runs from when the frame arrived (its kernel or bus timestamp)
            link.last_meas_ns = t - inp.meas_age_ns
            link.have_meas = True
            meas: dict[str, float | None] = {
                "wheel_speed_rad_s": inp.wheel_speed_rad_s, "tyre_force_n": inp.tyre_force_n,
                "pressure1_bar": inp.pressure1_bar, "pressure2_bar": inp.pressure2_bar}
            link.meas = meas
            if off:
                for k in ("tyre_force_n", "pressure1_bar", "pressure2_bar"):
                    v = meas[k]
                    if v is not None:
                        meas[k] = v - off.get(k, 0.0)
        if inp.lever_force_n is not None:
            link.meas["lever_force_n"] = inp.lever_force_n - off.get("lever_force_n", 0.0)
        if inp.disc1_temp_c is not None or inp.disc2_temp_c is not None:
            temps, max_disc = self.thermal.temps, self.heat.max_disc_c
            for i, k in enumerate(("disc1_temp_c", "disc2_temp_c")):
                v = getattr(inp, k)
                if v is not None:
                    temps[k] = v
                    max_disc[i] = max(max_disc[i], v)
        if inp.e2e_errors and not inp.e2e_ok:
            link.e2e_streak += inp.e2e_errors
        elif inp.e2e_ok:
            link.e2e_streak = 0
        if inp.rig_state >= 0:
            link.last_status_ns = t
            link.have_status = True
        if inp.cbd_temp_c is not None:
            self.heat.max_cbd_c = max(self.heat.max_cbd_c, inp.cbd_temp_c)
        if inp.info_system >= 0:
            self._check_info(inp)

    def _brake(self, inp: HostInput, event: str | None) -> str | None:
        """A braking cycle: the vehicle on the measured tyre force, the readout, and whether
        the stop has ended (at rest, at its end speed, or out of time)."""
        t, sup, plan, veh = inp.t_ns, self.sup, self.plan, self.vehicle
        assert sup.run_t0_ns is not None
        f = self.link.meas["tyre_force_n"] or 0.0
        veh.speed_m_s, veh.distance_m, frac = vehicle_step(veh.speed_m_s, veh.distance_m, f, plan.rig.mass_kg,
                                                           inp.dt_s, plan.stop_speed_m_s)
        t_run = (t - sup.run_t0_ns) / 1e9
        self._readout(inp, t_run, f)
        end_speed = plan.rig.end_speed_m_s
        if veh.speed_m_s <= 0.0:
            sup.stop_time_s = t_run - inp.dt_s + inp.dt_s * frac
            self._enter(Phase.STOPPING, t)
            event = "running -> stopping: vehicle at rest"
        elif end_speed > 0.0 and veh.speed_m_s <= end_speed:
            sup.stop_time_s = t_run
            self._enter(Phase.STOPPING, t)
            event = f"running -> stopping: vehicle at the end speed {end_speed / KMH:g} km/h (a snub)"
        elif t_run >= plan.max_time_s:
            self._enter(Phase.STOPPING, t)
            event = "running -> stopping: sim.max_time_s reached"
            sup.max_time_reached = True
        return event

    def _readout(self, inp: HostInput, t_run: float, f: float) -> None:
        if not inp.meas_new:
            return
        plan, est = self.plan, self.estimate
        rig = plan.rig
        r = est.values
        speed = self.vehicle.speed_m_s
        readout_step(r, t_run, inp.dt_s, speed, inp.wheel_speed_rad_s, rig.radius_m, plan.slip_min_m_s,
                     plan.filter_tau_s)
        wf = r[R_WHEEL_FILT]
        if not math.isnan(est.last_wf) and speed > 5.0 * KMH:
            # brake torque from the wheel's balance (eq. 13): T_b = F R - N f_r R - I dw/dt
            torque = f * rig.radius_m - rig.rolling_nm - rig.inertia_kg_m2 * (wf - est.last_wf) / inp.dt_s
            est.max_torque_nm = max(est.max_torque_nm, torque)
        est.last_wf = wf

    def _check_info(self, inp: HostInput) -> None:
        ident = self.identity
        if ident.info_ok:
            return
        ident.rig_info = rig_identity(inp)
        problems = rig_info_problems(inp.info_system, inp.info_config_hash, inp.info_dbc_hash, self.plan.expected)
        if problems:
            self._enter_safe(inp.t_ns, Reason.USAGE, "arming refused: RigInfo mismatch: " + "; ".join(problems))
        else:
            ident.info_ok = True

    def _stall(self, inp: HostInput, ph: Phase) -> tuple[Reason, str] | None:
        """A gap between two HostCommand frames of two periods or more is a stall: recorded
        (an event, the summary's counts); past :attr:`StopPlan.stall_limit_ns` while the rig
        is armed or braking it ends the test (exit 7)."""
        gap = inp.tx_gap_ns
        period = self.plan.period_ns
        if gap < 2 * period - period // 10:
            return None
        stats = self.stats
        stats.stalls += 1
        stats.longest_gap_ns = max(stats.longest_gap_ns, gap)
        braking = ph in (Phase.RUNNING, Phase.STOPPING)
        if braking:
            stats.stalls_while_braking += 1
        limit = self.plan.stall_limit_ns
        text = (f"stall: {gap / 1e6:.1f} ms without a HostCommand (limit {limit / 1e6:g} ms, half the rig's "
                f"{2 * limit / 1e6:g} ms host timeout)")
        if gap >= limit and ph in (Phase.CHECK, Phase.ARMED, Phase.RUNNING, Phase.STOPPING):
            return Reason.MISSED_CYCLES, text
        self.sup.notes.append(text + (": the rig held the last lever and speed command while braking" if braking
                                      else ": the rig held the last command"))
        return None

    def _causes(self, inp: HostInput, ph: Phase) -> list[tuple[Reason, str]]:
        """Every cause to go safe found this cycle, in order (the first wins)."""
        t, lp, link = inp.t_ns, self.plan.loop, self.link
        causes: list[tuple[Reason, str]] = []
        if inp.signal:
            causes.append((Reason(inp.signal), "SIGINT" if inp.signal == Reason.SIGINT else "SIGTERM"))
        if inp.internal_error:
            causes.append((Reason.INTERNAL, f"internal error: {inp.internal_error}"))
        if inp.bus_error:
            causes.append((Reason.BUS_ERROR, f"bus error: {inp.bus_error}"))
        if inp.recording_lost:
            causes.append((Reason.RECORDING_LOST, f"recording lost: {inp.recording_lost}"))
        stall = self._stall(inp, ph)
        if stall is not None:
            causes.append(stall)
        most = self.plan.max_missed_streak
        if most is not None and inp.missed_streak > most:
            causes.append((Reason.MISSED_CYCLES, f"{inp.missed_streak} cycles missed in a row "
                                                 f"(loop.max_missed_streak {most})"))
        if ph == Phase.IDLE:
            ready = self.identity.info_ok and link.have_meas and link.have_status
            if (causes or not ready) and self._in_phase_s(t) > lp["connect_timeout_s"]:
                what = ("RigInfo" if not self.identity.info_ok else "RigMeasurement" if not link.have_meas
                        else "RigStatus")
                causes.append((Reason.RX_TIMEOUT, f"no {what} within {lp['connect_timeout_s']:g} s"))
            return causes
        # armed, running, stopping: the rig must be alive and healthy
        if link.last_meas_ns is None or (t - link.last_meas_ns) / 1e9 > lp["rx_timeout_s"]:
            age = "never" if link.last_meas_ns is None else f"{(t - link.last_meas_ns) / 1e6:.1f} ms ago"
            causes.append((Reason.RX_TIMEOUT, f"no valid RigMeasurement (last {age})"))
        if link.last_status_ns is None or (t - link.last_status_ns) / 1e9 > lp["status_timeout_s"]:
            age = "never" if link.last_status_ns is None else f"{(t - link.last_status_ns) / 1e6:.1f} ms ago"
            causes.append((Reason.RX_TIMEOUT, f"no valid RigStatus (last {age})"))
        if link.e2e_streak >= lp["e2e_error_streak"]:
            causes.append((Reason.E2E, f"{link.e2e_streak} RigMeasurement E2E errors in a row"))
        if inp.meas_bad:
            causes.append((Reason.MEASUREMENT, "measurement not available or out of range: "
                           + ", ".join(inp.meas_bad)))
        if inp.rig_state == int(RigState.FAULT) or inp.fault_bits:
            causes.append((Reason.RIG_FAULT, "rig fault: " + (", ".join(fault_names(inp.fault_bits))
                                                               or "fault state")))
        return causes

    def _supervise(self, inp: HostInput) -> None:
        t, lp, sup = inp.t_ns, self.plan.loop, self.sup
        ph = sup.phase
        if ph in (Phase.SAFE, Phase.DONE):
            hold = lp["safe_hold_s"] if ph == Phase.SAFE else lp["release_s"] / 2
            if self._in_phase_s(t) >= hold:
                sup.finished = True
            return
        causes = self._causes(inp, ph)
        if causes:
            self._enter_safe(t, *causes[0])
            sup.notes.extend(f"also: {text}" for _, text in causes[1:])
            return
        if ph == Phase.IDLE:
            if self.identity.info_ok and self.link.have_meas and self.link.have_status:
                self._enter(Phase.TARE if self.plan.prearm else Phase.ARMED, t)
        elif ph == Phase.TARE:
            self._tare_step(inp)
        elif ph == Phase.CHECK:
            self._check_step(inp)
        elif ph == Phase.ARMED:
            self._armed_step(inp)
        elif ph == Phase.STOPPING and self._in_phase_s(t) >= lp["release_s"]:
            self._enter(Phase.DONE, t)

    def _armed_step(self, inp: HostInput) -> None:
        """Armed: the wheel must follow the commanded spin-up; steady at the initial speed
        for ``loop.steady_time_s``, it brakes as soon as :meth:`_may_brake` allows."""
        t, lp, sup = inp.t_ns, self.plan.loop, self.sup
        v0 = self.plan.rig.v0_m_s
        w = self.link.meas["wheel_speed_rad_s"]
        assert w is not None
        radius = self.plan.rig.radius_m
        # the road motor is speed-controlled: the wheel never runs ahead of the command
        ahead = w * radius - v0
        if ahead > max(3 * lp["steady_tolerance"] * v0, 0.5):
            self._enter_safe(t, Reason.RIG_FAULT, f"wheel speed implausible: the wheel reads {ahead:.2f} m/s "
                             f"above the commanded {v0:.2f} m/s (the speed sensor or the road motor)")
            return
        steady = abs(w * radius - v0) <= lp["steady_tolerance"] * v0
        if steady:
            if sup.steady_since_ns is None:
                sup.steady_since_ns = t
            if (t - sup.steady_since_ns) / 1e9 >= lp["steady_time_s"] and self._may_brake(t):
                self._enter(Phase.RUNNING, t)
                sup.run_t0_ns = t
                self.thermal.last_brake_ns = t
                self.heat.ibt_c = dict(self.thermal.temps)
        else:
            sup.steady_since_ns = None
            if self._in_phase_s(t) > lp["spinup_timeout_s"]:
                self._enter_safe(t, Reason.RIG_FAULT, f"wheel not steady at {v0 / KMH:g} km/h after "
                                 f"{lp['spinup_timeout_s']:g} s of spin-up")

    def _may_brake(self, t: int) -> bool:
        """Steady at the initial speed: may it brake now? It waits (the discs cooling at that
        speed) for the IBT window and the stop-to-stop interval; past ``test.ibt_timeout_s``,
        or with a disc under ``test.ibt_min_c``, the stop is not braked (done, with why)."""
        sup, plan = self.sup, self.plan
        lo, hi, timeout = plan.ibt
        if sup.cool_since_ns is None:
            sup.cool_since_ns = t
        sup.waited_s = (t - sup.cool_since_ns) / 1e9
        disc = self.thermal.temps
        temps = [v for v in disc.values() if v is not None]
        shown = ", ".join(f"disc {i + 1} at {v:.1f} C" if v is not None else f"disc {i + 1} not read"
                          for i, v in enumerate(disc.values()))
        waiting = []
        if hi is not None and (not temps or max(temps) > hi):
            waiting.append(f"the IBT window asks at most {hi:g} C ({shown})")
        last = self.thermal.last_brake_ns
        if plan.interval_s is not None and last is not None and (t - last) / 1e9 < plan.interval_s:
            waiting.append(f"the interval of {plan.interval_s:g} s from the previous stop has not passed")
        self._note_wait("; ".join(waiting) if waiting else None, hi is not None and (not temps or max(temps) > hi))
        if not waiting:
            if lo is not None and (not temps or min(temps) < lo):
                sup.not_braked = (f"not braked: the IBT window asks at least {lo:g} C ({shown}); the rig cannot "
                                  f"heat a disc without braking")
                self._enter(Phase.DONE, t)
                return False
            return True
        if sup.waited_s >= timeout:
            sup.not_braked = f"not braked within test.ibt_timeout_s ({timeout:g} s): " + "; ".join(waiting)
            self._enter(Phase.DONE, t)
        return False

    def _note_wait(self, text: str | None, cooling: bool) -> None:
        """A wait before braking is a phase of its own in the events: when it begins (what it
        waits for) and when it ends (how long it took), without changing the supervisor's phase."""
        sup = self.sup
        if text is not None and sup.waiting is None:
            sup.notes.append(("cooling: " if cooling else "interval: ") + f"waiting before braking: {text}")
        elif text is None and sup.waiting is not None:
            shown = ", ".join(f"disc {i + 1} at {v:.1f} C" for i, v in enumerate(self.thermal.temps.values())
                              if v is not None)
            sup.notes.append(f"waited {sup.waited_s:.1f} s before braking" + (f" ({shown})" if shown else ""))
        sup.waiting = None if text is None else ("cooling: " if cooling else "interval: ") + text

    def _tare_step(self, inp: HostInput) -> None:
        """Collect the sensors at rest; after ``loop.tare_s`` take their offsets, or refuse
        (an offset past its limit, a drift of half of it within the tare, a turning wheel)."""
        lp = self.plan.loop
        samples = self.checks.tare
        for k in TARED:
            v = getattr(inp, k)
            if v is not None and (k == "lever_force_n" or inp.meas_new):
                samples.setdefault(k, []).append(v)
        if inp.meas_new and inp.wheel_speed_rad_s is not None:
            samples.setdefault("wheel_speed_rad_s", []).append(inp.wheel_speed_rad_s)
        if self._in_phase_s(inp.t_ns) < lp["tare_s"]:
            return
        problems = []
        offsets = {}
        for k, limit_key in [*TARED.items(), ("wheel_speed_rad_s", "tare_max_wheel_speed_rad_s")]:
            xs = samples.get(k, [])
            if len(xs) < 2:
                problems.append(f"{k}: no readings at rest")
                continue
            mean = sum(xs) / len(xs)
            half = len(xs) // 2
            drift = sum(xs[half:]) / (len(xs) - half) - sum(xs[:half]) / half
            lim = lp[limit_key]
            if abs(mean) > lim:
                problems.append(f"{k} reads {mean:+.2f} at rest (limit {lim:g})")
            elif abs(drift) > lim / 2:
                problems.append(f"{k} drifts {drift:+.2f} within the {lp['tare_s']:g} s tare (limit {lim / 2:g})")
            if k != "wheel_speed_rad_s":
                offsets[k] = mean
        if problems:
            self._enter_safe(inp.t_ns, Reason.RIG_FAULT, "pre-arm check refused: tare: " + "; ".join(problems))
            return
        self.tare.offsets = offsets
        self.checks.result = {"tare_offsets": dict(offsets)}
        self.sup.notes.append("tare: offsets " + ", ".join(f"{k} {v:+.3f}" for k, v in offsets.items()))
        self._enter(Phase.CHECK, inp.t_ns)

    def _check_step(self, inp: HostInput) -> None:
        """The lever at standstill: over the last quarter of ``loop.check_s`` the measured
        lever force must match the command, each caliper the line pressure the hydraulic
        model (:func:`~cabs_rig.model.brakes.line_pressure_pa`) gives for it, and the wheel
        must stay at rest."""
        lp, plan = self.plan.loop, self.plan
        samples, meas = self.checks.check, self.link.meas
        t_in = self._in_phase_s(inp.t_ns)
        if t_in >= 0.75 * lp["check_s"]:
            if inp.lever_force_n is not None:
                samples.setdefault("lever_force_n", []).append(meas["lever_force_n"] or 0.0)
            if inp.meas_new:
                for k in ("pressure1_bar", "pressure2_bar", "wheel_speed_rad_s"):
                    v = meas.get(k)
                    if v is not None:
                        samples.setdefault(k, []).append(v)
        if t_in < lp["check_s"]:
            return
        mean = {k: sum(v) / len(v) for k, v in samples.items() if v}
        problems = []
        if any(k not in mean for k in ("lever_force_n", "pressure1_bar", "wheel_speed_rad_s")):
            problems.append("no readings during the check")
        else:
            fc = lp["check_lever_force_n"]
            fm = mean["lever_force_n"]
            if abs(fm - fc) > lp["check_tolerance_lever_n"] + 0.05 * fc:
                problems.append(f"the lever force reads {fm:.1f} N for a command of {fc:g} N")
            expected = line_pressure_pa(fm, *plan.hydraulics) / 1e5
            sensors = ("pressure1_bar", "pressure2_bar") if plan.cfg.get("system") == "cabs" else ("pressure1_bar",)
            for k in sensors:
                got = mean.get(k)
                if got is None or abs(got - expected) > lp["check_tolerance_bar"] + 0.1 * expected:
                    problems.append(f"{k} reads {'nothing' if got is None else f'{got:.2f} bar'} where the "
                                    f"hydraulic model gives {expected:.2f} bar for the measured {fm:.1f} N lever")
            if abs(mean["wheel_speed_rad_s"]) > lp["tare_max_wheel_speed_rad_s"]:
                problems.append(f"the wheel turns ({mean['wheel_speed_rad_s']:.2f} rad/s) with the lever applied at "
                                f"rest")
            assert self.checks.result is not None
            self.checks.result["check"] = {"lever_force_cmd_n": fc, **{k: v for k, v in mean.items()},
                                           "line_pressure_model_bar": expected}
        if problems:
            self._enter_safe(inp.t_ns, Reason.RIG_FAULT, "pre-arm check refused: check: " + "; ".join(problems))
            return
        self.sup.notes.append("check: " + ", ".join(f"{k} {v:.2f}" for k, v in mean.items())
                              + f" (the model's line pressure {expected:.2f} bar)")
        self._enter(Phase.ARMED, inp.t_ns)

    def _lever(self, inp: HostInput, t_run: float) -> tuple[float, tuple[str, ...]]:
        """A braking cycle's lever command (the profile, or the controller on the measured tyre
        force), through the clamp and the rate limit; the warning when a limit starts acting."""
        lp, plan, cmd = self.plan.loop, self.plan, self.command
        if plan.target_decel_m_s2 is not None:
            # the lever controller on the tyre force the rig measured (the same code as the simulator)
            asked = lever_control_step(cmd.control, plan.rig.mass_kg * plan.target_decel_m_s2,
                                       self.link.meas["tyre_force_n"] or 0.0, plan.dt_s, lp["decel_kp"],
                                       lp["decel_ki_per_s"], lp["max_lever_force_n"], lp["max_lever_rate_n_s"])
        else:
            asked = profile_value(t_run, *plan.lever)
        # a Python float, not the numpy scalar the plain model functions give (the same
        # double): it goes into every /host/state record, and one numpy scalar in a pickled
        # batch made the writer import numpy to read it (0.1-0.2 s of each recording's start)
        asked = float(asked)
        target = min(max(asked, 0.0), lp["max_lever_force_n"])
        step = lp["max_lever_rate_n_s"] * plan.dt_s
        prev = cmd.lever_cmd_n
        lever = min(target, prev + step) if target > prev else max(target, prev - step)
        # the clamp and the rate limit are a safety net (the plan is checked against the
        # limits before arming): whenever one acts, it is an event, once per episode
        clipping = ""
        if asked > lp["max_lever_force_n"] + 1e-9:
            clipping = "force"
        elif abs(lever - target) > 1e-9:
            clipping = "rate"
        warnings: tuple[str, ...] = ()
        if clipping and clipping != cmd.clipping:
            warnings = (f"lever command clipped to {lp['max_lever_force_n']:g} N by loop.max_lever_force_n "
                        f"(the profile asks {asked:.1f} N at {t_run:.3f} s)" if clipping == "force" else
                        f"lever command rate-limited by loop.max_lever_rate_n_s ({lp['max_lever_rate_n_s']:g} N/s) "
                        f"at {t_run:.3f} s (the profile asks {asked:.1f} N, sent {lever:.1f} N)",)
            cmd.lever_events.append(warnings[0])
        cmd.clipping = clipping
        cmd.lever_peak_n = lever if cmd.lever_peak_n is None else max(cmd.lever_peak_n, lever)
        return lever, warnings

    def _output(self, inp: HostInput, ok: bool, event: str | None) -> HostOutput:
        plan, sup, cmd = self.plan, self.sup, self.command
        lp, ph = plan.loop, sup.phase
        lever = 0.0
        road = plan.roads[0]
        warnings: tuple[str, ...] = ()
        if ph == Phase.CHECK:
            lever = min(lp["check_lever_force_n"], lp["max_lever_force_n"])
        if ph == Phase.RUNNING and sup.run_t0_ns is not None:
            t_run = (inp.t_ns - sup.run_t0_ns) / 1e9
            lever, warnings = self._lever(inp, t_run)
            prof = plan.profiles
            cmd.road_seg = road_segment(cmd.road_seg, t_run, self.vehicle.speed_m_s, prof.road_t_s, prof.road_v_m_s,
                                        len(prof.road_t_s))
            road = plan.roads[cmd.road_seg]
        else:
            cmd.clipping = ""
        warnings = (*sup.notes, *warnings)
        cmd.lever_cmd_n = lever
        speed = (self.vehicle.speed_m_s if ph in (Phase.RUNNING, Phase.STOPPING, Phase.DONE)
                 else 0.0 if ph in (Phase.TARE, Phase.CHECK) else plan.rig.v0_m_s)
        send_road = (cmd.road_last != road or cmd.road_sent_ns is None
                     or (inp.t_ns - cmd.road_sent_ns) / 1e9 >= lp["road_period_s"] - 1e-9)
        if send_road:
            cmd.road_last = road
            cmd.road_sent_ns = inp.t_ns
        self.stats.cycles += 1
        return HostOutput(ph.value, int(MODE_OF_PHASE[ph]), lever, max(0.0, speed), road, send_road,
                          int(sup.reason) if sup.reason is not None else None, event, warnings)

    def safe_output(self, event: str) -> HostOutput:
        """The safe command, built without the step (for a step that raised): lever 0."""
        self.command.lever_cmd_n = 0.0
        road = self.command.road_last or self.plan.roads[0]
        return HostOutput(Phase.SAFE.value, int(HostMode.SAFE), 0.0, max(0.0, self.vehicle.speed_m_s), road,
                          False, int(Reason.INTERNAL), event)

    # ---- reporting --------------------------------------------------------------------
    def state_message(self, inp: HostInput, out: HostOutput) -> dict[str, Any]:
        """The ``/host/state`` message of the cycle whose step made ``out``."""
        meas, veh = self.link.meas, self.vehicle
        return {"k": inp.k, "phase": out.phase, "mode": out.mode, "lever_force_cmd_n": out.lever_force_cmd_n,
                "vehicle_speed_m_s": veh.speed_m_s, "distance_m": veh.distance_m,
                "skid_ratio": float(self.estimate.values[R_SKID]) if self.sup.phase == Phase.RUNNING else None,
                "wheel_speed_rad_s": meas["wheel_speed_rad_s"], "tyre_force_n": meas["tyre_force_n"],
                "road": list(out.road), "e2e_streak": self.link.e2e_streak, "waiting": self.sup.waiting}

    def summary(self) -> dict[str, Any]:
        """The outcome of the run as measured: the keys of ``sim --json`` (what the bus cannot
        tell is null and named under ``unavailable``, what is estimated under ``estimated``)
        and how it ended. A run that went safe before the vehicle stopped measured no stop:
        its outcome keys are null, ``stop_note`` says why, and ``partial`` holds what was
        measured until then (null if it never braked)."""
        cfg, sup, heat = self.plan.cfg, self.sup, self.heat
        stopped = sup.stop_time_s is not None
        r = self.estimate.values
        lock_time = float(r[R_LOCK_TIME])
        measured = {
            "peak_skid_ratio": float(r[R_PEAK]), "wheel_locked": bool(r[R_LOCKED]),
            "lock_time_s": None if math.isnan(lock_time) else lock_time,
            "max_brake_torque_nm": self.estimate.max_torque_nm,
            "max_cbd_temp_c": heat.max_cbd_c if math.isfinite(heat.max_cbd_c) else None,
            "lever_force_n": self.command.lever_peak_n,
        }
        aborted = sup.reason is not None and not stopped
        # nothing was measured of a stop that went safe before it stopped, or was never braked
        shown = dict.fromkeys(measured) if aborted or sup.not_braked else measured
        disc = tuple(v if math.isfinite(v) else None for v in heat.max_disc_c)
        out = stop_summary(cfg, StopFigures(
            stopped=stopped, stop_time_s=sup.stop_time_s, stop_distance_m=self.vehicle.distance_m,
            cbd_disengage_speed_kmh=None, energy_balance_error=None, stop_note=self._stop_note(aborted, stopped),
            max_disc_temps_c=(None, None) if aborted else (disc[0], disc[1]), **shown))
        out.update({
            "lever_force_requested_n": cfg.get("test.lever_force_n"),
            "lever_clipped": list(self.command.lever_events),
            "partial": ({**measured, "distance_m": self.vehicle.distance_m, "t_run_s": sup.safe_at_run_s}
                        if aborted and sup.safe_at_run_s is not None else None),
            "estimated": {"max_brake_torque_nm": "from the wheel's balance (eq. 13) on measured tyre force and "
                                                 "filtered wheel speed",
                          "peak_skid_ratio": "from measured wheel speed through readout.wheel_filter_tau_s",
                          "max_cbd_temp_c": "RigStatus cbd_temp_c, sampled every 10 ms"},
            "unavailable": {"cbd_disengage_speed_kmh": "the bus carries no CBD engagement state",
                            "energy_balance_error": "the bus carries no brake heat"},
            "exit_reason": (sup.reason.name.lower() if sup.reason is not None else "done"),
            "exit_code": int(sup.reason) if sup.reason is not None else 0,
            "exit_text": sup.reason_text,
            "ended_in_phase": (sup.safe_from.value if sup.safe_from is not None else None) if aborted else None,
            "ibt_c": heat.ibt_c, "final_temps_c": dict(self.thermal.temps), "waited_s": sup.waited_s,
            "not_braked": sup.not_braked or None, "prearm": self.checks.result,
            "rig_info": self.identity.rig_info, "data_source": data_source(self.identity.rig_info),
        })
        return out

    def _stop_note(self, aborted: bool, stopped: bool) -> str | None:
        """Why a stop measured nothing (went safe, out of time, not braked); None when it did."""
        sup = self.sup
        if aborted:
            phase = sup.safe_from.value if sup.safe_from is not None else "idle"
            when = (f"after {sup.safe_at_run_s:.3f} s of braking" if sup.safe_at_run_s is not None
                    else "before it braked")
            return f"not measured: the run went safe in phase {phase} {when} ({sup.reason_text})"
        if not stopped:
            return (f"did not stop within sim.max_time_s ({self.plan.max_time_s:g} s)" if sup.max_time_reached
                    else sup.not_braked or None)
        return None


def rig_identity(inp: HostInput) -> dict[str, Any]:
    """What a ``RigInfo`` frame says of the rig: the fitted system, its config and DBC
    hashes (16-bit, as carried), its software version and whether it is a simulation
    (``simulated``: True, False, or None when the rig does not say)."""
    names = {int(b): b.name.lower() for b in BrakeSystem}
    sw = inp.info_sw if len(inp.info_sw) == 3 and min(inp.info_sw) >= 0 else None
    return {"brake_system": names.get(inp.info_system),
            "config_hash": f"{inp.info_config_hash:04x}" if inp.info_config_hash >= 0 else None,
            "dbc_hash": f"{inp.info_dbc_hash:04x}" if inp.info_dbc_hash >= 0 else None,
            "sw_version": ".".join(str(v) for v in sw) if sw else None,
            "simulated": None if inp.info_simulated < 0 else bool(inp.info_simulated)}


def data_source(rig_info: dict[str, Any] | None) -> str:
    """The source of a bus run's data: ``simulated rig`` when the rig's RigInfo says it is
    a simulation, ``rig`` when it says hardware, ``unknown`` when it never said (no RigInfo
    checked, or the flag not available: never taken for hardware)."""
    sim = (rig_info or {}).get("simulated")
    return "unknown" if sim is None else "simulated rig" if sim else "rig"


def commands(out: HostOutput) -> list[tuple[str, dict[str, float]]]:
    """The frames a step's output makes, as ``(message, values)``: ``HostCommand`` every
    cycle, ``RoadCommand`` when due."""
    msgs = [("HostCommand", {"mode": out.mode, "lever_force_cmd_n": out.lever_force_cmd_n,
                             "vehicle_speed_m_s": min(out.vehicle_speed_m_s, 40.0)})]
    if out.send_road:
        msgs.append(("RoadCommand", dict(zip(("peak_slip", "peak_mu", "locked_mu"), out.road, strict=True))))
    return msgs
