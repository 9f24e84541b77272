"""Planners: CRE, CG, OG and random behind one protocol, and the prioritised task law they share.

Every planner moves the control points x_c with the same law (Sec. IV), strict priorities:

1. state coherency   o_1 = q_gamma(x_c, s_t) - q_hat(t)            (eq. 13-14, rate K_1)
2. flatness regularity o_2 = U(x_c, s_t), active only while U > 0  (eqs. 15-18, rate K_2)
3. energy budget     o_3 = E(x_c, s_t, 1) - (E_bar - E(s_0, s_t)) (Sec. IV-C, rate K_3)
4. information       ascend grad log J(x_c) in the null space N_3 of the three  (Sec. IV-D)

and differ only in the information measure J of task 4:

- ``cre``: J = ||P^{-1}(1)||_mu, P^{-1} propagated by eq. (7) *with* the actuation noise V from the
  planner's current filter information (or, with ``prediction = "sum"``, the literal Problem 2
  sum P^{-1}(s_t) + P^{-1}(x_c, s_t, 1) with the future term started from zero);
- ``cg``: CRE's measure with V = 0 in the prediction (the constructibility Gramian of the
  future measurements plus the current information carried to t_f; Salaris et al., T-RO 2019),
  with CRE's filter: only the objective differs from CRE;
- ``og``: J = ||P^{-1}(s_t) + G_o(s_t, 1)||_mu, the observability Gramian of eqs. (3)-(4) with
  W = R^{-1} about the current state, plus the (V-blind) filter's current information: for a
  linear system without process noise this is exactly the information about q(t) after the
  future measurements (the ICRA 2017 measure, with the prior it had accumulated);
- ``random``: no task 4 (the same law keeps the seed's random path coherent, regular and on
  budget).

Task 4 ascends the gradient of log J so that one gain suits both measures (their scales differ by
about 10x), and its displacement per update is capped at ``step_cap``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

from sensectl import planner_registry
from sensectl.planners.base import Objective, Planner
from sensectl.planners.cg import CGPlanner
from sensectl.planners.cre import CREPlanner
from sensectl.planners.law import LawStep, ascent, from_params, law_step, to_params
from sensectl.planners.og import OGPlanner
from sensectl.planners.problem import PackedSpecs, PlanningProblem, ProblemData
from sensectl.planners.random import RandomPlanner

__all__ = [
    "PLANNERS", "CGPlanner", "CREPlanner", "LawStep", "OGPlanner", "Objective", "PackedSpecs",
    "Planner", "PlanningProblem", "ProblemData", "RandomPlanner", "ascent", "from_params",
    "law_step", "make_planner", "to_params",
]


def _load(target: str) -> Callable[[], Planner]:
    """The class a registry entry (``"module:Class"``) names."""
    module, _, name = target.partition(":")
    cls: Callable[[], Planner] = getattr(importlib.import_module(module), name)
    return cls


#: Every registered planner's class, by name (:data:`sensectl.planner_registry.PLANNERS`).
PLANNERS: dict[str, Callable[[], Planner]] = {
    name: _load(target) for name, target in planner_registry.PLANNERS.items()
}


def make_planner(name: str) -> Planner:
    """A fresh planner of the registered ``name``."""
    try:
        return PLANNERS[name]()
    except KeyError:
        raise ValueError(f"unknown planner {name!r}; known: {', '.join(PLANNERS)}") from None
