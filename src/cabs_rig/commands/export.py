"""``cabs-rig export``: the raw frames as a CAN log, or the decoded signals as CSV."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from cabs_rig.commands._common import described, warn
from cabs_rig.logtools import EXPORT_FORMATS


def add_parser(sub: Any) -> None:
    p = sub.add_parser("export", **described(
        "the raw frames as a CAN log (asc, blf, log, csv, trc, mf4), or the decoded signals as CSV or MF4",
        "The recorded frames of both directions, in time order, through python-can's own log writers "
        "(asc, blf, log, csv, trc, and mf4: ASAM MDF 4 bus logging with the DBC attached, through asammdf), "
        "or the decoded signals: one row per frame (CSV), or one MDF 4 channel group per message with units "
        "(OUT.mf4). An MF4 file starts at the recording's start. An existing file is not overwritten "
        "without --overwrite.",
        ["cabs-rig export run.mcap -o run.blf", "cabs-rig export run.mcap --format mf4 -o logs/run.mf4",
         "cabs-rig export run.mcap --signals run-signals.csv", "cabs-rig export run.mcap --signals signals.mf4"]))
    p.add_argument("file", metavar="LOG.mcap", help="a cabs-rig recording")
    p.add_argument("--format", choices=EXPORT_FORMATS, default=None,
                   help="log format (default: from the -o suffix)")
    p.add_argument("-o", "--output", metavar="OUT", help="the CAN log (its folder is made)")
    p.add_argument("--signals", metavar="OUT.csv|OUT.mf4",
                   help="write the decoded signals: one row per frame (CSV), or MDF 4 channel groups (.mf4)")
    p.add_argument("--overwrite", action="store_true", help="replace existing output files")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """``cabs-rig export FILE (--format F -o OUT | --signals OUT.csv)``."""
    from cabs_rig.errors import UsageError
    from cabs_rig.logtools.export import export_frames, export_signals, export_signals_mf4, format_of
    from cabs_rig.logtools.source import open_log

    if not args.output and not args.signals:
        raise UsageError("export: give -o OUT (with --format, or a .asc/.blf/.log/.csv/.trc/.mf4 name) "
                         "or --signals OUT.csv|OUT.mf4")
    if args.format and not args.output:
        raise UsageError("export: --format needs -o OUT")
    fmt = format_of(args.format, args.output) if args.output else None
    from cabs_rig.outputs import check_free, make_parent

    for out in (args.output, args.signals):
        if out:
            check_free(Path(out), args.overwrite, "output")
            make_parent(Path(out))
    log = open_log(args.file)
    done = []
    if args.output:
        assert fmt is not None
        r = export_frames(log, args.output, fmt)
        done.append(f"wrote {r['frames']} frames (tx {r['tx']}, rx {r['rx']}) to {r['path']} ({fmt}"
                    + ("" if r["keeps_direction"] else ", no direction in this format") + ")")
    if args.signals and Path(args.signals).suffix.lower() == ".mf4":
        r = export_signals_mf4(log, args.signals)
        done.append(f"wrote {r['rows']} signal samples in {r['groups']} MDF 4 channel groups to {r['path']}")
    elif args.signals:
        r = export_signals(log, args.signals)
        done.append(f"wrote {r['rows']} signal rows ({r['columns']} columns) to {r['path']}")
    warn(log.warnings)
    print("\n".join(done))
    return 0
