"""The planner registry: one line per planner, its name and the class that implements it.

Scenario files and the command line name planners, never import paths. Registering a planner
is one entry here (and its class, which declares everything the loop and the pre-planner need:
:class:`sensectl.planners.base.Planner`). The classes are imported on use
(:func:`sensectl.planners.make_planner`), so validating a scenario (:mod:`sensectl.config`,
:mod:`sensectl.scenario`) reads the names without loading the compiled planners. Every other
list of planners derives from this one (``config.PLANNER_NAMES``, ``planners.PLANNERS``,
``simulate.warm_up``; ``palette.PLANNER_COLORS`` is checked against it by a test).
"""

from __future__ import annotations

#: name -> ``"module:Class"`` of every planner, in the order reports list them.
PLANNERS: dict[str, str] = {
    "cre": "sensectl.planners.cre:CREPlanner",
    "cg": "sensectl.planners.cg:CGPlanner",
    "og": "sensectl.planners.og:OGPlanner",
    "random": "sensectl.planners.random:RandomPlanner",
}
