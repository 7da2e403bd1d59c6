"""Skid and lock read the same way offline and on the rig: from wheel speed through one filter.

The simulator reads the model's wheel speed, the HIL host the measured one (noisy,
quantised, delayed): both pass it through the same first-order low-pass
(``readout.wheel_filter_tau_s``), then the skid ratio (eq. 17), its peak while the
vehicle is above 5 km/h, and the lock verdict (skid above 0.99 for at least 20 ms above
5 km/h) come from :func:`readout_step`, compiled once for both.
"""

from __future__ import annotations

import math

import numpy as np

from .model._jit import njit

#: Skid and lock are read while the vehicle is above this speed (5 km/h).
READ_SPEED_M_S = 5.0 / 3.6
#: A wheel counts as locked when skid stays above this ...
LOCK_SKID = 0.99
#: ... for at least this long (s).
LOCK_MIN_S = 0.020

R_WHEEL_FILT = 0
R_PEAK = 1
R_LOCK_RUN = 2
R_LOCK_START = 3
R_LOCKED = 4
R_LOCK_TIME = 5
R_STARTED = 6
R_SKID = 7
N_READOUT = 8


@njit
def new_readout_kernel() -> np.ndarray:
    """Fresh readout state (see :func:`readout_step`)."""
    r = np.zeros(N_READOUT)
    r[R_LOCK_START] = -1.0
    r[R_LOCK_TIME] = math.nan
    return r


def new_readout() -> np.ndarray:
    return new_readout_kernel()


@njit
def readout_step(r: np.ndarray, t_s: float, dt_s: float, vehicle_speed_m_s: float, wheel_speed_rad_s: float,
                 wheel_radius_m: float, min_speed_m_s: float, filter_tau_s: float) -> float:
    """Feed one sample (at time ``t_s``, covering ``dt_s``); returns the filtered skid ratio.

    ``r`` (from :func:`new_readout`) keeps the filter state, the peak skid and the lock
    verdict; the first sample initialises the filter.
    """
    if r[R_STARTED] == 0.0:
        r[R_WHEEL_FILT] = wheel_speed_rad_s
        r[R_STARTED] = 1.0
    elif filter_tau_s > 0.0:
        r[R_WHEEL_FILT] += (wheel_speed_rad_s - r[R_WHEEL_FILT]) * (1.0 - math.exp(-dt_s / filter_tau_s))
    else:
        r[R_WHEEL_FILT] = wheel_speed_rad_s
    v = vehicle_speed_m_s
    vf = v if v > min_speed_m_s else min_speed_m_s
    skid = (v - r[R_WHEEL_FILT] * wheel_radius_m) / vf
    r[R_SKID] = skid
    if v > READ_SPEED_M_S:
        if skid > r[R_PEAK]:
            r[R_PEAK] = skid
        if skid > LOCK_SKID:
            if r[R_LOCK_START] < 0.0:
                r[R_LOCK_START] = t_s - dt_s
            r[R_LOCK_RUN] += dt_s
            if r[R_LOCK_RUN] >= LOCK_MIN_S - 1e-9 and r[R_LOCKED] == 0.0:
                r[R_LOCKED] = 1.0
                r[R_LOCK_TIME] = r[R_LOCK_START]
        else:
            r[R_LOCK_RUN] = 0.0
            r[R_LOCK_START] = -1.0
    return skid
