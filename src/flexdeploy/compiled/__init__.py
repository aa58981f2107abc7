"""The compiled (numba) step: the residual, the Newton matrix, its solve, a whole Newton step
and the steps of a run between events in one call.

The same equations as the numpy path of :class:`flexdeploy.chain.Chain` (``backend="numpy"``),
written point by point so that the sparsity of the kinematics is used instead of dense
products. The Newton step and the loop (``newton``, ``loop``) are the stepping code of both
backends: they reach the model only through ``evaluation``, and the numpy backend runs their
code interpreted (:func:`flexdeploy.interpreted.interpreted`). One concept per module,
callees before callers::

    layout            constant arrays of a chain (Layout), work arrays (Scratch), the
                      arrowhead order of the free coordinates (Arrow), set-up in Python
    link_terms        one link's sums: inertia from per-link invariants, geometric terms,
                      joints and elastic forces, the frame recursion to the next root
    elastic_products  M_E, G_E, K, C times a vector, by diagonals
    assembly          residual and Newton matrix of all coordinates (assemble)
    dense_lu          LU with partial pivoting
    numba_internals   the one private numba feature the step uses, and its fallback
    arrowhead         banded interior blocks + dense border: gather, factor, solve
    lowrank           the arrowhead with each link's couplings kept as rank-3 factors
    free_system       the Newton system of the free coordinates: factor
                      (arrowhead, low-rank or dense fallback), solve
    evaluation        what the step asks of the model, compiled and in numpy
    newton            one Newton step (predictor, matrix policy; the update formulas of
                      flexdeploy.integrate.newmark)
    events            a lock crossing within a step, and the location's next trial
    loop              the steps of a run between events (advance) and its Python driver
                      (Stepper)
    outputs           energies, tip positions and deflections, strain of output rows

Contract of every compiled function: arrays are C-contiguous float64 (int64 for indices),
owned by the caller; functions compiled without reference counting
(:data:`numba_internals.NO_REFCOUNT`) allocate nothing. Padded index rows (``-1`` = unused,
always at the end of a row) are skipped with ``continue``, never left with ``break``: a
``break`` in a loop of a numba-inlined helper keeps an NRT incref/decref pair per array
argument in every call (measured by ``python benchmarks/profile_step.py --refcount``;
docs/performance.md, "Measurements behind the code").

numba checks a cached function against its own source file only, and a caller's cached code
embeds its callees' from other files here: after an edit of one file of this package (a
working tree, an editable install) the cached code of its callers is stale until their files
change too. The tests and benchmarks use a cache directory keyed by all of these sources
(``testkit.use_source_keyed_numba_cache``); docs/performance.md ("Known limits") says what to
do elsewhere.
"""

from __future__ import annotations


def cache_is_warm(kernel=None) -> bool:
    """Whether numba's cache holds ``kernel`` (a compiled function of this package; default
    the compiled loop :func:`.loop.advance`, which embeds the step's kernels), in the
    directory numba itself uses for it (``NUMBA_CACHE_DIR`` if set, else ``__pycache__``
    beside the module if writable, else the user-wide cache: numba's cache locator, as the
    dispatcher's own ``FunctionCache`` finds it); False means the next run compiles the
    kernels (about 2 minutes, once per installation)."""
    import glob
    import os

    from numba.core.caching import FunctionCache

    if kernel is None:
        from .loop import advance as kernel
    f = kernel.py_func
    index = f"{f.__module__.rsplit('.', 1)[-1]}.{f.__qualname__}-{f.__code__.co_firstlineno}.py*.nbi"
    return bool(glob.glob(os.path.join(glob.escape(FunctionCache(f).cache_path), index)))
