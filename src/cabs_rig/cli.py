"""The ``cabs-rig`` command line: one module per command in :mod:`cabs_rig.commands`, one
error policy here.

A :class:`~cabs_rig.errors.RigError` prints ``error: <message>`` on one line and exits with
its code (README, "Exit codes"); an OSError of the machine's (disk full, read-only, no such
file or folder, no permission) names the path and the cause (exit 11); SIGINT and SIGTERM
from the first line on exit 130 and 143 in one line (a loop hands them to the supervisor:
safe state, recording closed, summary); anything else is an internal error (exit 9). ``--debug``
adds the traceback and changes nothing else (the exit code stays the same).
"""

from __future__ import annotations

import argparse
import os
import sys
import traceback
from collections.abc import Sequence

from cabs_rig.errors import EnvironmentFault, Interrupted, RigError, catch_signals, is_environment

catch_signals()  # before the imports below (200 ms; seconds on a loaded machine): a SIGTERM now is one line too
try:
    from cabs_rig import __version__
    from cabs_rig.can.mf4 import defer_asammdf
    from cabs_rig.commands import COMMANDS
    from cabs_rig.commands._common import Parser, split_sets
    from cabs_rig.contract import Reason
except BaseException as _exc:  # a signal, or one wrapped by the code it cut (Interrupted.within)
    _err = Interrupted.within(_exc)
    if _err is None:
        raise
    print(f"error: {_err}", file=sys.stderr)
    raise SystemExit(_err.exit_code) from None


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="cabs-rig", description="Brake dynamometer software for the centrifugal ABS (C-ABS).")
    parser.add_argument("--version", action="version", version=f"cabs-rig {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for command in COMMANDS:
        command.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    catch_signals()
    try:
        return _main(argv)
    except Interrupted as err:  # a second signal while the first was being reported
        print(f"error: {err}", file=sys.stderr)
        return err.exit_code


def _main(argv: Sequence[str] | None) -> int:
    defer_asammdf()  # python-can without asammdf until export writes MF4 (half a second of every start)
    parser = build_parser()
    argv = split_sets(list(sys.argv[1:] if argv is None else argv))
    debug = "--debug" in argv
    try:
        args = parser.parse_args(argv)
        if not getattr(args, "command", None):
            parser.print_help()
            return int(Reason.USAGE)
        return int(args.func(args))
    except RigError as err:
        if debug:
            traceback.print_exc()  # the traceback is added; the exit code stays the error's
        print(f"error: {err}", file=sys.stderr)
        return err.exit_code
    except Interrupted as err:
        print(f"error: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return int(Reason.SIGINT)
    except BrokenPipeError:  # the reader went away (| head): not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return int(Reason.DONE)
    except SystemExit as err:  # argparse --help / --version
        return int(err.code or 0)
    except OSError as err:
        if not is_environment(err):
            return _internal(err, debug)
        if debug:
            traceback.print_exc()
        print(f"error: {EnvironmentFault.of(err, doing='cannot use')}", file=sys.stderr)
        return int(Reason.ENVIRONMENT)
    except Exception as err:  # noqa: BLE001 - the CLI owns the exit code of every failure
        cut = Interrupted.within(err)  # a signal that the code it cut wrapped (a lazy import's Enum)
        if cut is not None:
            print(f"error: {cut}", file=sys.stderr)
            return cut.exit_code
        return _internal(err, debug)


def _internal(err: Exception, debug: bool) -> int:
    if debug:
        traceback.print_exc()
    hint = "" if debug else " (run with --debug for the traceback)"
    print(f"error: internal error: {type(err).__name__}: {err}{hint}", file=sys.stderr)
    return int(Reason.INTERNAL)


if __name__ == "__main__":
    sys.exit(main())
