"""Shared builders for the tests: small models that run in a fraction of a second."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from flexdeploy import Joint, Link, Mesh, Model, Solver, load_model  # noqa: E402


def paper(*overrides: str):
    """The embedded paper benchmark with ``--set``-style overrides."""
    model, _ = load_model(overrides=list(overrides))
    return model


def aluminium_link(length=1.0, thickness=5e-3, width=0.04, tip_mass=0.0, **kw) -> Link:
    return Link(length_m=length, width_m=width, thickness_m=thickness, density_kg_m3=2700.0,
                youngs_modulus_pa=7e10, tip_mass_kg=tip_mass, **kw)


def cantilever(theory="timoshenko", n_el=8, order=3, shear="reduced", **link_kw) -> Model:
    """One link on a locked-at-rest joint (the joint never moves: no spring, no torque)."""
    return Model(links=(aluminium_link(**link_kw),), joints=(Joint(),), beam_theory=theory,
                 mesh=Mesh(n_el, order, shear))


def chain_model(n_links: int, theory="rigid", senses=None, lock=True, n_el=2, order=2,
                dt=2e-3, t_end=3.0, **solver_kw) -> Model:
    """An accordion-folded array of ``n_links`` identical panels driven by hinge springs."""
    senses = senses or [1 if i % 2 == 0 else -1 for i in range(n_links)]
    links = tuple(aluminium_link(length=0.5, thickness=4e-3, tip_mass=0.1) for _ in range(n_links))
    joints = []
    for i in range(n_links):
        joints.append(Joint(sense=senses[i], rotary_inertia_kg_m2=2e-4, spring_stiffness_nm_per_rad=0.05,
                            pre_rotation_deg=(270.0 if i == 0 else 40.0),
                            initial_angle_deg=(0.0 if i == 0 else -170.0),
                            lock_angle_deg=(None if (i == 0 or not lock) else 0.0), name=f"joints[{i + 1}]"))
    return Model(links=links, joints=tuple(joints), beam_theory=theory, mesh=Mesh(n_el, order),
                 solver=Solver(dt_s=dt, t_end_s=t_end, **solver_kw))


@pytest.fixture
def tmp_out(tmp_path):
    return tmp_path / "out"
