"""Every finding of the reading notes as a test with a number (see cabs_rig.sim.findings)."""

from __future__ import annotations

import pytest

from cabs_rig.sim.findings import (
    K_VALUES,
    P1_VALUES,
    evaluate,
    fall_recoveries,
    k_convergence,
    locked_torque,
    mean_torque,
    mean_torque_early,
    rise_slope,
    torque_falls,
)


def test_original_locks_on_dry_and_wet(studies):
    for su in ("dry", "wet"):
        s = studies.systems[("original", su)].summary
        assert s["wheel_locked"] and s["peak_skid_ratio"] > 0.99
        assert s["lock_time_s"] < 0.5


def test_cabs_locks_on_neither(studies):
    for su in ("dry", "wet"):
        s = studies.systems[("cabs", su)].summary
        assert not s["wheel_locked"]
        assert s["peak_skid_ratio"] < 0.30


def test_wet_p1_study_locks_at_3_5_and_4_only(studies):
    locked = {v: studies.p1[v].summary["wheel_locked"] for v in P1_VALUES}
    assert locked == {2.0: False, 2.5: False, 3.0: False, 3.2: False, 3.5: True, 4.0: True}
    assert studies.p1[3.5].summary["peak_skid_ratio"] > 0.99


def test_k_study_torque_and_skid_grow_with_k(studies):
    ks = [v for v in K_VALUES if v <= 4.5]
    skid = [studies.k[v].summary["peak_skid_ratio"] for v in ks]
    torque = [mean_torque_early(studies.k[v].history) for v in ks]
    assert skid == sorted(skid) and len(set(skid)) == len(skid)
    assert torque == sorted(torque) and len(set(torque)) == len(torque)


def test_k_study_30_percent_threshold(studies):
    for v in K_VALUES:
        if v <= 4.0:
            assert studies.k[v].summary["peak_skid_ratio"] < 0.30, v
    assert studies.k[4.5].summary["peak_skid_ratio"] >= 0.30


def test_k_study_torques_meet_after_cbd_disengages(studies):
    conv = k_convergence(studies)
    assert conv["spread"] < 0.02
    # they meet at brake 1's torque: the CBD passes nothing after lift-off
    assert conv["torques_nm"][0] == pytest.approx(124.2, abs=0.5)


def test_p2_and_rd2_change_stop_distance_under_5_percent(studies):
    d0 = studies.p2[8.0].summary["stop_distance_m"]
    for runs in (studies.p2, studies.rd2):
        for r in runs.values():
            assert abs(r.summary["stop_distance_m"] - d0) / d0 < 0.05


def test_cabs_torque_above_locked_original_on_wet_below_on_dry(studies):
    sy = studies.systems
    assert mean_torque(sy[("cabs", "wet")].history) > locked_torque(sy[("original", "wet")].history)
    assert mean_torque(sy[("cabs", "dry")].history) < locked_torque(sy[("original", "dry")].history)
    # the locked brake holds only mu_1 N R
    n = sy[("original", "wet")].summary["normal_load_n"]
    assert locked_torque(sy[("original", "wet")].history) == pytest.approx(0.5 * n * 0.2435, rel=0.01)


def test_cabs_stops_shorter_on_wet_longer_on_dry(studies):
    d = {k: r.summary["stop_distance_m"] for k, r in studies.systems.items()}
    assert d[("cabs", "wet")] < d[("original", "wet")]
    assert d[("cabs", "dry")] > d[("original", "dry")]


def test_cabs_torque_rises_faster(studies, base):
    rt = base.get("test.rise_time_s")
    for su in ("dry", "wet"):
        assert rise_slope(studies.systems[("cabs", su)].history, rt) > 1.1 * rise_slope(
            studies.systems[("original", su)].history, rt)


def test_cabs_torque_continuous_eabs_cycles(studies):
    for su in ("dry", "wet"):
        assert torque_falls(studies.systems[("cabs", su)].history) == []
        assert fall_recoveries(studies.systems[("eabs", su)].history) >= 3


def test_continuity_check_can_fail(studies):
    """The fall detector is not blind: it sees the original's lock and the CBD's lift-off."""
    assert torque_falls(studies.systems[("original", "wet")].history)
    assert len(torque_falls(studies.systems[("eabs", "wet")].history)) >= 3


def test_evaluate_reports_every_finding_holding(studies, base):
    found = evaluate(studies, base.get("test.rise_time_s"))
    assert len(found) == 11
    assert [f.key for f in found if not f.holds] == []


def test_the_studies_configs_are_the_ones_set_would_make(base):
    """run_studies makes its 25 configs with config.variants (fast); each is the config that
    ``--set`` makes from the same keys, tree, origins and hash alike (its old way)."""
    from cabs_rig.config import apply_sets, variants
    from cabs_rig.sim.findings import study_rows

    rows = [row for _, _, row in study_rows()]
    assert len(rows) == 25
    for row, fast in zip(rows, variants(base, rows, source="--set"), strict=True):
        sets = [f"{k}={'null' if v is None else v}" for k, v in row.items()]
        slow = apply_sets(base, sets)
        assert (fast.data, fast.origins, fast.source) == (slow.data, slow.origins, slow.source), sets
        assert (fast.hash(), fast.rig_hash()) == (slow.hash(), slow.rig_hash())
