"""Friction of the CBD shoe lining against the housing, versus temperature (paper eq. 12).

Kinetic coefficient, three trend lines read off the paper's Fig. 4 (reading notes):

- ``T <= 250 C``: ``mu = T/1500 + 1/3`` (0.35 at 25 C, as the appendix says);
- ``250 < T <= 330 C``: ``mu = -T/1600 + 89/160``;
- ``T > 330 C``: ``mu = -T/480 + 15/16``.

Two ranges misbehave and the model says what it does there:

- from about 115 C to 250 C the first line exceeds the static coefficient (0.41). A kinetic
  coefficient above the static one would make the shoes re-stick at a higher torque than
  they break away, so stick-slip would chatter. The model caps the kinetic coefficient at
  the static one (``min(mu(T), mu_static)``): the lining then neither gains nor loses torque
  at breakaway.
- above 450 C the third line is negative. Friction cannot be negative; the model floors it
  at ``mu_floor`` (a config value; 0 means the shoes transmit nothing, full fade).
"""

from __future__ import annotations

from ._jit import njit


@njit
def kinetic_mu_eq12(temp_c: float) -> float:
    """Eq. 12 as printed (restored signs), without any clamping."""
    if temp_c <= 250.0:
        return temp_c / 1500.0 + 1.0 / 3.0
    if temp_c <= 330.0:
        return -temp_c / 1600.0 + 89.0 / 160.0
    return -temp_c / 480.0 + 15.0 / 16.0


@njit
def kinetic_mu(temp_c: float, mu_static: float, mu_floor: float) -> float:
    """Kinetic lining coefficient used by the model: eq. 12 clamped to ``[mu_floor, mu_static]``."""
    mu = kinetic_mu_eq12(temp_c)
    if mu > mu_static:
        mu = mu_static
    if mu < mu_floor:
        mu = mu_floor
    return mu
