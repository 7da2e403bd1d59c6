"""python-can's MF4 support, with asammdf imported only when a command writes MF4.

``import can`` imports ``can.io.mf4``, which imports asammdf, and asammdf pandas, whenever
asammdf is installed (the ``mf4`` and ``test`` extras): 0.57 s of CPU at every start of a
command that opens a bus, where python-can without it takes 0.09 s (this machine). Only
``export --format mf4`` needs it. :func:`defer_asammdf` (called by the command line, before
anything imports python-can; never on ``import cabs_rig``, so a library user's python-can is
untouched) makes ``can.io.mf4`` load as if asammdf were missing; :func:`mf4_module` then
loads it again with asammdf, the first time MF4 is written. Public importlib only: a
finder that wraps ``can.io.mf4``'s own loader.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
from collections.abc import Sequence
from types import ModuleType
from typing import Any

_NAME = "can.io.mf4"
_wanted = False


class _Loader(importlib.abc.Loader):
    """``can.io.mf4``'s loader, run with ``import asammdf`` failing (its ``except
    ImportError`` then leaves MF4 off, as python-can does without asammdf)."""

    def __init__(self, real: Any) -> None:
        self.real = real

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType | None:
        made: ModuleType | None = self.real.create_module(spec)
        return made

    def exec_module(self, module: ModuleType) -> None:
        if "asammdf" in sys.modules:  # already imported (and paid for): nothing to save
            self.real.exec_module(module)
            return
        sys.modules["asammdf"] = None  # type: ignore[assignment]  # "import asammdf" raises ImportError
        try:
            self.real.exec_module(module)
        finally:
            del sys.modules["asammdf"]


class _Finder(importlib.abc.MetaPathFinder):
    def find_spec(self, name: str, path: Sequence[str] | None, target: ModuleType | None = None
                  ) -> importlib.machinery.ModuleSpec | None:
        if name != _NAME or _wanted:
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is None or spec.loader is None:
            return None
        spec.loader = _Loader(spec.loader)
        return spec


def defer_asammdf() -> None:
    """From now on in this process, python-can loads without asammdf (module docstring).
    Does nothing once python-can's MF4 module is loaded."""
    if _NAME in sys.modules or any(isinstance(f, _Finder) for f in sys.meta_path):
        return
    sys.meta_path.insert(0, _Finder())


def mf4_module() -> ModuleType:
    """``can.io.mf4`` with asammdf (loaded again if it was loaded without: see
    :func:`defer_asammdf`). Raises ImportError if python-can cannot load."""
    global _wanted
    _wanted = True
    mod = importlib.import_module(_NAME)
    if getattr(mod, "asammdf", None) is None:
        mod = importlib.reload(mod)
    return mod
