"""The shipped examples run and do what their comments say."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from flexdeploy import load_model, simulate

EXAMPLES = Path(__file__).parents[1] / "examples"
EXPECTED_ORDER = {"three_link_zfold.toml": [3, 2], "four_link_zfold.toml": [4, 3, 2], "out_of_order.toml": [2, 3]}


@pytest.mark.parametrize("name", sorted(EXPECTED_ORDER))
def test_example_locks_in_the_documented_order(name):
    model, title = load_model(EXAMPLES / name, ["mesh.elements_per_link=2", "solver.dt_s=2e-3"])
    assert title
    r = simulate(model)
    assert [e["joint"] for e in r.events] == EXPECTED_ORDER[name]
    assert r["phase"][-1] == len(EXPECTED_ORDER[name]) + 1


def test_every_example_is_listed():
    # (sweep files, with [[parameters]], are tested in test_sweep_file.py)
    configs = [p.name for p in EXAMPLES.glob("*.toml") if "parameters" not in tomllib.loads(p.read_text())]
    assert sorted(configs) == sorted(EXPECTED_ORDER)
