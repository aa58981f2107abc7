"""Regenerate ``tests/data/reference_results.npz``: results of a handful of small cases.

    python3 benchmarks/make_reference.py            # writes tests/data/reference_results.npz
    python3 benchmarks/make_reference.py --check    # compares the current code to the file

The file was generated from the code *before* any performance work (the commit recorded
in the file as ``_commit``; run this script from a worktree of that commit) and is the
contract of ``tests/test_regression.py``: optimized code must give the same lock times,
final state and energy residual to 1e-10 relative, or to within what a round-off-sized
perturbation of the reference run itself changes (stored as ``{case}/{key}_roundoff``:
some results of a flexible chain that latches amplify round-off far beyond 1e-10, and no
change of the order of floating-point sums can keep them to 1e-10; see the test).
Do not regenerate it to make that test pass; regenerate it only for an intended change
of the results, and say so in the commit message.

Regenerated once, 2026-12-14, for an intended change: the step after a lock split (and
after any step shortened to land on the grid) lowered the step the next one started from,
so the run left the grid for dozens of steps after every lock instead of splitting one
step. The file now comes from a worktree of the same pre-optimization commit with the
one-line fix of ``simulate.py`` applied (``h_ok = h_used if h_used < h else max(h_ok,
h_used)``); ``_commit`` says so.

Extended once, 2026-12-17: the case ``chain4_timoshenko_kitchen_sink`` (a border wide
enough for the low-rank arrowhead) was run in a worktree of that same commit with the same
fix (``PYTHONPATH=<worktree>/src``, this file's ``cases()`` and ``run``) and its entries
added to the file; the other entries are untouched.
"""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from conftest import chain_model, paper  # noqa: E402
from flexdeploy import simulate  # noqa: E402

OUT = ROOT / "tests" / "data" / "reference_results.npz"


def _kitchen_sink():
    """3 Euler-Bernoulli links with gravity, Rayleigh damping, friction torques, tip rotary
    inertia and generalized-alpha: every term of the residual and tangent is active."""
    m = chain_model(3, "euler-bernoulli", n_el=2, dt=2e-3, t_end=2.0, scheme="generalized-alpha")
    links = tuple(dataclasses.replace(lk, tip_rotary_inertia_kg_m2=1e-4) for lk in m.links)
    joints = tuple(dataclasses.replace(j, torque_model="friction", torque_nm=2e-3) for j in m.joints)
    return dataclasses.replace(m, links=links, joints=joints, gravity_m_s2=(0.3, -0.5),
                               rayleigh_mass_1_s=0.5, rayleigh_stiffness_s=1e-4)


def _long_kitchen_sink():
    """4 Timoshenko links (a border of 10: the low-rank arrowhead of the compiled step, see
    kernels.use_lowrank) with gravity, Rayleigh damping, friction torques and tip rotary
    inertia, through its first latch."""
    m = chain_model(4, "timoshenko", n_el=2, order=2, dt=1e-3, t_end=1.5)
    links = tuple(dataclasses.replace(lk, tip_rotary_inertia_kg_m2=1e-4) for lk in m.links)
    joints = tuple(dataclasses.replace(j, torque_model="friction", torque_nm=2e-3) for j in m.joints)
    return dataclasses.replace(m, links=links, joints=joints, gravity_m_s2=(0.3, -0.5),
                               rayleigh_mass_1_s=0.5, rayleigh_stiffness_s=1e-4)


# Newton converged to round-off (default: 1e-10 relative): otherwise a change in the order
# of floating-point sums can flip the iteration count of a step whose last increment lies
# near the tolerance, and the results then differ by up to the Newton tolerance (1e-10 in q,
# about tol * 2/h in the rates), which is not what the regression test is meant to allow.
TIGHT = {"newton_rtol": 1e-13, "newton_atol": 1e-16, "newton_max_iter": 40, "lock_tol_rad": 1e-13}


def _tight(model):
    return dataclasses.replace(model, solver=dataclasses.replace(model.solver, **TIGHT))


def cases():
    """name -> Model. Small and short: the whole set runs in about a minute. None of them
    cuts a step (a case at the edge of Newton convergence would amplify round-off)."""
    short = ["mesh.elements_per_link=2", "solver.dt_s=1e-3", "solver.t_end_s=3.0"]
    out = {
        "paper_rigid": paper('model.beam_theory="rigid"', *short),
        "paper_timoshenko_p3": paper(*short),
        "paper_timoshenko_p1": paper("mesh.element_order=1", *short[:2], "solver.t_end_s=1.0"),
        "paper_euler_bernoulli": paper('model.beam_theory="euler-bernoulli"', *short),
        "paper_timoshenko_galpha": paper('solver.scheme="generalized-alpha"', *short[:2], "solver.t_end_s=1.0"),
        "chain3_rigid": chain_model(3, "rigid", t_end=3.0),
        "chain3_timoshenko": chain_model(3, "timoshenko", n_el=2, order=2, dt=5e-4, t_end=1.6),
        "chain3_eb_kitchen_sink": _kitchen_sink(),
        "chain4_timoshenko_kitchen_sink": _long_kitchen_sink(),
    }
    return {k: _tight(m) for k, m in out.items()}


COMPARED = ("lock_t", "lock_energy_lost", "q_final", "qd_final", "energy_residual_final", "energy_residual_max")


def _perturbed_chain():
    """A Chain whose initial joint angles are moved by 1e-15 relative: a round-off-sized
    change, to measure how much each result depends on round-off at all."""
    from flexdeploy.chain import Chain

    class Perturbed(Chain):
        def initial_state(self):
            q, v = super().initial_state()
            n = self.n_links
            q[:n] = q[:n] * (1.0 + 1e-15) + 1e-16
            return q, v

    return Perturbed


def run(model, perturb: bool = False) -> dict[str, np.ndarray]:
    if perturb:
        from unittest import mock

        with mock.patch("flexdeploy.simulate.Chain", _perturbed_chain()):
            r = simulate(model)
    else:
        r = simulate(model)
    s = r.summary
    lock_t = np.array([ev["t_s"] for ev in r.events], dtype=float)
    lock_j = np.array([ev["joint"] for ev in r.events], dtype=float)
    lost = np.array([ev["energy_lost_j"] for ev in r.events], dtype=float)
    return {
        "lock_t": lock_t, "lock_joint": lock_j, "lock_energy_lost": lost,
        "q_final": r.q[-1], "qd_final": r.qd[-1],
        "energy_residual_final": np.array(s["energy_residual_final_j"]),
        "energy_residual_max": np.array(s["energy_residual_max_j"]),
        "energy_kinetic_max": np.array(np.max(r["energy_kinetic_j"])),
        "steps": np.array(s["steps"]), "newton_iterations": np.array(s["newton_iterations"]),
        "step_cuts": np.array(s["step_cuts"]),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare with the stored file, write nothing")
    args = ap.parse_args()
    from threadpoolctl import threadpool_limits

    out: dict[str, np.ndarray] = {}
    with threadpool_limits(limits=1, user_api="blas"):
        for name, model in cases().items():
            for key, val in run(model).items():
                out[f"{name}/{key}"] = val
            if not args.check:
                # round-off sensitivity of each compared result (see the test)
                pert = run(model, perturb=True)
                for key in COMPARED:
                    out[f"{name}/{key}_roundoff"] = np.array(
                        float(np.max(np.abs(pert[key] - out[f"{name}/{key}"]), initial=0.0)))
            print(name, "locks", out[f"{name}/lock_t"], "Newton", int(out[f"{name}/newton_iterations"]), flush=True)
    if args.check:
        ref = np.load(OUT)
        worst = 0.0
        for k, v in out.items():
            if k.endswith("_roundoff"):
                continue
            r = ref[k]
            scale = max(float(np.max(np.abs(r), initial=0.0)), 1e-300)
            err = float(np.max(np.abs(v - r), initial=0.0)) / scale if r.shape == v.shape else np.inf
            worst = max(worst, err)
            if err > 1e-12:
                print(f"{k}: relative difference {err:.3e}")
        print(f"worst relative difference {worst:.3e}")
        return
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    out["_commit"] = np.array(commit)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    np.savez(OUT, **out)
    print("wrote", OUT)


if __name__ == "__main__":
    main()
