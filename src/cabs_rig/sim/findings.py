"""The paper's parameter studies and findings, measured on our model.

Each study runs the stops the paper ran (sec. 3.4 and 4); each finding states the
paper's claim, our numbers, and whether it holds. ``cabs-rig paper`` writes them with the
figures; the tests assert on the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import pairwise
from typing import Any

import numpy as np

from cabs_rig.config import Config, variants
from cabs_rig.contract import READ_SPEED_M_S
from cabs_rig.sim import StopResult, simulate

P1_VALUES = (2.0, 2.5, 3.0, 3.2, 3.5, 4.0)
K_VALUES = (3.0, 3.5, 4.0, 4.5, 5.0)
P2_VALUES = (4.0, 6.0, 8.0, 10.0, 12.0)
RD2_VALUES = (0.06, 0.0871, 0.11)
SYSTEMS = ("cabs", "original", "eabs")
SURFACES = ("dry", "wet")

#: Continuity: a fall of more than this fraction ...
DIP_FRACTION = 0.20
#: ... within this window (s) counts as a discontinuity of the braking torque.
DIP_WINDOW_S = 0.050
#: The rising stage's slope is taken over this window (s), to read through single-sample steps.
RISE_WINDOW_S = 0.005


@dataclass
class Finding:
    """One claim of the paper, what we measured, and whether it holds."""

    key: str
    claim: str
    measured: str
    holds: bool
    numbers: dict[str, Any] = field(default_factory=dict)


def _read_mask(h: dict[str, np.ndarray]) -> np.ndarray:
    return h["vehicle_speed_m_s"] > READ_SPEED_M_S


def torque_falls(h: dict[str, np.ndarray], exclude_disengage: bool = True) -> list[tuple[float, float]]:
    """Falls of the braking torque by more than :data:`DIP_FRACTION` within :data:`DIP_WINDOW_S`
    while above 5 km/h, as ``(time_s, fraction)``; one entry per fall (consecutive samples
    merged). With ``exclude_disengage``, a window that contains the CBD's lift-off is
    skipped (the one fall the paper expects: brake 2's share ends there)."""
    t = h["time_s"]
    tq = h["brake_torque_nm"]
    ok = _read_mask(h)
    eng = h["cbd_engaged"]
    dt = t[1] - t[0] if len(t) > 1 else 1e-3
    n = max(1, int(round(DIP_WINDOW_S / dt)))
    if len(t) <= n:
        return []
    # sample i (from n on) against the window tq[i-n .. i], all at once (as the loop over i
    # that this replaced, value for value: the same max, the same difference and quotient)
    ref = np.lib.stride_tricks.sliding_window_view(tq, n + 1).max(axis=1)
    cur = tq[n:]
    frac = np.zeros(len(cur))
    big = ref > 1.0
    frac[big] = (ref[big] - cur[big]) / ref[big]
    cond = ok[n:] & (frac > DIP_FRACTION)
    if exclude_disengage:
        lift = np.zeros(len(t), dtype=np.int64)
        lift[1:] = (eng[:-1] > 0.5) & (eng[1:] < 0.5)
        c = np.concatenate(([0], np.cumsum(lift)))
        cond &= (c[n + 1:] - c[:len(t) - n]) == 0  # no lift-off in the window
    # one entry per run of consecutive samples: a run starts where the one before is not in it
    start = cond.copy()
    start[1:] &= ~cond[:-1]
    idx = np.nonzero(start)[0]
    return [(float(t[n + i]), float(frac[i])) for i in idx]


def fall_recoveries(h: dict[str, np.ndarray]) -> int:
    """How often the braking torque fell (as :func:`torque_falls`) and then climbed back to
    at least 90 % of where it fell from, above 5 km/h."""
    t = h["time_s"]
    tq = h["brake_torque_nm"]
    count = 0
    for t_fall, _ in torque_falls(h, exclude_disengage=True):
        i = int(np.searchsorted(t, t_fall))
        dt = t[1] - t[0]
        n = max(1, int(round(DIP_WINDOW_S / dt)))
        ref = tq[max(0, i - n):i + 1].max()
        after = np.nonzero((tq[i:] >= 0.9 * ref) & _read_mask(h)[i:])[0]
        if after.size:
            count += 1
    return count


def rise_slope(h: dict[str, np.ndarray], rise_time_s: float) -> float:
    """Steepest rise of the braking torque (N m/s) over :data:`RISE_WINDOW_S` during the
    rising stage (while the lever force ramps up, ``rise_time_s``), the slope Fig. 9 compares."""
    t = h["time_s"]
    tq = h["brake_torque_nm"]
    dt = t[1] - t[0]
    n = max(1, int(round(RISE_WINDOW_S / dt)))
    m = int(np.searchsorted(t, max(rise_time_s, RISE_WINDOW_S)))
    if m <= n:
        return 0.0
    return float(np.max(tq[n:m + 1] - tq[:m + 1 - n]) / (n * dt))


def overtake_time(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> float:
    """First time (s) the braking torque of ``a`` exceeds that of ``b`` (same time grid); inf if never."""
    n = min(len(a["time_s"]), len(b["time_s"]))
    idx = np.nonzero(a["brake_torque_nm"][:n] > b["brake_torque_nm"][:n])[0]
    return float(a["time_s"][idx[0]]) if idx.size else float("inf")


def mean_torque(h: dict[str, np.ndarray]) -> float:
    """Mean braking torque (N m) while above 5 km/h."""
    m = _read_mask(h)
    return float(h["brake_torque_nm"][m].mean())


def locked_torque(h: dict[str, np.ndarray]) -> float:
    """Mean braking torque (N m) while the wheel is locked (skid > 0.99) above 5 km/h; nan if never."""
    m = _read_mask(h) & (h["skid_ratio"] > 0.99)
    return float(h["brake_torque_nm"][m].mean()) if m.any() else float("nan")


def torque_at(h: dict[str, np.ndarray], t_s: float) -> float:
    i = min(int(np.searchsorted(h["time_s"], t_s)), len(h["time_s"]) - 1)
    return float(h["brake_torque_nm"][i])


@dataclass
class Studies:
    """All stops the findings need, keyed by what varies."""

    p1: dict[float, StopResult]
    k: dict[float, StopResult]
    p2: dict[float, StopResult]
    rd2: dict[float, StopResult]
    systems: dict[tuple[str, str], StopResult]


#: The keys that make the road a preset's own (its friction curve, not one given by hand).
_PRESET = {"road.peak_slip": None, "road.peak_mu": None, "road.locked_mu": None}


def study_rows() -> list[tuple[str, Any, dict[str, Any]]]:
    """The studies' stops as ``(group, value, {dotted key: value})``: wet P1, K, P2 and R_d2
    with the C-ABS, and every system on dry and wet."""
    wet = {"road.surface": "wet", **_PRESET, "system": "cabs"}
    return [
        *(("p1", v, {**wet, "brakes.p1_ratio": v}) for v in P1_VALUES),
        *(("k", v, {**wet, "cbd.gear_ratio": v}) for v in K_VALUES),
        *(("p2", v, {**wet, "brakes.p2_ratio": v}) for v in P2_VALUES),
        *(("rd2", v, {**wet, "brakes.rd2_m": v}) for v in RD2_VALUES),
        *(("systems", (sy, su), {"system": sy, "road.surface": su, **_PRESET}) for sy in SYSTEMS for su in SURFACES),
    ]


def run_studies(base: Config) -> Studies:
    """Run the paper's studies (:func:`study_rows`) on ``base``.

    The 25 configs are made at once with :func:`~cabs_rig.config.variants` (each value checked
    once; the same configs as ``--set`` makes, ``tests/test_findings.py`` compares them), not
    from a ``--set`` list each: read as YAML, copied whole and checked whole, that cost as much
    as the stop itself (3 ms a config here), and ``robustness`` runs the studies 40 times."""
    plan = study_rows()
    groups: dict[str, dict[Any, StopResult]] = {group: {} for group, _, _ in plan}
    for (group, value, _), cfg in zip(plan, variants(base, [row for _, _, row in plan], source="--set"), strict=True):
        groups[group][value] = simulate(cfg)
    return Studies(**groups)


def _spread(values: list[float]) -> float:
    return (max(values) - min(values)) / (sum(values) / len(values))


def evaluate(st: Studies, rise_time: float) -> list[Finding]:
    """Every finding of the reading notes, with its numbers (``rise_time``: the lever's ramp, s)."""
    return [*_lock_findings(st), *_k_findings(st), *_torque_findings(st), *_shape_findings(st, rise_time)]


def _lock_findings(st: Studies) -> list[Finding]:
    """Which brake locks the wheel: the original, the C-ABS, and the P1 study."""
    out: list[Finding] = []
    sy = st.systems
    lk = {k: sy[k].summary["wheel_locked"] for k in sy}
    out.append(Finding(
        "original_locks", "With 460 N on the lever the original brake locks the wheel on dry and on wet asphalt.",
        f"original: locked on dry {lk[('original', 'dry')]} (at {_s(sy[('original', 'dry')].summary['lock_time_s'])}), "
        f"on wet {lk[('original', 'wet')]} (at {_s(sy[('original', 'wet')].summary['lock_time_s'])})",
        lk[("original", "dry")] and lk[("original", "wet")],
        {"dry": lk[("original", "dry")], "wet": lk[("original", "wet")]}))

    sk = {k: sy[k].summary["peak_skid_ratio"] for k in sy}
    out.append(Finding(
        "cabs_no_lock", "The C-ABS does not lock the wheel on either surface.",
        f"C-ABS peak skid {sk[('cabs', 'dry')]:.3f} on dry, {sk[('cabs', 'wet')]:.3f} on wet; locked: "
        f"{lk[('cabs', 'dry')]}, {lk[('cabs', 'wet')]}",
        not lk[("cabs", "dry")] and not lk[("cabs", "wet")],
        {"peak_skid_dry": sk[("cabs", "dry")], "peak_skid_wet": sk[("cabs", "wet")]}))

    p1l = {v: r.summary["wheel_locked"] for v, r in st.p1.items()}
    p1s = {v: r.summary["peak_skid_ratio"] for v, r in st.p1.items()}
    out.append(Finding(
        "p1_study", "Wet, P1 from 2 to 4: P1 = 3.5 and 4.0 lock the wheel (skid 100 %); 3 to 3.5 is the best range, "
        "the effective design uses 3.2.",
        "; ".join(f"P1={v:g}: skid {p1s[v]:.3f}{' LOCKED' if p1l[v] else ''}, "
                  f"{st.p1[v].summary['stop_distance_m']:.1f} m" for v in P1_VALUES),
        p1l[3.5] and p1l[4.0] and not p1l[3.0] and not p1l[3.2] and not p1l[2.0] and not p1l[2.5],
        {"locked": p1l, "peak_skid": p1s}))
    return out


def _k_findings(st: Studies) -> list[Finding]:
    """The K (gear ratio) study: torque and skid grow with K, the 30 % bound, the convergence."""
    out: list[Finding] = []
    ks = {v: r.summary["peak_skid_ratio"] for v, r in st.k.items()}
    kt = {v: mean_torque_early(r.history) for v, r in st.k.items()}
    grow = [v for v in K_VALUES if v <= 4.5]
    mono_s = all(ks[a] < ks[b] for a, b in pairwise(grow))
    mono_t = all(kt[a] < kt[b] for a, b in pairwise(grow))
    out.append(Finding(
        "k_study_grows", "Wet, K from 3 to 5: braking torque and skid ratio grow with K.",
        "; ".join(f"K={v:g}: skid {ks[v]:.3f}, mean torque first 0.5 s {kt[v]:.1f} N m"
                  f"{' LOCKED' if st.k[v].summary['wheel_locked'] else ''}" for v in K_VALUES),
        mono_s and mono_t, {"peak_skid": ks, "early_torque": kt}))
    out.append(Finding(
        "k_study_30pct", "K should stay below 4.5 to keep the skid ratio under 30 %.",
        f"peak skid {ks[4.0]:.3f} at K=4.0, {ks[4.5]:.3f} at K=4.5"
        + (f"; K=5 locks the wheel: the CBD lets go at {rel['skid']:.2f} skid and {rel['speed_kmh']:.1f} km/h, "
           f"on the falling side of the tyre curve, where brake 1 alone then holds it"
           if st.k[5.0].summary["wheel_locked"] and (rel := cbd_release(st.k[5.0].history)) else ""),
        all(ks[v] < 0.30 for v in K_VALUES if v <= 4.0) and ks[4.5] >= 0.30, {"peak_skid": ks}))
    conv = k_convergence(st)
    out.append(Finding(
        "k_study_converge", "The torque curves converge once the CBD disengages at low speed, whatever K.",
        f"after the last CBD lift-off ({conv['t_s']:.2f} s) the torques of K = 3 to 4.5 are "
        f"{', '.join(f'{v:.1f}' for v in conv['torques_nm'])} N m (spread {100 * conv['spread']:.2f} %)",
        conv["spread"] < 0.02, conv))
    return out


def _torque_findings(st: Studies) -> list[Finding]:
    """P2 and R_d2's small effect, the C-ABS's torque against the locked original's, the stop distances."""
    out: list[Finding] = []
    sy = st.systems
    d0 = st.p2[8.0].summary["stop_distance_m"]
    p2d = {v: r.summary["stop_distance_m"] for v, r in st.p2.items()}
    rdd = {v: r.summary["stop_distance_m"] for v, r in st.rd2.items()}
    p2c = max(abs(d - d0) / d0 for d in p2d.values())
    rdc = max(abs(d - d0) / d0 for d in rdd.values())
    out.append(Finding(
        "p2_rd2_little", "P2 and R_d2 change the system only slightly.",
        f"P2 from {P2_VALUES[0]:g} to {P2_VALUES[-1]:g}: stop distance within {100 * p2c:.2f} %; "
        f"R_d2 from {RD2_VALUES[0]:g} to {RD2_VALUES[-1]:g} m: within {100 * rdc:.2f} %",
        p2c < 0.05 and rdc < 0.05, {"p2_change": p2c, "rd2_change": rdc, "p2_distance": p2d, "rd2_distance": rdd}))

    ct = {su: mean_torque(sy[("cabs", su)].history) for su in SURFACES}
    ot = {su: locked_torque(sy[("original", su)].history) for su in SURFACES}
    out.append(Finding(
        "torque_vs_locked", "C-ABS braking torque is higher than the locked original brake's on wet, lower on dry.",
        f"C-ABS mean {ct['wet']:.1f} N m vs locked original {ot['wet']:.1f} N m on wet; "
        f"{ct['dry']:.1f} vs {ot['dry']:.1f} N m on dry",
        ct["wet"] > ot["wet"] and ct["dry"] < ot["dry"], {"cabs_mean": ct, "original_locked": ot}))
    dist = {k: sy[k].summary["stop_distance_m"] for k in sy}
    out.append(Finding(
        "stop_distance", "So on wet the C-ABS stops sooner than the locked original, on dry the locked original "
        "stops sooner (Fig. 10).",
        f"wet: C-ABS {dist[('cabs', 'wet')]:.1f} m, original {dist[('original', 'wet')]:.1f} m, e-ABS "
        f"{dist[('eabs', 'wet')]:.1f} m; dry: C-ABS {dist[('cabs', 'dry')]:.1f} m, original "
        f"{dist[('original', 'dry')]:.1f} m, e-ABS {dist[('eabs', 'dry')]:.1f} m",
        dist[("cabs", "wet")] < dist[("original", "wet")] and dist[("cabs", "dry")] > dist[("original", "dry")],
        {"distance": {f"{a}/{b}": v for (a, b), v in dist.items()}}))
    return out


def _shape_findings(st: Studies, rise_time: float) -> list[Finding]:
    """The torque's shape: its faster rise (``rise_time``: the lever's ramp, s) and its continuity."""
    out: list[Finding] = []
    sy = st.systems
    rise = {k: rise_slope(sy[k].history, rise_time) for k in sy}
    cross = overtake_time(sy[("original", "wet")].history, sy[("cabs", "wet")].history)
    out.append(Finding(
        "rise_faster", "The C-ABS braking torque builds up faster than the original's in the rising stage (Fig. 9).",
        f"steepest rise while the lever ramps: C-ABS {rise[('cabs', 'wet')]:.0f} N m/s, original "
        f"{rise[('original', 'wet')]:.0f} N m/s (wet); {rise[('cabs', 'dry')]:.0f} vs "
        f"{rise[('original', 'dry')]:.0f} N m/s (dry). The CBD's share saturates at its capacity, and the "
        f"original's torque (heading for 310 N m) passes the C-ABS's at {1e3 * cross:.0f} ms (wet)",
        all(rise[("cabs", su)] > rise[("original", su)] for su in SURFACES),
        {"rise_slope_nm_s": {f"{a}/{b}": v for (a, b), v in rise.items()}}))

    cf = {su: torque_falls(sy[("cabs", su)].history) for su in SURFACES}
    er = {su: fall_recoveries(sy[("eabs", su)].history) for su in SURFACES}
    out.append(Finding(
        "continuous", "The C-ABS braking torque is continuous (no pressure cycling); an electronic ABS's falls "
        "and recovers (sec. 4.2).",
        f"C-ABS: {len(cf['dry'])} falls of more than {100 * DIP_FRACTION:.0f} % within "
        f"{1e3 * DIP_WINDOW_S:.0f} ms on dry, {len(cf['wet'])} on wet (CBD lift-off aside); e-ABS: {er['dry']} "
        f"falls and recoveries on dry, {er['wet']} on wet",
        not cf["dry"] and not cf["wet"] and er["dry"] >= 3 and er["wet"] >= 3,
        {"cabs_falls": {k: len(v) for k, v in cf.items()}, "eabs_cycles": er}))
    return out


def _s(t: float | None) -> str:
    """A time in s to the millisecond (``-`` for none)."""
    return "-" if t is None else f"{t:.3f} s"


def cbd_release(h: dict[str, np.ndarray]) -> dict[str, float] | None:
    """Where the CBD's shoes first lift off during a stop: the skid ratio and the vehicle
    speed (km/h) at that step; ``None`` if they never do."""
    e = h["cbd_engaged"]
    idx = np.nonzero((e[:-1] > 0.5) & (e[1:] < 0.5))[0]
    if not idx.size:
        return None
    i = int(idx[0]) + 1
    return {"skid": float(h["skid_ratio"][i]), "speed_kmh": float(h["vehicle_speed_m_s"][i] * 3.6),
            "t_s": float(h["time_s"][i])}


def mean_torque_early(h: dict[str, np.ndarray], until_s: float = 0.5) -> float:
    """Mean braking torque (N m) over the first ``until_s`` of the stop."""
    m = h["time_s"] <= until_s
    return float(h["brake_torque_nm"][m].mean())


def k_convergence(st: Studies) -> dict[str, Any]:
    """Torques of the non-locking K runs 0.2 s after the last of their CBDs lifted off."""
    runs = [st.k[v] for v in K_VALUES if v <= 4.5]
    t_off = []
    for r in runs:
        e = r.history["cbd_engaged"]
        idx = np.nonzero((e[:-1] > 0.5) & (e[1:] < 0.5))[0]
        t_off.append(float(r.history["time_s"][idx[-1] + 1]) if idx.size else 0.0)
    t = max(t_off) + 0.2
    tq = [torque_at(r.history, t) for r in runs]
    return {"t_s": t, "torques_nm": tq, "spread": _spread(tq), "lift_off_s": t_off}


def envelope_lines(envelope: list[dict[str, Any]]) -> list[str]:
    """The speed envelope in words, one line a system and surface."""
    out = []
    for e in envelope:
        what = f"{e['system']} on {e['surface']}"
        top = max((s for s in e["peak_skid"] if s is not None), default=float("nan"))
        if e["locks_at_every_speed"]:
            out.append(f"{what}: locks at every initial speed from {e['speeds_kmh'][0]:g} km/h")
        elif e["first_lock_kmh"] is None:
            over = [v for v, s in zip(e["speeds_kmh"], e["peak_skid"], strict=True) if s is not None and s > 0.3]
            out.append(f"{what}: no lock up to the road motor's {e['limit_kmh']:g} km/h; peak skid up to {top:.3f}"
                       + (f", over 30 % at {len(over)} of the {len(e['speeds_kmh'])} speeds scanned (the first "
                          f"{over[0]:g} km/h)" if over else ""))
        else:
            out.append(f"{what}: the highest initial speed without lock is {e['max_speed_no_lock_kmh']:g} km/h; it "
                       f"locks from {e['first_lock_kmh']:g} km/h"
                       + ("" if e.get("locks_above_first") else " (not at every speed above)"))
    return out


def findings_markdown(findings: list[Finding], figures: dict[str, str], base: Config,
                      envelope: list[dict[str, Any]] | None = None) -> str:
    lines = [
        "# The paper's findings on our model",
        "",
        f"Config: `{base.source}` (hash `{base.hash()[:12]}`). Every number below was measured by "
        "`cabs-rig paper` on this config; the tests assert the same numbers.",
        "",
        "| finding | paper | ours | holds |",
        "|---|---|---|---|",
    ]
    for f in findings:
        lines.append(f"| `{f.key}` | {f.claim} | {f.measured} | {'yes' if f.holds else '**no**'} |")
    if envelope:
        lines += ["", "## Ours, beside the paper's: the speed envelope", "",
                  "The paper reports 60 km/h only. The highest initial speed without a wheel lock, to 1 km/h "
                  f"(460 N, every system, dry and wet, up to the road motor's {envelope[0]['limit_kmh']:g} km/h; "
                  "`cabs-rig robustness` has the rest of how robust the findings are):", ""]
        lines += [f"- {s}" for s in envelope_lines(envelope)]
    lines += ["", "## Figures", ""]
    for name, what in figures.items():
        lines.append(f"- `{name}`: {what}")
    lines.append("")
    return "\n".join(lines)
