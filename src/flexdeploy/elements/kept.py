"""The discretized links of a process, kept for the next model that has the same links.

:func:`link_fe` is :func:`~flexdeploy.elements.beam.discretize`, followed with ``n_modes``
by :func:`~flexdeploy.elements.reduction.modal_reduction`, remembered for the last
:data:`KEPT` distinct ``(link, theory, mesh, n_modes)``. The model's dataclasses are frozen
and compare by value, so the cases of a sweep that vary only the joints (a Monte Carlo over
hinge tolerances) build their links' matrices and modes once per process instead of once
per case, and the identical panels of a chain share one entry (a link's ``name``, which only
error messages use, is not part of the key). The arrays of a kept
:class:`~flexdeploy.elements.beam.LinkFE` are read-only: every chain made from it shares
them, and none may change them.
"""

from __future__ import annotations

import dataclasses
from collections import OrderedDict

import numpy as np

from ..model import Link, Mesh
from .beam import LinkFE, discretize
from .reduction import modal_reduction

KEPT = 32  # distinct links kept per process (least recently used first out; a link of 8 cubic
# elements and its modes hold about 0.2 MB, of 32 elements about 2 MB)


def link_fe(link: Link, theory: str, mesh: Mesh, n_modes: int | None = None) -> LinkFE:
    """``link`` discretized for ``theory`` on ``mesh``; with ``n_modes``, described by its
    lowest ``n_modes`` clamped-free modes and the two static tip shapes (with its tip rotary
    inertia in the modes' mass). The same numbers as building it anew, shared read-only."""
    if n_modes is not None and theory == "rigid":
        n_modes = None  # a rigid link has no elastic DOFs to reduce
    key = (tuple(getattr(link, f) for f in _LINK_KEY), theory, mesh, None if n_modes is None else int(n_modes))
    fe = _KEPT.get(key)
    if fe is None:
        if n_modes is None:
            fe = discretize(link, theory, mesh)
        else:
            fe = modal_reduction(link_fe(link, theory, mesh), n_modes, link.tip_rotary_inertia_kg_m2)
        _freeze(fe)
        _KEPT[key] = fe
        while len(_KEPT) > KEPT:
            _KEPT.popitem(last=False)
    else:
        _KEPT.move_to_end(key)
    return fe


def forget() -> None:
    """Drop every kept link (the next model builds its links anew)."""
    _KEPT.clear()


_LINK_KEY = tuple(f.name for f in dataclasses.fields(Link) if f.name != "name")  # (name: messages only)
_KEPT: OrderedDict = OrderedDict()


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
