"""What the commands share: the parser class, the config options, printing."""

from __future__ import annotations

import argparse
import json
import sys
import textwrap
from typing import Any, NoReturn

from cabs_rig.config import Config
from cabs_rig.errors import UsageError

__all__ = ["Parser", "add_command", "add_config_args", "add_fault_argument", "add_set_argument", "described", "fmt",
           "human_summary", "load_config", "parse_faults", "print_json", "split_sets", "warn"]


class Parser(argparse.ArgumentParser):
    """argparse that raises :class:`UsageError` (one line, exit 2) instead of printing usage."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{self.prog}: {message}")


def add_config_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("config (layered: the packaged default, each --config in order, then each --set)")
    g.add_argument("--config", metavar="FILE", action="append", default=[],
                   help="a config file (YAML) layered on the packaged default; it may hold only the keys it "
                        "changes; repeat to layer several, in order")
    add_set_argument(g, "override one config key after the files, e.g. --set road.surface=dry (repeat, or give "
                        "several KEY=VALUE after one --set)")


def add_dashboard_args(p: argparse.ArgumentParser) -> None:
    """``--dashboard [HOST:]PORT`` and ``--dashboard-hold`` (run, campaign)."""
    p.add_argument("--dashboard", metavar="[HOST:]PORT",
                   help="the live view in a browser, watch-only (binds 127.0.0.1 unless HOST is given; "
                        "PORT 0 takes a free port; the URL is printed)")
    p.add_argument("--dashboard-hold", action="store_true",
                   help="with --dashboard: keep the page served after the end, until Ctrl-C")


def add_fault_argument(p: argparse.ArgumentParser, help_text: str) -> None:
    """``--fault KIND@START[+DURATION][:ARG]|FILE`` (run, campaign, prototype), and the table
    of the fault kinds below the examples (:data:`~cabs_rig.hil.faults.FAULT_HELP`); what it
    gives is read by :func:`parse_faults`."""
    from cabs_rig.hil.faults import FAULT_HELP

    p.add_argument("--fault", action="append", default=[], metavar="KIND@START[+DURATION][:ARG]|FILE", help=help_text)
    p.epilog = f"{p.epilog}\n\n{FAULT_HELP}"


def hold_dashboard(dash: Any) -> None:
    """Keep ``dash`` serving until Ctrl-C (``--dashboard-hold``); its close then lingers only
    for what of the last update's time the hold has not already given."""
    import signal
    import time

    dash.held_since = time.monotonic()
    print(f"dashboard: still at {dash.url}; Ctrl-C to end", file=sys.stderr, flush=True)
    try:
        while True:
            signal.pause()
    except KeyboardInterrupt:
        pass


def add_set_argument(p: Any, help_text: str) -> None:
    """``--set KEY=VALUE``, one a use (the command line splits ``--set a=1 b=2`` into two, up
    to the first argument without ``=``: see :func:`split_sets`)."""
    p.add_argument("--set", dest="sets", metavar="KEY=VALUE", action="append", default=[], help=help_text)


def split_sets(argv: list[str]) -> list[str]:
    """``--set a=1 b=2 FILE`` as ``--set a=1 --set b=2 FILE``: the values after one ``--set``
    end at the first argument without ``=`` (a positional such as ``LOG.mcap``) or an option."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        out.append(tok)
        i += 1
        if tok == "--":
            out.extend(argv[i:])
            break
        if tok == "--set" and i < len(argv):
            out.append(argv[i])
            i += 1
            while i < len(argv) and "=" in argv[i] and not argv[i].startswith("-"):
                out += ["--set", argv[i]]
                i += 1
    return out


def described(help_text: str, description: str, examples: list[str], table: str = "") -> dict[str, Any]:
    """``add_parser`` keywords: the one-line help, a paragraph of description, examples, and a
    table kept as it is written (the fault kinds)."""
    epilog = "examples:\n" + "\n".join(f"  {e}" for e in examples)
    return {"help": help_text, "description": textwrap.fill(description, width=88),
            "epilog": epilog + (f"\n\n{table}" if table else ""),
            "formatter_class": argparse.RawDescriptionHelpFormatter}


def add_command(sub: Any, name: str, doc: str | None, run: Any, table: str = "") -> argparse.ArgumentParser:
    """The parser of the command ``name``, its help page written once, as its module's
    docstring ``doc`` (as click takes a command's help from its docstring): the first line,
    "cabs-rig NAME: HELP.", gives the one-line help; the paragraph after it the description
    (refilled, see :func:`described`); the lines of a last paragraph headed "examples:" the
    examples. The parser calls ``run``; ``table`` goes below the examples as it is.

    Under ``python -OO`` docstrings are stripped (``doc`` is None): the help is then read
    from the source of ``run``'s module, so that no page is blank."""
    if doc is None:
        doc = _source_docstring(run)
    head, _, rest = (doc or "").strip().partition("\n\n")
    description, _, examples = rest.partition("\n\nexamples:\n")
    help_text = head.partition(": ")[2].removesuffix(".")
    p: argparse.ArgumentParser = sub.add_parser(name, **described(
        help_text, " ".join(description.split()), [e.strip() for e in examples.splitlines() if e.strip()], table))
    p.set_defaults(func=run)
    return p


def _source_docstring(func: Any) -> str | None:
    """The module docstring of ``func``'s module, read from its source file (``-OO``)."""
    import ast

    module = sys.modules.get(getattr(func, "__module__", ""))
    path = getattr(module, "__file__", None)
    if not path:
        return None
    try:
        with open(path, encoding="utf-8") as f:
            return ast.get_docstring(ast.parse(f.read()), clean=False)
    except (OSError, SyntaxError, ValueError):
        return None


def load_config(args: argparse.Namespace) -> Config:
    from cabs_rig import config

    return config.load(args.config, args.sets)


def print_json(obj: Any) -> None:
    sys.stdout.write(json.dumps(obj, indent=2, allow_nan=False) + "\n")


def fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return "-" if v is None else str(v)


def parse_faults(specs: list[str]) -> list[Any]:
    from cabs_rig.hil.faults import parse_fault

    out = []
    for spec in specs:
        out.extend(parse_fault(spec))
    return out


def human_summary(s: dict[str, Any]) -> str:
    """The summary of a stop (``sim`` or ``run``) for a person: what was tested, then the
    results; a stop without a result says why instead of printing numbers it did not measure."""
    note: str = s.get("stop_note") or ""
    aborted = note.startswith("not measured")

    def f(v: Any, spec: str = "{:.3f}", unit: str = "") -> str:
        if aborted:
            return "not measured"
        return "-" if v is None else (spec.format(v) if isinstance(v, float) else str(v)) + unit

    lever = s.get("lever_force_n")
    requested = s.get("lever_force_requested_n")
    lever_text = f"{lever:g} N" if isinstance(lever, (int, float)) else (
        f"{requested:g} N requested" if requested is not None else "-")
    if requested is not None and isinstance(lever, (int, float)) and lever != requested:
        lever_text += f" (requested {requested:g} N)"
    locked = f(s["wheel_locked"]) + (f" at {s['lock_time_s']:.3f} s" if s["lock_time_s"] is not None else "")
    energy = s["energy_balance_error"]
    lines = [
        f"system {s['system']}, road {s.get('road_description') or s['road']}, {s['initial_speed_kmh']:g} km/h, "
        f"lever {lever_text}",
        f"  stop time          {f(s['stop_time_s'], unit=' s')}" + (f" ({note})" if note and not aborted else ""),
        f"  stop distance      {f(s['stop_distance_m'], '{:.2f}', ' m')}",
        f"  mean deceleration  {f(s['mean_decel_m_s2'], unit=' m/s^2')}",
        f"  peak skid ratio    {f(s['peak_skid_ratio'])}",
        f"  wheel locked       {locked}",
        f"  max brake torque   {f(s['max_brake_torque_nm'], '{:.1f}', ' N m')}",
        f"  max CBD temp       {f(s['max_cbd_temp_c'], '{:.1f}', ' C')}",
        f"  max disc temps     {f(s.get('max_disc1_temp_c'), '{:.1f}', ' C')} (disc 1), "
        f"{f(s.get('max_disc2_temp_c'), '{:.1f}', ' C')} (disc 2)",
        f"  CBD lift-off       {f(s['cbd_disengage_speed_kmh'], '{:.1f}', ' km/h')}",
        "  energy balance     " + ("not measured" if aborted else "- (not measurable on the bus)" if energy is None
                                   else f"{100 * energy:.4f} % error"),
    ]
    if aborted:
        lines.append(f"  ({note[len('not measured: '):]})")
    return "\n".join(lines)


def warn(warnings: list[str]) -> None:
    from cabs_rig.logtools.summary import printable  # text from files: escaped for the terminal

    for w in warnings:
        print(f"warning: {printable(w)}", file=sys.stderr)
