"""The shipped examples run and do what their comments say."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from flexdeploy import load_model, simulate

EXAMPLES = Path(__file__).parents[1] / "examples"
EXPECTED_ORDER = {"three_link_zfold.toml": [3, 2], "four_link_zfold.toml": [4, 3, 2], "out_of_order.toml": [2, 3]}


@pytest.mark.parametrize("name", sorted(EXPECTED_ORDER))
def test_example_runs_clean_and_locks_in_the_documented_order(name):
    """At the example's own settings: verdict ok, no warning, every hinge latched in order."""
    model, title = load_model(EXAMPLES / name)
    assert title
    r = simulate(model)
    assert r.summary["status"] == "ok", r.summary["status_reasons"]
    assert r.summary["warnings"] == []
    assert [e["joint"] for e in r.events] == EXPECTED_ORDER[name]
    assert r["phase"][-1] == len(EXPECTED_ORDER[name]) + 1


def test_every_example_is_listed():
    # (sweep files, with [[parameters]], are tested in test_sweep_file.py)
    configs = [p.name for p in EXAMPLES.glob("*.toml") if "parameters" not in tomllib.loads(p.read_text())]
    assert sorted(configs) == sorted(EXPECTED_ORDER)
