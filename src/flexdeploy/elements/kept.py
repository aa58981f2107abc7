"""The discretized links of a process, kept for the next model that has the same links.

:func:`link_fe` is :func:`~flexdeploy.elements.beam.discretize`, followed with ``n_modes``
by :func:`~flexdeploy.elements.reduction.modal_reduction`, remembered for the last
:data:`KEPT` distinct ``(link, theory, mesh, n_modes)``. The model's dataclasses are frozen
and compare by value, so the cases of a sweep that vary only the joints (a Monte Carlo over
hinge tolerances) build their links' matrices and modes once per process instead of once
per case. The arrays of a kept :class:`~flexdeploy.elements.beam.LinkFE` are read-only:
every chain made from it shares them, and none may change them.
"""

from __future__ import annotations

import dataclasses
from functools import lru_cache

import numpy as np

from ..model import Link, Mesh
from .beam import LinkFE, discretize
from .reduction import modal_reduction

KEPT = 64  # distinct links kept per process (a least-recently-used cache)


def link_fe(link: Link, theory: str, mesh: Mesh, n_modes: int | None = None) -> LinkFE:
    """``link`` discretized for ``theory`` on ``mesh``; with ``n_modes``, described by its
    lowest ``n_modes`` clamped-free modes and the two static tip shapes (with its tip rotary
    inertia in the modes' mass). The same numbers as building it anew, shared read-only."""
    if n_modes is not None and theory == "rigid":
        n_modes = None  # a rigid link has no elastic DOFs to reduce
    return _kept(link, theory, mesh, None if n_modes is None else int(n_modes))


@lru_cache(maxsize=KEPT)
def _kept(link: Link, theory: str, mesh: Mesh, n_modes: int | None) -> LinkFE:
    if n_modes is None:
        fe = discretize(link, theory, mesh)
    else:
        fe = modal_reduction(_kept(link, theory, mesh, None), n_modes, link.tip_rotary_inertia_kg_m2)
    _freeze(fe)
    return fe


def _freeze(x) -> None:
    """Make every array of ``x`` (a LinkFE, its grams, its full discretization) read-only."""
    if isinstance(x, np.ndarray):
        x.flags.writeable = False
    elif dataclasses.is_dataclass(x):
        for f in dataclasses.fields(x):
            _freeze(getattr(x, f.name))
    elif isinstance(x, tuple):
        for v in x:
            _freeze(v)
