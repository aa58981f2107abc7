"""Compiled functions run as plain Python: the same code, by the interpreter.

A function of the step is written once, in the subset of Python that numba compiles
(``njit``). :func:`interpreted` gives the same function run by the interpreter: its own
code object, with every compiled function it calls interpreted likewise and, by name, some
replaced (the numpy backend puts its evaluation in place of the compiled one:
:data:`flexdeploy.compiled.evaluation.NUMPY_EVALUATION`). Nothing is compiled.
"""

from __future__ import annotations

from types import FunctionType

from numba.core.registry import CPUDispatcher


def interpreted(kernel: CPUDispatcher, replace: dict | None = None) -> FunctionType:
    """``kernel`` (an ``njit`` function) as plain Python: ``kernel.py_func``'s code with its
    global names that are compiled functions bound to their interpreted versions, and the
    names in ``replace`` bound to its values."""
    replace = replace or {}
    f = kernel.py_func
    scope = dict(f.__globals__)
    for name in f.__code__.co_names:
        if name in replace:
            scope[name] = replace[name]
        elif isinstance(scope.get(name), CPUDispatcher):
            scope[name] = interpreted(scope[name], replace)
    return FunctionType(f.__code__, scope, f.__name__, f.__defaults__, f.__closure__)
