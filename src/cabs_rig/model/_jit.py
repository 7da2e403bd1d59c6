"""One place that decides how the model is compiled.

numba caches a compiled function next to its own source and checks only that file's
timestamp, so a change in a function it calls (another module) would leave a stale
cache. The cache therefore lives in a folder named after a hash of every compiled
source of cabs-rig: every module of this package (all compiled code lives here, the stop
kernels and the readout included) and :mod:`cabs_rig.contract`, whose constants the
compiled code reads as globals. Any edit there compiles afresh. ``NUMBA_CACHE_DIR``
overrides it.

Where that folder cannot be written (a read-only home and install: a container started
``--read-only``, a systemd service with ``ProtectHome=read-only``, a VM that mounts the
disk read-only), the model is compiled without a cache, with one warning line: every
start then compiles (a few seconds). Never a shared, predictable folder under ``/tmp``:
numba loads its cache files as code, so another user could plant one there.

numba itself is imported only when compiled code is first needed (its import and its
first cache load cost about a second): :func:`njit` returns a :class:`Jitted`, the plain
function until then. The first call of a compiled entry point (a stop, a batch, a rig
cycle) imports numba, makes every model function's dispatcher and puts them in the model
modules' globals, so compiled code calls compiled code. The host's own small functions
(``host=True``: the readout, the lever controller, the vehicle step, the profiles) stay
plain Python functions for whoever imported them (the host loop is Python by design;
``replay`` and the log tools re-run it without numba); the model's compiled code calls
their compiled twins (``fn.dispatcher``). Plain and compiled give the same bits (IEEE
arithmetic, no fastmath, the same libm; ``tests/model/test_jit.py`` checks).
"""

from __future__ import annotations

import functools
import hashlib
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, overload

_MODEL = Path(__file__).resolve().parent


def compiled_sources() -> list[Path]:
    """The files whose content the compiled code depends on (see the module docstring)."""
    return sorted([*_MODEL.glob("*.py"), _MODEL.parent / "contract.py"])


def _source_hash() -> str:
    h = hashlib.sha256()
    for path in compiled_sources():
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    """The folder numba's cache goes to (``NUMBA_CACHE_DIR``, or the per-source-hash one)."""
    given = os.environ.get("NUMBA_CACHE_DIR")
    if given:
        return Path(given)
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "cabs-rig" / f"numba-{SOURCE_HASH}"


def writable(folder: Path) -> tuple[bool, str]:
    """Can files be made in ``folder`` (made if missing)? ``(True, "")`` or ``(False, why)``.

    Tried for real (a file created and removed): a read-only file system refuses even root.
    """
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=".probe-", dir=folder)
        os.close(fd)
        os.unlink(name)
    except OSError as err:
        return False, err.strerror or str(err)
    return True, ""


SOURCE_HASH = _source_hash()
CACHE_DIR = cache_dir()
CACHE_WRITABLE, CACHE_PROBLEM = writable(CACHE_DIR)

#: Every model function, in the order made; and numba's dispatchers once compiled code is needed.
_ALL: list[Jitted] = []
#: Model modules that stay plain Python whatever is compiled (the log tools' lock rule).
_PLAIN = frozenset({"cabs_rig.model.lock"})
#: The host's functions (plain, see the module docstring), by id.
_HOST: dict[int, Callable[..., Any]] = {}
_COMPILED = False


def _python_prange(*args: int) -> range:
    """``range`` in Python; numba's ``prange`` in compiled code (put in place by :func:`compile_model`)."""
    return range(*args)


prange: Any = _python_prange


def _options(parallel: bool) -> dict[str, Any]:
    """No Python objects, cached (when the cache folder can be written), IEEE semantics kept
    (no fastmath) so results are bit-repeatable, the GIL released. ``error_model="numpy"``:
    no zero test before each division (the config keeps every divisor positive; a zero
    would give inf or NaN, as in numpy, instead of raising)."""
    return {"cache": CACHE_WRITABLE, "nogil": True, "error_model": "numpy", **({"parallel": True} if parallel else {})}


class Jitted:
    """A model function, compiled when first called (module docstring); ``py_func`` is the
    plain function."""

    def __init__(self, fn: Callable[..., Any], parallel: bool) -> None:
        self.py_func = fn
        self.parallel = parallel
        self.dispatcher: Any = None
        functools.update_wrapper(self, fn)

    def __call__(self, *args: Any) -> Any:
        if self.dispatcher is None:
            compile_model()
        return self.dispatcher(*args)

    def __getattr__(self, name: str) -> Any:
        """numba's own public attributes (``signatures``, ``inspect_types``, ...), compiling
        first. A private name is not looked up in numba (``dispatcher`` has them): a probe
        such as pytest's ``_mock_name``, made of every object a test module imports, compiled
        the whole model and imported numba (0.8 s) while collecting."""
        if name.startswith("_"):
            raise AttributeError(name)
        compile_model()
        return getattr(self.__dict__["dispatcher"], name)


def compile_model() -> None:
    """Import numba, make every model function's dispatcher and put it (and numba's
    ``prange``) in the model modules' globals; later model functions are compiled as they
    are defined. Once per process."""
    global _COMPILED, prange
    if _COMPILED:
        return
    import numba
    from numba import config as _config

    if CACHE_WRITABLE:
        setattr(_config, "CACHE_DIR", str(CACHE_DIR))  # noqa: B010 - numba.config has no attribute stubs
        _use_model_locator(_config)
    else:
        print(f"warning: numba cache folder {CACHE_DIR} is not writable ({CACHE_PROBLEM}): compiling the model "
              f"without a cache (each start takes a few seconds longer; set NUMBA_CACHE_DIR to a writable folder)",
              file=sys.stderr)
    for j in _ALL:
        j.dispatcher = numba.njit(**_options(j.parallel))(j.py_func)
    for fn in _HOST.values():
        fn.dispatcher = numba.njit(**_options(False))(fn)  # type: ignore[attr-defined]
    placeholder = prange
    prange = numba.prange
    for name, mod in list(sys.modules.items()):
        if mod is None or not (name == "cabs_rig.model" or name.startswith("cabs_rig.model.")) or name in _PLAIN:
            continue
        for key, value in list(vars(mod).items()):
            compiled = isinstance(value, Jitted) or _HOST.get(id(value)) is value
            if compiled and getattr(value, "dispatcher", None) is not None:
                setattr(mod, key, getattr(value, "dispatcher"))  # noqa: B009 - Any-typed on purpose
            elif value is placeholder:
                setattr(mod, key, numba.prange)
    _COMPILED = True


def _use_model_locator(numba_config: Any) -> None:
    """The model's functions cached in ``CACHE_DIR/model``, whatever folder the package was
    installed in, with the hash of every compiled source as their stamp (numba's own locator
    names the cache after the source's absolute folder: every new clone, virtual environment
    or reinstall of the same code compiled the model afresh: ``sim``, ``sweep`` and ``run`` from
    an empty cache took 6.8, 2.6 and 3.7 s of CPU here, against 1.0, 1.0 and 2.0 s). numba 0.68's
    ``CACHE_LOCATOR_CLASSES`` names the locators, tried in order: ours (the model's files
    only), then numba's own, as numba orders them, for every other function. With a numba
    without that setting, or a ``NUMBA_CACHE_LOCATOR_CLASSES`` of the user's, nothing changes."""
    from numba.core import caching

    impl = getattr(caching, "CacheImpl", None)
    if impl is None or not hasattr(numba_config, "CACHE_LOCATOR_CLASSES") or numba_config.CACHE_LOCATOR_CLASSES:
        return  # an older numba, or the user's own NUMBA_CACHE_LOCATOR_CLASSES: theirs

    class ModelLocator(caching._CacheLocator):
        def __init__(self, py_func: Any, py_file: str) -> None:
            self._lineno = py_func.__code__.co_firstlineno
            self._cache_path = str(CACHE_DIR / "model")

        def get_cache_path(self) -> str:
            return self._cache_path

        def get_source_stamp(self) -> str:
            return SOURCE_HASH  # the folder is named after it too; a stamp as strict, without a path

        def get_disambiguator(self) -> str:
            return str(self._lineno)

        @classmethod
        def from_function(cls, py_func: Any, py_file: str) -> ModelLocator | None:
            path = Path(py_file).resolve()
            if path.parent != _MODEL or path not in compiled_sources():
                return None
            self = cls(py_func, py_file)
            try:
                self.ensure_cache_path()  # type: ignore[no-untyped-call]
            except OSError:
                return None
            return self

    globals()["ModelLocator"] = ModelLocator  # numba imports it by name
    theirs = [c.__name__ for c in impl._locator_classes]
    setattr(numba_config, "CACHE_LOCATOR_CLASSES",  # noqa: B010 - as CACHE_DIR above
            ",".join([f"{__name__}.ModelLocator", *theirs]))


def _make(fn: Callable[..., Any], parallel: bool, host: bool) -> Any:
    if _COMPILED:
        import numba

        return numba.njit(**_options(parallel))(fn)
    if host:
        fn.py_func = fn  # type: ignore[attr-defined]  # as a dispatcher has
        fn.dispatcher = None  # type: ignore[attr-defined]
        _HOST[id(fn)] = fn
        return fn
    j = Jitted(fn, parallel)
    _ALL.append(j)
    return j


@overload
def njit(fn: Callable[..., Any], *, host: bool = False) -> Any: ...


@overload
def njit(fn: None = None, *, host: bool = False) -> Callable[[Callable[..., Any]], Any]: ...


def njit(fn: Callable[..., Any] | None = None, *, host: bool = False) -> Any:
    """Compile a model function (see :func:`_options`); ``host=True``: one the host also
    calls from Python, plain until the model is compiled (module docstring)."""
    if fn is None:
        return lambda f: _make(f, False, host)
    return _make(fn, False, host)


def njit_parallel(fn: Callable[..., Any]) -> Any:
    """As :func:`njit`, with ``prange`` loops spread over the cores."""
    return _make(fn, True, False)
