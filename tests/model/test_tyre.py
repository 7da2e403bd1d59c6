import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from cabs_rig.model.tyre import friction, kd_coefficients, skid_ratio

DRY = (0.2, 0.85, 0.75)
WET = (0.2, 0.6, 0.5)


@pytest.mark.parametrize("road", [DRY, WET, (0.1, 1.1, 0.9), (0.35, 0.3, 0.1)])
def test_kiencke_daiss_identities(road):
    sp, mup, mu1 = road
    a, b, c = kd_coefficients(*road)
    assert friction(sp, a, b, c)[0] == pytest.approx(mup, rel=1e-12)
    assert friction(1.0, a, b, c)[0] == pytest.approx(mu1, rel=1e-12)
    # the peak is a maximum: zero slope there, lower on both sides
    assert friction(sp, a, b, c)[1] == pytest.approx(0.0, abs=1e-9)
    assert friction(sp * 0.9, a, b, c)[0] < mup > friction(min(1.0, sp * 1.1), a, b, c)[0]


def test_small_slip_slope_is_a_over_b():
    a, b, c = kd_coefficients(*DRY)
    assert a / b == pytest.approx(102.0, rel=0.01)  # the stiffness figure
    assert friction(0.0, a, b, c)[1] == pytest.approx(a / b)


@given(st.floats(-1.0, 1.0))
def test_slope_matches_finite_difference_and_is_odd(s):
    a, b, c = kd_coefficients(*WET)
    h = 1e-6
    num = (friction(s + h, a, b, c)[0] - friction(s - h, a, b, c)[0]) / (2 * h)
    if abs(s) > 2 * h:
        assert friction(s, a, b, c)[1] == pytest.approx(num, rel=1e-4, abs=1e-5)
    assert friction(-s, a, b, c)[0] == pytest.approx(-friction(s, a, b, c)[0])


def test_printed_c_would_break_wet_curve():
    """The reading notes: with the printed 2 mu_p mu_1 in c the denominator crosses zero on wet."""
    sp, mup, mu1 = WET
    c_printed = (mu1 * (1 + sp * sp) - 2 * mup * mu1) / (mup - mu1)
    b = sp * sp
    roots = [s for s in (i / 10000 for i in range(1, 10001)) if b + c_printed * s + s * s <= 0]
    assert roots, "the misprint should make the denominator vanish somewhere in 0..1"
    _, _, c = kd_coefficients(*WET)
    assert all(b + c * s + s * s > 0 for s in (i / 1000 for i in range(1001)))


def test_skid_ratio_eq17_and_floor():
    assert skid_ratio(10.0, 10.0 / 0.25 * 0.8, 0.25, 0.5) == pytest.approx(0.2)
    assert skid_ratio(10.0, 0.0, 0.25, 0.5) == 1.0
    assert math.isfinite(skid_ratio(0.0, 0.0, 0.25, 0.5))
