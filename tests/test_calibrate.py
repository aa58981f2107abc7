"""Calibration of the unknown initial angles (docs/theory.md §The paper's benchmark) and the presets."""

from __future__ import annotations

import pytest

from flexdeploy import load_model
from flexdeploy.calibrate import PAPER_RIGID, convention_model, rigid_lock

# the independent rigid-body computation of docs/theory.md §The paper's benchmark (natural start, folded flat)
RIGID_TABLE = [(-1, "driving", 2.690, 64.6), (-1, "opposing", 2.916, 63.3), (-1, "none", 2.796, 64.0),
              (1, "driving", 2.677, 14.4), (1, "opposing", 2.910, 13.3), (1, "none", 2.786, 13.9)]


@pytest.mark.parametrize("sense2,torque,t_lock,theta1", RIGID_TABLE)
def test_natural_start_reproduces_the_independent_rigid_table(sense2, torque, t_lock, theta1):
    t, th = rigid_lock(convention_model(sense2, torque), (0.0, -180.0), dt_s=2e-3)
    assert t == pytest.approx(t_lock, abs=1.5e-3)
    assert th == pytest.approx(theta1, abs=0.06)


def test_fitted_preset_reproduces_the_paper_rigid_numbers():
    model, title = load_model(preset="paper-fitted")
    assert "fitted" in title
    angles = tuple(j.initial_angle_deg for j in model.joints)
    assert angles[0] == pytest.approx(0.2, abs=0.1) and angles[1] == pytest.approx(-176.6, abs=0.2)
    t, th = rigid_lock(model, angles, dt_s=1e-3)
    assert t == pytest.approx(PAPER_RIGID["t_lock_s"], abs=2e-5)
    assert th == pytest.approx(PAPER_RIGID["theta1_deg"], abs=2e-3)
