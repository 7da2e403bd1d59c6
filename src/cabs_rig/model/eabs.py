"""A rule-based electronic ABS on the original brake: a modulator with its own controller.

The baseline the paper argues against (sec. 4.2): an inlet/outlet valve pair between the
master cylinder and the caliper, run by a controller on its own cycle from wheel speed
and a reference (vehicle) speed, with the classic phases (Bosch, *Automotive Handbook*;
Burckhardt, *Fahrwerktechnik: Radschlupf-Regelsysteme*):

- APPLY: caliper pressure follows the master cylinder;
- HOLD: both valves shut, pressure kept (on wheel deceleration past ``decel_hold``);
- DUMP: outlet open, pressure falls (slip past ``slip_dump``);
- REAPPLY: inlet pulsed, pressure rises at a limited rate once the wheel has recovered.

Every threshold is in the config. The controller is assumed to know the vehicle speed
(the rig sends it), a best case for e-ABS; below ``min_speed`` it stops regulating, as
production ABS does.
"""

from __future__ import annotations

import math

from ._jit import njit

APPLY = 0
HOLD = 1
DUMP = 2
REAPPLY = 3


@njit
def controller_phase(phase: int, slip: float, wheel_decel_m_s2: float, vehicle_speed_m_s: float,
                     slip_dump: float, slip_reapply: float, decel_hold_m_s2: float,
                     accel_hold_m_s2: float, min_speed_m_s: float) -> int:
    """Next valve phase from skid ratio and the wheel's peripheral deceleration (m/s^2,
    positive when slowing)."""
    if vehicle_speed_m_s < min_speed_m_s:
        return APPLY
    if phase == DUMP:
        if slip < slip_reapply or -wheel_decel_m_s2 > accel_hold_m_s2:
            return HOLD
        return DUMP
    if slip > slip_dump:
        return DUMP
    if phase == HOLD:
        if slip < slip_reapply and -wheel_decel_m_s2 < accel_hold_m_s2 and wheel_decel_m_s2 < decel_hold_m_s2:
            return REAPPLY
        return HOLD
    if wheel_decel_m_s2 > decel_hold_m_s2:
        return HOLD
    return phase


@njit
def modulated_pressure_pa(phase: int, caliper_pa: float, inlet_pa: float, dt: float,
                          dump_tau_s: float, reapply_rate_pa_s: float) -> tuple[float, int]:
    """Caliper pressure after ``dt`` in a valve phase; a REAPPLY that reaches the inlet
    pressure returns to APPLY. Never above the inlet (master-cylinder) pressure."""
    if phase == DUMP:
        p = caliper_pa * math.exp(-dt / dump_tau_s)
    elif phase == HOLD:
        p = caliper_pa
    elif phase == REAPPLY:
        p = caliper_pa + reapply_rate_pa_s * dt
        if p >= inlet_pa:
            return inlet_pa, APPLY
    else:
        p = inlet_pa
    if p > inlet_pa:
        p = inlet_pa
    return p, phase
