"""The wheel (paper eq. 13) against the tyre contact, stepped linearly implicitly.

``I dw/dt = F_x R - T_b - N f_r R`` (eq. 13, ``d = f_r R``); rolling resistance is a torque on
the wheel only (a stated choice: it then reaches the vehicle through the tyre force, so the
flywheel's eq. 14 is ``I_f dw_f/dt = -F_x R_f``).

Near standstill the tyre is stiff: the slope of ``mu_g`` at small slip (``a/b = 102`` on dry)
makes the wheel's eigenvalue ``N R^2 (a/b) / (I V)``, about 2,900 1/s at 60 km/h and
35,000 1/s at 5 km/h. The step is therefore linearly implicit (Rosenbrock-Euler) in the
tyre force, which is unconditionally stable for that mode, while the brakes are Coulomb
friction handled as an event: a wheel that would reverse within a step stops at zero and
stays locked while the static brake torque can hold the tyre's pull (``mu_1 N R`` on a
skidding tyre); the torque the brakes transmit is then only what holds it.
"""

from __future__ import annotations

from ._jit import njit
from .tyre import friction


@njit
def wheel_step(w: float, kappa: float, dt: float, vehicle_speed_m_s: float, radius_m: float,
               inertia_kg_m2: float, normal_load_n: float, ka: float, kb: float, kc: float,
               brake_torque_nm: float, hold_torque_nm: float, rolling_torque_nm: float,
               relaxation_length_m: float, min_speed_m_s: float) -> tuple[float, float, float, float, float]:
    """Advance the wheel by ``dt``.

    ``brake_torque_nm`` is what the brakes resist with while the wheel turns (kinetic),
    ``hold_torque_nm`` what they can hold at standstill (static), ``rolling_torque_nm`` the
    rolling resistance while it rolls. ``kappa`` is the transient slip state, used only when
    ``relaxation_length_m > 0``.

    Returns ``(w_new, kappa_new, tyre_force_n, brake_torque_applied_nm, rolling_applied_nm)``:
    the tyre force over the step (linearised at its end, consistent with the implicit step)
    and the torques the brakes and rolling actually passed (less than the capacity when
    the wheel stops within the step or stays locked).
    """
    v = vehicle_speed_m_s
    vf = v if v > min_speed_m_s else min_speed_m_s
    vabs = v if v >= 0.0 else -v
    transient = relaxation_length_m > 0.0
    if transient:
        mu, dmu = friction(kappa, ka, kb, kc)
    else:
        mu, dmu = friction((v - w * radius_m) / vf, ka, kb, kc)
    f = mu * normal_load_n
    resisting = brake_torque_nm + rolling_torque_nm
    held = w <= 0.0 and f * radius_m <= hold_torque_nm
    if held:
        # Locked and holding: the brake passes exactly the tyre's pull.
        if transient:
            kappa = (kappa + dt * v / relaxation_length_m) / (1.0 + dt * vabs / relaxation_length_m)
            mu, dmu = friction(kappa, ka, kb, kc)
            f = mu * normal_load_n
        return 0.0, kappa, f, f * radius_m, 0.0
    if transient:
        # Linearly implicit Euler on (kappa, w):
        #   kappa' = (v - w R - |v| kappa)/sigma,  w' = (N R mu(kappa) - T)/I
        s = relaxation_length_m
        f1 = (v - w * radius_m - vabs * kappa) / s
        f2 = (f * radius_m - resisting) / inertia_kg_m2
        j11 = -vabs / s
        j12 = -radius_m / s
        j21 = normal_load_n * radius_m * dmu / inertia_kg_m2
        # (I - dt J) d = dt f
        m11 = 1.0 - dt * j11
        m12 = -dt * j12
        if j21 < 0.0:
            j21 = 0.0  # past the peak: keep the destabilising slope explicit (see below)
        m21 = -dt * j21
        det = m11 - m12 * m21  # m22 = 1
        dk = dt * (f1 - m12 * f2) / det
        dw = dt * (m11 * f2 - m21 * f1) / det
        f_lin = f + normal_load_n * dmu * dk
        kappa_new = kappa + dk
    else:
        dfdw = -normal_load_n * dmu * radius_m / vf
        # Implicit only in the stabilising part of the slope: past the friction peak the
        # tyre is destabilising (dF/dw > 0) and an implicit factor could change sign.
        stiff = dfdw if dfdw < 0.0 else 0.0
        dw = dt * (f * radius_m - resisting) / (inertia_kg_m2 - dt * radius_m * stiff)
        f_lin = f + dfdw * dw
        kappa_new = kappa
    w_new = w + dw
    if w_new >= 0.0:
        return w_new, kappa_new, f_lin, brake_torque_nm, rolling_torque_nm
    # The wheel stops within the step: it ends at rest, and the brakes passed only what
    # took its momentum and held the tyre for the rest of the step.
    dw = -w
    if transient:
        f_lin = f  # kappa change over a fraction of a step: keep the start value
        kappa_new = kappa
    else:
        f_lin = f + dfdw * dw
    passed = f_lin * radius_m - inertia_kg_m2 * dw / dt
    rolling = rolling_torque_nm if rolling_torque_nm < passed else passed
    if rolling < 0.0:
        rolling = 0.0
    return 0.0, kappa_new, f_lin, passed - rolling, rolling
