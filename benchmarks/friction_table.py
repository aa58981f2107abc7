"""The friction benchmark: lock times of joint 2 over schemes and steps.

    python benchmarks/friction_table.py                                   # the paper benchmark
    python benchmarks/friction_table.py links.1.tip_rotary_inertia_kg_m2=9.256e-4   # with the hinge half on link 1
    python benchmarks/friction_table.py model.beam_theory=rigid joints.2.sense=1     # any overrides

The paper benchmark with ``torque_model = "friction"`` on both joints (Coulomb levels
3.825e-2 and 0.0225 N m, Dahl's model at its default presliding angle), stopped at the lock
of joint 2: its time for Newmark and generalized-alpha at four steps, and the spread of
all eight (docs/theory.md §Friction). Not a test.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import testkit  # noqa: E402

testkit.use_source_keyed_numba_cache()  # before numba is imported

import flexdeploy as fd  # noqa: E402

BASE = ['joints.1.torque_model="friction"', 'joints.2.torque_model="friction"', 'joints.1.torque_nm=3.825e-2',
        'joints.2.torque_nm=0.0225', 'solver.stop_at_lock=true', 'solver.t_end_s=3.5'] + sys.argv[1:]
allt = []
print("| scheme | dt 1e-3 | dt 5e-4 | dt 2.5e-4 | dt 1e-4 |")
print("|---|---|---|---|---|")
for scheme in ('newmark', 'generalized-alpha'):
    row = []
    for dt in (1e-3, 5e-4, 2.5e-4, 1e-4):
        m = fd.load_model(overrides=BASE + [f'solver.scheme="{scheme}"', f'solver.dt_s={dt}'])[0]
        t = fd.simulate(m).events[0]['t_s']
        row.append(f"{t:.5f} s")
        allt.append(t)
    print(f"| {scheme} | " + " | ".join(row) + " |", flush=True)
print(f"spread {1e3 * (max(allt) - min(allt)):.2f} ms")
