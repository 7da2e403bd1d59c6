"""Exceptions of cabs-rig, one base and a few categories, each with its exit code.

The command line maps an exception to its exit code (see README, "Exit codes") and prints
``error: <message>`` in one line; a traceback is shown only with ``--debug``.
"""

from __future__ import annotations

import contextlib
import errno
from collections.abc import Iterator

from cabs_rig.contract import Reason


class RigError(Exception):
    """Base of every error cabs-rig raises on purpose (exit code 9 unless a category says)."""

    exit_code: int = int(Reason.INTERNAL)


class UsageError(RigError, ValueError):
    """Bad command line, config or input file (exit code 2)."""

    exit_code = int(Reason.USAGE)


class ConfigError(UsageError):
    """A config file or ``--set`` value that is unknown, mistyped, missing or impossible.

    ``key`` is the dotted config key, ``source`` the file or ``--set`` it came from.
    """

    def __init__(self, message: str, *, key: str | None = None, source: str | None = None) -> None:
        self.key = key
        self.source = source
        self.reason = message
        prefix = "".join(f"{part}: " for part in (source, key) if part)
        super().__init__(prefix + message)


class BusOpenError(RigError):
    """A CAN interface that cannot be opened (exit code 8, a bus error): it exists as a name
    but its device, driver or channel is not there. An unknown interface name is a
    :class:`UsageError` (exit 2)."""

    exit_code = int(Reason.BUS_ERROR)


class CodecError(RigError, ValueError):
    """A value or CAN frame the codec cannot encode or decode (exit code 2: bad input).

    ``message`` is the CAN message name, ``signal`` the signal (if one), ``value`` the
    offending value (if one).
    """

    exit_code = int(Reason.USAGE)

    def __init__(self, text: str, *, message: str | None = None, signal: str | None = None,
                 value: object = None) -> None:
        self.message = message
        self.signal = signal
        self.value = value
        super().__init__(text)


class CheckFailed(RigError):
    """A check the user asked for did not pass, such as a replay divergence (exit code 1)."""

    exit_code = int(Reason.CHECK_FAILED)


#: ``errno`` values that mean "this machine's disk or permissions", not "a bug of ours"
ENVIRONMENT_ERRNOS = frozenset({errno.ENOSPC, errno.EROFS, errno.ENOENT, errno.EACCES, errno.EPERM, errno.EDQUOT,
                                errno.EIO, errno.ENOTDIR, errno.EISDIR, errno.ENAMETOOLONG, errno.EMFILE,
                                errno.ENFILE})


class EnvironmentFault(RigError):
    """An output that cannot be written because of the machine, not the input: a full disk
    (ENOSPC, EDQUOT), a read-only file system (EROFS), a folder that is not there
    (ENOENT), no permission (EACCES, EPERM), an I/O error (exit code 11). The message
    names the path and the cause."""

    exit_code = int(Reason.ENVIRONMENT)

    def __init__(self, message: str, *, path: str | None = None, errno_name: str | None = None) -> None:
        self.path = path
        self.errno_name = errno_name
        super().__init__(message)

    @classmethod
    def of(cls, err: OSError, path: object = None, doing: str = "cannot write") -> EnvironmentFault:
        """The one-line error for ``err`` on ``path`` (default the error's own file name)."""
        where = path if path is not None else err.filename
        name = errno.errorcode.get(err.errno or 0, "")
        cause = (err.strerror or str(err)) + (f" ({name})" if name else "")
        if where is None:
            return cls(f"{cause} (an output of this command)", errno_name=name)
        return cls(f"{doing} {where}: {cause}", path=str(where), errno_name=name)


def is_environment(err: BaseException) -> bool:
    """An OSError whose errno is the machine's (see :data:`ENVIRONMENT_ERRNOS`)."""
    return isinstance(err, OSError) and err.errno in ENVIRONMENT_ERRNOS


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM before a loop took the signals over (exit 130 or 143). A
    ``KeyboardInterrupt`` (so a ``BaseException``): no ``except Exception`` swallows it, and
    cleanup written for Ctrl-C runs for SIGTERM too."""

    def __init__(self, signum: int) -> None:
        import signal

        self.signum = signum
        self.exit_code = int(Reason.SIGINT if signum == signal.SIGINT else Reason.SIGTERM)
        super().__init__(f"interrupted by {signal.Signals(signum).name}")

    @staticmethod
    def within(err: BaseException) -> Interrupted | None:
        """The :class:`Interrupted` that ``err`` is, or that caused it (``__cause__`` and
        ``__context__``, followed back): a signal can arrive inside code that wraps whatever it
        raises. Python 3.11 turns an exception inside ``__set_name__``, so during the creation of
        any ``Enum`` class (an import), into ``RuntimeError("Error calling __set_name__ ...")``;
        measured: a SIGTERM in the command line's first half second gave exit 1 and a traceback."""
        seen: set[int] = set()
        cur: BaseException | None = err
        while cur is not None and id(cur) not in seen:
            if isinstance(cur, Interrupted):
                return cur
            seen.add(id(cur))
            cur = cur.__cause__ or cur.__context__
        return None


class _Gate:
    """The command line's own SIGINT/SIGTERM handler (see :func:`catch_signals`)."""

    depth = 0  # > 0: inside signals_deferred()
    noted: list[int] = []

    @classmethod
    def handler(cls, signum: int, frame: object) -> None:
        if cls.depth:
            cls.noted.append(signum)
            return
        raise Interrupted(signum)


def catch_signals() -> None:
    """From the command line's first line: SIGINT and SIGTERM raise :class:`Interrupted`
    (exit 130/143, one line, the ``finally`` blocks run: nothing left behind) instead of the
    default death. A loop installs its own (the signal commands the safe state) and puts
    these back when it ends. Only from the main thread; a handler someone else installed
    (SIGTERM not at its default) is left alone."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return
    if signal.getsignal(signal.SIGINT) in (signal.default_int_handler, _Gate.handler):
        signal.signal(signal.SIGINT, _Gate.handler)
    if signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, _Gate.handler):
        signal.signal(signal.SIGTERM, _Gate.handler)


@contextlib.contextmanager
def signals_deferred() -> Iterator[list[int]]:
    """Inside, a SIGINT/SIGTERM (of :func:`catch_signals`) is noted in the list yielded,
    not raised: for the work after a loop (closing the recording, printing the summary)
    that a late signal must not cut short."""
    _Gate.depth += 1
    start = len(_Gate.noted)
    got: list[int] = []
    try:
        yield got
    finally:
        _Gate.depth -= 1
        got.extend(_Gate.noted[start:])
        del _Gate.noted[start:]
