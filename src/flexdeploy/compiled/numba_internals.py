"""The private numba features flexdeploy uses, and their public fallback.

Kernels that allocate nothing are compiled without numba's reference counting, numba's
private but long-standing ``_nrt=False`` target option (:data:`NO_REFCOUNT`): every array
they touch belongs to a caller that holds it, and the incref/decref pairs numba's pruner
leaves cost more than the rigid model's whole assembly (docs/performance.md, "Measurements
behind the code"). The whole compiled step runs so
(:func:`.loop.advance` and everything it calls). A kernel compiled so cannot allocate
(numba refuses to compile it). What it is worth is measured in docs/performance.md
("Private numba internals").

The kernels Python calls load their cached code without numba's refresh of its typing and
target registries (:func:`load_quickly`): numba runs that refresh before loading any cached
function, and it imports and registers numba's whole library of implementations (among
them ``numba.np.arraymath``, which imports ``scipy.linalg``): most of the time a process
spent loading its kernels (docs/performance.md, "Process start"). Loading
cached code needs none of it but the addresses of the C functions of numba's runtime (NRT),
which are given to the JIT instead (numba's own initialization of the runtime also compiles
the runtime's LLVM module, which loaded code carries a copy of); numba still refreshes,
and initializes the runtime in full, before it compiles anything. The kernels' code calls no
numpy function whose numba implementation lives in ``numba.np.arraymath`` (``np.any``,
``np.dot``, ...), and the kernels a run loads allocate nothing: loading code that calls such
a function imports that module, and ``scipy.linalg`` with it, all the same, and loading code
that allocates imports ``numba.np.arrayobj``.

The fallback: with ``FLEXDEPLOY_PLAIN_NUMBA=1`` in the environment (read at import), or a
numba without these internals, the kernels compile with plain ``njit`` and load as numba
loads them; the numbers are the same (``tests/test_plain_numba.py`` runs both). numba's
cache does not key on compile options, so the fallback needs a ``NUMBA_CACHE_DIR`` of its
own.
"""

from __future__ import annotations

import os

import llvmlite.binding as ll
from numba.core import config
from numba.core.caching import FunctionCache
from numba.core.cpu import CPUTargetOptions
from numba.core.runtime import _nrt_python

#: ``FLEXDEPLOY_PLAIN_NUMBA=1``: compile with public numba features only.
PLAIN = os.environ.get("FLEXDEPLOY_PLAIN_NUMBA", "") not in ("", "0")
if PLAIN and not os.environ.get("NUMBA_CACHE_DIR"):
    raise RuntimeError("FLEXDEPLOY_PLAIN_NUMBA=1 needs NUMBA_CACHE_DIR set to a directory of its own: numba's "
                       "cache does not tell code compiled with and without the private options apart")

#: The target options of the allocation-free kernels: ``njit(cache=True, **NO_REFCOUNT)``.
NO_REFCOUNT = {"_nrt": False} if hasattr(CPUTargetOptions, "_nrt") and not PLAIN else {}


#: Whether :func:`load_quickly` takes effect (numba has the private methods it relies on).
QUICK_LOAD = not PLAIN and hasattr(_nrt_python, "c_helpers") and all(
    hasattr(FunctionCache, name) for name in ("_load_overload", "_guard_against_spurious_io_errors"))


class _QuickLoadCache(FunctionCache):
    """numba's cache of one function, loading without the refresh of numba's registries."""

    def load_overload(self, sig, target_context):
        _runtime_symbols()  # what loaded code needs of the refresh: the runtime's (NRT's) C functions
        with self._guard_against_spurious_io_errors():
            return self._load_overload(sig, target_context)


def _runtime_symbols() -> None:
    """The addresses of numba's runtime (NRT) C functions given to the JIT's linker: the first
    half of numba's ``rtsys.initialize``. The second half compiles NRT's own LLVM module
    (atomic reference counts), which compiled code links a copy of: code loaded from
    the cache carries it, and numba initializes the runtime in full before it compiles.
    ``NUMBA_NRT_STATS=1`` switches the runtime's allocation counts on, as numba's does."""
    if config.NRT_STATS:
        _nrt_python.memsys_enable_stats()
    for name, address in _nrt_python.c_helpers.items():
        ll.add_symbol(name if name.startswith("_") else "NRT_" + name, address)


def load_quickly(*dispatchers) -> None:
    """Let the ``cache=True`` kernels ``dispatchers`` (those Python calls) load their cached
    code without numba's refresh of its registries (the module docstring)."""
    if QUICK_LOAD:
        for d in dispatchers:
            d._cache = _QuickLoadCache(d.py_func)
