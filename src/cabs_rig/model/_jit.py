"""One place that decides how the model is compiled."""

from numba import njit as _njit

#: Compile a model function: no Python objects, cached on disk next to the module,
#: IEEE semantics kept (no fastmath) so results are bit-repeatable.
def njit(fn):
    return _njit(cache=True, nogil=True)(fn)
