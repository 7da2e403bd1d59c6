"""One place that decides how the model is compiled.

numba caches a compiled function next to its own source and checks only that file's
timestamp, so a change in a function it calls (another module) would leave a stale
cache. The cache therefore lives in a folder named after a hash of every compiled
source of cabs-rig: any edit there compiles afresh. ``NUMBA_CACHE_DIR`` overrides it.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from numba import config as _config
from numba import njit as _njit

_PKG = Path(__file__).resolve().parent.parent


def _source_hash() -> str:
    h = hashlib.sha256()
    for path in sorted([*(_PKG / "model").glob("*.py"), _PKG / "simkernel.py", _PKG / "readout.py"]):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


if not os.environ.get("NUMBA_CACHE_DIR"):
    _base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    _config.CACHE_DIR = str(_base / "cabs-rig" / f"numba-{_source_hash()}")


def njit(fn):
    """Compile a model function: no Python objects, cached, IEEE semantics kept (no
    fastmath) so results are bit-repeatable, the GIL released."""
    return _njit(cache=True, nogil=True)(fn)


def njit_parallel(fn):
    """As :func:`njit`, with ``prange`` loops spread over the cores."""
    return _njit(cache=True, nogil=True, parallel=True)(fn)
