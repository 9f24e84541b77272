"""The planner registry: one line per planner (``sensectl.planner_registry``), each class
declaring what the loop and the pre-planner ask of it, every other list derived from it."""

from __future__ import annotations

import sys
from dataclasses import replace

import numpy as np
import pytest

from sensectl import palette, planner_registry
from sensectl.config import PLANNER_NAMES, RunConfig
from sensectl.core import ekf
from sensectl.initial_paths import straight_path
from sensectl.planners import PLANNERS, PlanningProblem, make_planner

NAMES = tuple(planner_registry.PLANNERS)


def test_every_list_of_planners_is_the_registrys() -> None:
    assert PLANNER_NAMES == NAMES == tuple(PLANNERS)
    assert set(palette.PLANNER_COLORS) == set(NAMES)  # a colour for each, no stale one
    for name in NAMES:
        assert make_planner(name).name == name


def test_validating_a_scenario_does_not_load_the_planners() -> None:
    """The registry names the classes by import path: reading it loads no planner module."""
    import subprocess

    code = ("import sys, sensectl.scenario, sensectl.config; "
            "print(any(m.startswith('sensectl.planners') or m == 'numba' for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "False"


@pytest.mark.parametrize("name", NAMES)
def test_each_planner_declares_what_it_does(name: str) -> None:
    """``has_measure`` is true exactly when the planner has an objective; ``initial_path`` is
    the scenario's guess for the planners that plan, the random path for the one that does not;
    the objective's gradient has one entry per control-point coordinate."""
    config = RunConfig()
    problem = PlanningProblem.from_config(config)
    planner = make_planner(name)
    ctrl = straight_path(np.asarray(config.initial.estimate), config.path, problem.knots,
                         problem.T_inv, problem.M)
    info = ekf.information(np.diag(np.asarray(config.initial.covariance)))
    objective = planner.objective(problem, ctrl, 0.0, info)
    assert (objective is not None) == planner.has_measure
    if objective is not None:
        assert objective.gradient.shape == (ctrl.size,)
        assert np.isfinite(objective.value)
    for initial in ("straight", "random"):
        path = replace(config.path, initial=initial)
        expected = initial if planner.has_measure else "random"
        assert planner.initial_path(path) == expected
