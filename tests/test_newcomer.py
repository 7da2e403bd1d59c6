"""What a newcomer tripped over, each item a test: layered configs, config show and keys,
typos, numbers, YAML errors, --debug, failed runs, exit codes, output folders, outputs that
say what they mean, help texts, figures (their text boxes measured)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from cabs_rig import config
from cabs_rig.cli import build_parser, main
from cabs_rig.commands import COMMANDS

DATA = Path(__file__).resolve().parent / "data"
OLD = DATA / "recording-0.2.0-premove.mcap"


def one_error(capsys) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("error: ")]
    assert len(lines) == 1, err
    return lines[0]


# --- configs -----------------------------------------------------------------------------------


def test_a_two_line_config_layers_on_the_defaults(tmp_path, capsys):
    part = tmp_path / "partial.yaml"
    part.write_text("brakes:\n  p1_ratio: 3.5\n")
    assert main(["sim", "--json", "--config", str(part)]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["wheel_locked"] is True  # P1 = 3.5 locks on wet: the file took effect, the rest is default
    cfg = config.load([part])
    assert cfg.get("brakes.p1_ratio") == 3.5 and cfg.get("brakes.p2_ratio") == 8.0
    assert cfg.origins["brakes.p1_ratio"] == str(part) and cfg.origins["brakes.p2_ratio"] == "default"


def test_several_files_layer_in_order_and_set_comes_last(tmp_path, capsys):
    base, unit = tmp_path / "base.yaml", tmp_path / "unit42.yaml"
    base.write_text("brakes:\n  p1_ratio: 3.0\n  p2_ratio: 6\nroad:\n  surface: dry\n")
    unit.write_text("brakes:\n  p1_ratio: 3.1\n")
    assert main(["config", "show", "--json", "--config", str(base), "--config", str(unit),
                 "--set", "road.surface=wet"]) == 0
    rows = {r["key"]: r for r in json.loads(capsys.readouterr().out)}
    assert rows["brakes.p1_ratio"] == {"key": "brakes.p1_ratio", "value": 3.1, "unit": "", "origin": str(unit)}
    assert rows["brakes.p2_ratio"]["value"] == 6 and rows["brakes.p2_ratio"]["origin"] == str(base)
    assert rows["road.surface"]["value"] == "wet" and rows["road.surface"]["origin"] == "--set"
    assert rows["vehicle.mass_kg"]["origin"] == "default" and rows["vehicle.mass_kg"]["unit"] == "kg"
    assert main(["config", "show", "--changed", "--config", str(unit)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 1 and out[0].startswith("brakes.p1_ratio") and out[0].endswith(str(unit))


def test_config_keys_lists_unit_bounds_and_meaning(capsys):
    assert main(["config", "keys", "--json"]) == 0
    rows = {r["key"]: r for r in json.loads(capsys.readouterr().out)}
    assert set(rows) == set(config.SPEC)
    m = rows["vehicle.mass_kg"]
    assert m["unit"] == "kg" and m["bounds"] == "> 0" and m["default"] == 113 and "Table 1" in m["meaning"]
    assert rows["system"]["bounds"] == "cabs | original | eabs"
    assert rows["rig.host_timeout_s"]["bounds"].endswith("or null") and rows["rig.host_timeout_s"]["unit"] == "s"
    assert all(r["meaning"] for r in rows.values()), [k for k, r in rows.items() if not r["meaning"]]
    assert main(["config", "keys"]) == 0
    assert "test.initial_speed_kmh [km/h]: > 0 and <= 300; default 60" in capsys.readouterr().out


@pytest.mark.parametrize("where", ["set", "file"])
def test_a_typo_suggests_the_key(where, tmp_path, capsys):
    if where == "set":
        argv = ["sim", "--set", "road.surfce=dry"]
    else:
        f = tmp_path / "typo.yaml"
        f.write_text("road:\n  surfce: dry\n")
        argv = ["sim", "--config", str(f)]
    assert main(argv) == 2
    line = one_error(capsys)
    assert "road.surfce: unknown key (did you mean road.surface?)" in line


def test_numbers_take_scientific_notation(tmp_path, capsys):
    assert main(["sim", "--json", "--set", "test.lever_force_n=1.5e2", "sim.dt_s=1e-3"]) == 0
    assert json.loads(capsys.readouterr().out)["lever_force_n"] == 150.0
    f = tmp_path / "sci.yaml"
    f.write_text("test:\n  lever_force_n: 3.0e2\n  rise_time_s: 5e-2\n")
    cfg = config.load([f])
    assert cfg.get("test.lever_force_n") == 300.0 and cfg.get("test.rise_time_s") == 0.05


def test_yaml_errors_name_line_column_and_reason(tmp_path, capsys):
    f = tmp_path / "bad.yaml"
    f.write_text("brakes:\n  p1_ratio: 3.5\n   p2_ratio: [1, 2\n")
    assert main(["sim", "--config", str(f)]) == 2
    line = one_error(capsys)
    assert re.search(r"not valid YAML at line 3, column \d+: ", line), line


# --- errors and exit codes ----------------------------------------------------------------------


def test_debug_adds_the_traceback_and_keeps_the_exit_code(capsys):
    assert main(["--debug", "sim", "--set", "road.surfce=dry"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" in err and "error: --set: road.surfce: unknown key" in err
    assert main(["sim", "--set", "road.surfce=dry"]) == 2
    assert "Traceback" not in capsys.readouterr().err


def test_a_failed_run_says_what_happened_and_what_to_do(tmp_path, capsys):
    code = main(["run", "--prototype", "none", "--json", "-o", str(tmp_path / "r.mcap"),
                 "--set", "loop.connect_timeout_s=0.2"])
    assert code == 3
    cap = capsys.readouterr()
    s = json.loads(cap.out)
    err = [ln for ln in cap.err.splitlines() if ln]
    assert err[-2] == "error: no RigInfo within 0.2 s"
    assert err[-1].startswith("hint: nothing answered on virtual:cabs-rig")
    # the aborted run's outcome is not reported as a result
    for k in ("peak_skid_ratio", "wheel_locked", "max_brake_torque_nm", "stop_distance_m", "lever_force_n"):
        assert s[k] is None, k
    assert s["stop_note"].startswith("not measured: the run went safe in phase idle before it braked")
    assert s["ended_in_phase"] == "idle" and s["partial"] is None


def test_the_human_summary_of_an_aborted_run_says_not_measured(tmp_path, capsys):
    main(["run", "--prototype", "none", "-o", str(tmp_path / "r.mcap"), "--set", "loop.connect_timeout_s=0.2"])
    out = capsys.readouterr().out
    assert "peak skid ratio    not measured" in out and "wheel locked       not measured" in out
    assert "0.000" not in out.split("loop")[0] and "False" not in out


def test_an_aborted_run_while_braking_keeps_what_it_measured_apart(fast):
    from nodes import lockstep

    res, _ = lockstep(fast, faults=("silence@0.5",))
    s = res.summary
    assert res.exit_code == 3 and s["peak_skid_ratio"] is None and s["ended_in_phase"] == "running"
    assert "after 0.5" in s["stop_note"] and s["partial"]["peak_skid_ratio"] > 0.0
    assert 0.49 < s["partial"]["t_run_s"] < 0.53


def test_a_bus_that_cannot_be_opened_is_exit_8(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "-i", "socketcan", "-c", "nosuchcan9", "--arm", "--prototype", "none", "--unit-serial",
                 "SN1", "--operator", "tester"]) == 8
    assert "cannot open CAN interface 'socketcan' channel 'nosuchcan9'" in one_error(capsys)
    assert main(["run", "-i", "no-such-interface", "--arm", "--prototype", "none"]) == 2  # a typo: usage
    assert "unknown interface" in one_error(capsys)


def test_every_output_makes_its_folder(tmp_path, capsys):
    out = tmp_path / "a" / "b"
    assert main(["sweep", "--param", "brakes.p1_ratio=3,3.5", "--csv", str(out / "s.csv"),
                 "--plot", str(out / "s.png")]) == 0
    assert main(["run", "--pace", "fast", "-o", str(out / "r" / "run.mcap"), "--set", "test.initial_speed_kmh=20"]) == 0
    assert main(["export", str(OLD), "-o", str(out / "e" / "x.blf")]) == 0
    assert main(["plot", str(OLD), "-o", str(out / "p" / "x.png")]) == 0
    assert main(["replay", str(OLD), "--against-model", "--plot", str(out / "q" / "a.png")]) == 0
    assert main(["recover", str(OLD), "-o", str(out / "c" / "x.mcap")]) == 0
    for f in ("s.csv", "s.png", "r/run.mcap", "e/x.blf", "p/x.png", "q/a.png", "c/x.mcap"):
        assert (out / f).stat().st_size > 0, f


# --- outputs that say what they mean ----------------------------------------------------------


def test_a_stop_that_does_not_finish_says_why(capsys):
    assert main(["sim", "--set", "brakes.p1_ratio=0", "brakes.p2_ratio=0", "sim.max_time_s=5"]) == 0
    out = capsys.readouterr().out
    assert "stop time          - (did not stop within sim.max_time_s (5 s))" in out
    assert main(["sim", "--json", "--set", "brakes.p1_ratio=0", "brakes.p2_ratio=0", "sim.max_time_s=5"]) == 0
    assert json.loads(capsys.readouterr().out)["stop_note"] == "did not stop within sim.max_time_s (5 s)"


def test_a_run_whose_lever_releases_does_not_stop_and_says_why(fast):
    from nodes import lockstep

    cfg = config.apply_sets(fast, ["test.lever_profile=[{t_s: 0.5, lever_force_n: 0}]", "sim.max_time_s=2"])
    res, _ = lockstep(cfg)
    assert res.exit_code == 0 and res.summary["stopped"] is False
    assert res.summary["stop_note"] == "did not stop within sim.max_time_s (2 s)"


def test_the_status_line_shows_a_dash_for_skid_while_not_braking(base):
    import io

    from cabs_rig.hil.host_model import HostModel
    from cabs_rig.hil.runner import StatusLine

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty = Tty()
    StatusLine(tty).update(HostModel(base), 1, 3.0, "paced")
    assert "skid     -" in tty.getvalue() and "nan" not in tty.getvalue() and "paced" in tty.getvalue()


def test_headers_name_the_road_changes(capsys):
    assert main(["sim", "--set", "road.profile=[{t_s: 1.0, surface: dry}]"]) == 0
    assert capsys.readouterr().out.startswith("system cabs, road wet → dry at 1 s, 60 km/h")
    cfg = config.load(None, ["road.profile=[{t_s: 1.0, surface: dry}, {t_s: 2.5, peak_mu: 0.3, locked_mu: 0.2}]"])
    assert cfg.road_description() == "wet → dry at 1 s → peak mu 0.3, locked mu 0.2 at 2.5 s"


def test_prototype_says_what_it_does_and_did(capsys):
    assert main(["prototype", "--duration", "0.3", "--fault", "silence@0"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "prototype on virtual:cabs-rig: 1000 Hz, system cabs, 1 fault scheduled, for 0.3 s"
    assert out[1].startswith("ended: duration 0.3 s reached; sent ") and "received 0" in out[1]
    assert "faults applied: none" in out[1]  # never entered run mode: the fault never started


def test_replay_set_stops_at_the_recording_and_names_its_three_results(capsys):
    assert main(["replay", "--set", "road.surface=dry", str(OLD)]) == 0
    out = capsys.readouterr().out
    assert "measured" in out and "model" in out and "with change" in out
    assert "measured: what the rig measured in the recorded run" in out


def test_set_takes_several_values_up_to_the_first_without_equals():
    from cabs_rig.commands._common import split_sets

    assert split_sets(["replay", "--set", "a=1", "b=2", "LOG.mcap", "--json"]) == [
        "replay", "--set", "a=1", "--set", "b=2", "LOG.mcap", "--json"]
    assert split_sets(["sim", "--set", "a=1", "--set", "b=2"]) == ["sim", "--set", "a=1", "--set", "b=2"]
    assert split_sets(["x", "--", "--set", "a=1", "b=2"]) == ["x", "--", "--set", "a=1", "b=2"]


def test_info_shows_the_unit_serial_and_the_operator(tmp_path, capsys):
    p = tmp_path / "r.mcap"
    assert main(["run", "--pace", "fast", "-o", str(p), "--unit-serial", "SN 0042", "--operator", "A. Tester",
                 "--set", "test.initial_speed_kmh=20"]) == 0
    capsys.readouterr()
    assert main(["info", str(p)]) == 0
    out = capsys.readouterr().out
    assert "unit         SN 0042   operator A. Tester   interface virtual:cabs-rig   pace fast" in out


# --- help --------------------------------------------------------------------------------------


def _subparsers():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return sub.choices


@pytest.mark.parametrize("name", sorted(_subparsers()))
def test_every_command_has_a_description_and_examples(name, capsys):
    p = _subparsers()[name]
    assert p.description and len(p.description.split()) >= 12, name
    assert p.epilog and p.epilog.startswith("examples:\n  cabs-rig "), name
    assert 2 <= sum(1 for ln in p.epilog.splitlines() if ln.startswith("  cabs-rig ")) <= 4
    for a in p._actions:
        if not a.option_strings and a.dest not in ("help",) and a.__class__.__name__ != "_SubParsersAction":
            assert a.help, f"{name}: positional {a.dest} says nothing of what it is"


def test_every_command_is_in_the_table():
    assert {c.__name__.rsplit(".", 1)[-1] for c in COMMANDS} == set(_subparsers())


@pytest.mark.parametrize("name", ["run", "prototype"])
def test_the_fault_kinds_are_in_the_help(name, capsys):
    from cabs_rig.hil.faults import KINDS

    assert main([name, "--help"]) == 0
    out = capsys.readouterr().out
    for kind in KINDS:
        assert f"  {kind}@" in out, kind


def test_output_is_spelled_o_everywhere_and_paper_keeps_out(tmp_path, paper_out):
    for name in ("run", "recover", "plot", "export", "paper"):
        opts = {s for a in _subparsers()[name]._actions for s in a.option_strings}
        assert {"-o", "--output"} <= opts, name
    # paper_out is `paper --out` run whole (tests/conftest.py, once a session); -o and --output
    # are the same command: the same arguments, to the last one (drawing the paper's eight
    # figures again to show it cost 3.9 s)
    paper = _subparsers()["paper"]
    spelled = [vars(paper.parse_args([flag, str(tmp_path / "b")])) for flag in ("--out", "-o", "--output")]
    assert spelled[0] == spelled[1] == spelled[2] and str(tmp_path / "b") in spelled[0].values()
    assert (paper_out / "findings.md").exists()


# --- figures (their text boxes, measured) -------------------------------------------------------


def _overlap(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def test_the_recording_plot_labels_every_event_whole_inside_its_strip(fast, tmp_path):
    from cabs_rig.logtools.plot import plot
    from cabs_rig.logtools.source import open_log
    from lockstep_recording import record_lockstep

    # several lever steps: every one is a rate-limit event beside the phase changes
    steps = ", ".join(f"{{t_s: {0.2 * i:.1f}, lever_force_n: {300 if i % 2 else 460}, ramp_s: 0}}" for i in range(1, 8))
    p = tmp_path / "events.mcap"
    record_lockstep(p, config.apply_sets(fast, [f"test.lever_profile=[{steps}]"]))
    r = plot(open_log(p), tmp_path / "events.png")
    labels = r["event_labels"]
    assert r["events"] >= 10 and len(labels) == r["events"] and r["events_unlabelled"] == 0
    strip = r["strip_box"]
    texts = [t for t, _ in labels]
    assert "running -> stopping: vehicle at rest" in texts  # whole, not cut
    for text, box in labels:
        assert strip[0] <= box[0] and box[2] <= strip[2] and strip[1] <= box[1] and box[3] <= strip[3], text
    for i, (ta, a) in enumerate(labels):
        for tb, b in labels[i + 1:]:
            assert not _overlap(a, b), (ta, tb)


def test_the_sweep_plot_names_its_key_and_units(tmp_path, monkeypatch):
    from cabs_rig.sim import outputs

    figs = []
    monkeypatch.setattr(outputs, "save_figure", lambda fig, path: figs.append(fig))
    rows = [{"brakes.p1_ratio": v, "stop_distance_m": 50.0 + v, "peak_skid_ratio": 0.1 * v,
             "max_brake_torque_nm": 100 + v, "wheel_locked": v > 3} for v in (2.0, 3.0, 3.5)]
    outputs.plot_sweep(tmp_path / "s.png", rows, ["brakes.p1_ratio"])
    fig = figs[0]
    axes = fig.axes
    assert [a.get_ylabel() for a in axes] == ["stop distance (m)", "peak skid ratio", "max brake torque (N m)"]
    assert fig._suptitle.get_text().startswith("sweep of brakes.p1_ratio")
    outputs.plot_sweep(tmp_path / "t.png", [{**r, "test.initial_speed_kmh": 60} for r in rows],
                       ["test.initial_speed_kmh"])
    assert figs[1].axes[-1].get_xlabel() == "test.initial_speed_kmh (km/h)"
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    boxes = [t.get_window_extent(renderer).extents for a in axes for t in (a.yaxis.label, a.xaxis.label)
             if t.get_text()] + [fig._suptitle.get_window_extent(renderer).extents]
    w, h = fig.bbox.width, fig.bbox.height
    for b in boxes:
        assert b[0] >= 0 and b[2] <= w and b[1] >= 0 and b[3] <= h
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            assert not _overlap(a, b)


def test_against_model_plots_wheel_speed_in_km_h(tmp_path, monkeypatch):
    from cabs_rig import outputs  # replay saves its figure through cabs_rig.outputs.save_figure
    from cabs_rig.logtools import replay

    figs = []
    monkeypatch.setattr(outputs, "save_figure", lambda fig, path: figs.append(fig))
    replay.against_model(OLD, plot=tmp_path / "a.png")
    labels = [a.get_ylabel() for a in figs[0].axes]
    assert "wheel rim speed (km/h)" in labels and not any("rad/s" in x for x in labels)
    speed = figs[0].axes[labels.index("wheel rim speed (km/h)")].lines[0].get_ydata()
    assert 15 < max(speed) < 25  # a 20 km/h stop, in km/h


def test_findings_format_their_numbers_and_place_the_k5_release(studies, base):
    from cabs_rig.sim.findings import evaluate, findings_markdown

    md = findings_markdown(evaluate(studies, base.get("test.rise_time_s")), {}, base)
    assert not re.search(r"\d\.\d{5,}", md), re.search(r"\d\.\d{5,}", md)
    assert "the CBD lets go at 0.44 skid and 55.6 km/h" in md
    assert "lets go at 1.00 skid" not in md
