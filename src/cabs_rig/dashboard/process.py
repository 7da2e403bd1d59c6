"""The dashboard server as a process beside the loop (``run``/``campaign --dashboard``).

:class:`Dashboard` starts :mod:`cabs_rig.dashboard.server` in its own process (its own
process group, normal scheduling, off the loop's CPUs, niced: :mod:`cabs_rig.children`),
waits until it listens, and gives the recording's writer a sink that feeds the server's
socket (:attr:`Dashboard.feed`, a :func:`~cabs_rig.dashboard.feed.feed_spec`; the socket in
a private folder). The loop itself never talks to it. :meth:`Dashboard.close` lets the last
update reach the browsers, then stops the server and returns its counts. A dashboard
dropped without :meth:`~Dashboard.close` (or open at interpreter exit) does not leave its
server behind: a :func:`weakref.finalize` stops it and removes the folder.
"""

from __future__ import annotations

import contextlib
import functools
import json
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import weakref
from pathlib import Path
from typing import IO, Any

from cabs_rig.children import Child, finalize, read_line, spawn
from cabs_rig.dashboard.feed import feed_spec
from cabs_rig.dashboard.server import (
    BROADCAST_INTERVAL_S,
    CAMPAIGN_POLL_S,
    canonical_host,
    is_all_addresses,
    is_loopback,
    parse_bind,
)
from cabs_rig.errors import UsageError

__all__ = ["START_TIMEOUT_S", "Dashboard", "exposure_warning"]

START_TIMEOUT_S = 300.0  # an emulated VM imports aiohttp 30 times slower
STOP_TIMEOUT_S = 10.0


def exposure_warning(host: str, port: int) -> str | None:
    """The warning for a server bound beyond this machine (``None`` on loopback)."""
    try:
        address = canonical_host(host)  # addresses compared as addresses: 0, 0.0.0.0, ::, 127.1
    except ValueError:
        address = host
    if is_loopback(address):
        return None
    if is_all_addresses(address):
        who, shown = "anyone on every network this machine is on (all addresses)", f"{address} (all addresses)"
    else:
        who, shown = f"anyone who can reach {address}", address
    return (f"warning: the dashboard on {shown}:{port} can be seen by {who}: it has no login and shows the rig "
            f"live (it takes no commands). Bind 127.0.0.1 (the default) and use an SSH tunnel to watch from "
            f"elsewhere.")


class Dashboard:
    """One dashboard server process. ``spec`` is ``[HOST:]PORT``; ``campaign`` a
    ``campaign.json`` whose progress the page shows. Raises :class:`UsageError` for a bad
    spec, and from :meth:`start` when the server cannot listen (e.g. the port is taken)."""

    def __init__(self, spec: str, *, campaign: Path | None = None, status: IO[str] | None = None) -> None:
        try:
            self.host, self.port = parse_bind(spec)
        except ValueError as err:
            raise UsageError(f"--dashboard {err}") from err
        self.campaign = campaign
        self.status = status if status is not None else sys.stderr
        self.url: str | None = None
        #: the server's feed socket, and the sink spec (its text) a Recorder takes as ``feed=``
        self.feed_socket: str | None = None
        self.feed: str | None = None
        self.stats: dict[str, Any] | None = None
        #: when the page began to be held (``--dashboard-hold``): the linger counts from then
        self.held_since: float | None = None
        self._dir: str | None = None
        self._proc: subprocess.Popen[bytes] | None = None
        self._finalizer: weakref.finalize[Any, Any] | None = None

    def start(self) -> Dashboard:
        warning = exposure_warning(self.host, self.port)
        if warning:
            print(warning, file=self.status, flush=True)
        self._dir = tempfile.mkdtemp(prefix="cabs-rig-dashboard-")  # mode 0700: only this user can feed it
        self.feed_socket = str(Path(self._dir) / "feed.sock")
        self.feed = str(feed_spec(self.feed_socket))
        bind = f"[{self.host}]:{self.port}" if ":" in self.host else f"{self.host}:{self.port}"
        args = ["--bind", bind, "--feed", self.feed_socket, "--ignore-sigint"]
        if self.campaign is not None:
            args += ["--campaign", str(self.campaign)]
        try:
            self._proc = spawn("cabs_rig.dashboard.server", args, stdin=subprocess.DEVNULL)
        except OSError as err:
            self._cleanup()
            raise UsageError(f"cannot start the dashboard: {err}") from err
        self._finalizer = finalize(self, Child(self._proc, grace_s=STOP_TIMEOUT_S, terminate_first=True,
                                               cleanup=functools.partial(shutil.rmtree, self._dir, True)))
        assert self._proc.stdout is not None
        line = read_line(self._proc.stdout.fileno(), START_TIMEOUT_S)
        if not line.startswith(b"{"):
            self.close()
            text = line.decode(errors="replace").removeprefix("error: ")
            raise UsageError(text or f"the dashboard did not start (exit code {self._proc.returncode})")
        info = json.loads(line)
        self.url, self.port = info["url"], int(info["port"])
        print(f"dashboard: {self.url} (watch-only)", file=self.status, flush=True)
        return self

    @property
    def pid(self) -> int | None:
        return self._proc.pid if self._proc is not None else None

    def close(self, linger_s: float = 3 * BROADCAST_INTERVAL_S) -> dict[str, Any] | None:
        """Let the last update go out (``linger_s``; with a campaign, two of its polls; a page
        held since :attr:`held_since` has had that long already), stop the server, return its
        counts."""
        proc = self._proc
        if proc is not None and proc.poll() is None:
            linger = max(0.0, linger_s, 2 * CAMPAIGN_POLL_S if self.campaign is not None else 0.0)
            if self.held_since is not None:
                linger -= time.monotonic() - self.held_since
            time.sleep(max(0.0, linger))
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.SIGTERM)
            try:
                out, _ = proc.communicate(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                out, _ = proc.communicate()
            for line in reversed((out or b"").splitlines()):
                with contextlib.suppress(ValueError):
                    got = json.loads(line)
                    if isinstance(got, dict) and "stats" in got:
                        self.stats = got["stats"]
                        break
        elif proc is not None and proc.stdout is not None:
            proc.stdout.close()
            proc.wait()
        self._cleanup()
        if self._finalizer is not None:
            self._finalizer.detach()
        return self.stats

    def _cleanup(self) -> None:
        if self._dir is not None:
            shutil.rmtree(self._dir, ignore_errors=True)
            self._dir = None

    def __enter__(self) -> Dashboard:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()
