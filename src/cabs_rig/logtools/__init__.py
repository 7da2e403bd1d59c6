"""Tools on recordings: what one holds (:mod:`.summary`, for ``info`` and ``runs``), its page
of plots (:mod:`.plot`), its frames as CAN logs (:mod:`.export`), its frames back on a bus
(:mod:`.player`, for ``replay --bus``), the host re-run from it (:mod:`.replay`), all reading
through :mod:`.source`.

A file that can be read in part (truncated, an attachment missing or damaged) gives a
partial result and one warning per thing missing; damage raises
:class:`~cabs_rig.recording.reader.RecordingError` (one line, exit 2).

May import :mod:`cabs_rig.recording`, :mod:`cabs_rig.can`, :mod:`cabs_rig.config`,
:mod:`cabs_rig.contract`, :mod:`cabs_rig.errors`, :mod:`cabs_rig.outputs` and
:mod:`cabs_rig.model.lock` (the lock rule, without numba); replay and the what-if also the
host model and the simulator.
"""

from __future__ import annotations

import argparse
from typing import Any

__all__ = ["DEFAULT_IGNORE_GAP_S", "EXPORT_FORMATS", "add_playback_arguments", "playback"]

# This module is imported whenever the CLI builds its parser: it imports nothing heavy
# (mcap, python-can, numpy, matplotlib are imported by the modules that use them).

#: gap between frames with --ignore-timestamps when --gap is not given (python-can's default)
DEFAULT_IGNORE_GAP_S = 0.0001
#: ``export --format`` names (the writers are in :data:`.export.FORMATS`)
EXPORT_FORMATS = ("asc", "blf", "csv", "log", "trc", "mf4")


def add_playback_arguments(parser: argparse.ArgumentParser, *, bus_arguments: bool = False) -> None:
    """Add the playback options (``--direction``, ``--rate``, ``--ignore-timestamps``,
    ``--gap``, ``--skip``, ``--loop``, ``--filter``, ``--raw``, ``--arm``); with
    ``bus_arguments`` also :func:`~cabs_rig.can.bus.add_bus_arguments`' ``-i/-c/-b``."""
    if bus_arguments:
        from cabs_rig.can.bus import add_bus_arguments

        add_bus_arguments(parser)
    g = parser.add_argument_group("bus playback")
    g.add_argument("--direction", choices=("tx", "rx"), default="tx",
                   help="which frames: tx, the host's commands (default), or rx, the rig's replies")
    g.add_argument("--rate", type=float, default=1.0, metavar="X",
                   help="play X times as fast (default 1)")
    g.add_argument("--ignore-timestamps", action="store_true",
                   help=f"ignore the recorded timing: one frame every --gap (default {DEFAULT_IGNORE_GAP_S:g} s)")
    g.add_argument("--gap", type=float, default=None, metavar="SECONDS",
                   help="at least this long between frames")
    g.add_argument("--skip", type=float, default=None, metavar="SECONDS",
                   help="at most this long between frames (longer pauses are shortened)")
    g.add_argument("--loop", type=int, default=1, metavar="N", help="play the frames N times (default 1)")
    g.add_argument("--filter", dest="filters", action="append", default=[], metavar="ID[:MASK]",
                   help="play only frames with (id & MASK) == (ID & MASK), hex (MASK default: all bits), "
                        "or a DBC message name; repeatable (any one passes)")
    g.add_argument("--raw", action="store_true",
                   help="send the recorded bytes (default: fresh E2E counters and CRCs)")
    g.add_argument("--arm", action="store_true",
                   help="required for any interface other than virtual: frames played to the rig move it")


def playback(path: str, args: Any, **kwargs: Any) -> dict[str, Any]:
    """Play a recording's frames onto a bus: :func:`.player.playback` (see there)."""
    from .player import playback as _playback

    return _playback(path, args, **kwargs)
