"""The one private numba feature the compiled step uses, and its public fallback.

Kernels that allocate nothing are compiled without numba's reference counting, numba's
private but long-standing ``_nrt=False`` target option (:data:`NO_REFCOUNT`): every array
they touch belongs to a caller that holds it, and the incref/decref pairs numba's pruner
leaves would cost about 0.9 us per call of the assembly. The whole compiled step runs so
(:func:`.loop.advance` and everything it calls). A kernel compiled so cannot allocate
(numba refuses to compile it). What it is worth is measured in docs/performance.md
("Private numba internals").

The fallback: with ``FLEXDEPLOY_PLAIN_NUMBA=1`` in the environment (read at import), or a
numba without the option, the kernels compile with plain ``njit``; the numbers are the
same (``tests/test_plain_numba.py`` runs both). numba's cache does not key on compile
options, so the fallback needs a ``NUMBA_CACHE_DIR`` of its own.
"""

from __future__ import annotations

import os

from numba.core.cpu import CPUTargetOptions

#: ``FLEXDEPLOY_PLAIN_NUMBA=1``: compile with public numba features only.
PLAIN = os.environ.get("FLEXDEPLOY_PLAIN_NUMBA", "") not in ("", "0")
if PLAIN and not os.environ.get("NUMBA_CACHE_DIR"):
    raise RuntimeError("FLEXDEPLOY_PLAIN_NUMBA=1 needs NUMBA_CACHE_DIR set to a directory of its own: numba's "
                       "cache does not tell code compiled with and without the private options apart")

#: The target options of the allocation-free kernels: ``njit(cache=True, **NO_REFCOUNT)``.
NO_REFCOUNT = {"_nrt": False} if hasattr(CPUTargetOptions, "_nrt") and not PLAIN else {}
