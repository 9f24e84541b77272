"""What a sweep is made of: its tasks, what a worker returns for one, and the row of a run that
produced nothing.

A sweep is the product *seed indices x grid points x planners*; each element is one independent
:class:`Task` (:func:`plan_tasks`). A worker turns a task into an :data:`Outcome`: the run's
:class:`~sensectl.runresult.RunResult`, a :class:`Recorded` (the result with its recordings
already encoded), or a failure row (:func:`failure_row`, status ``"failed"``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sensectl import results
from sensectl.config import RunConfig
from sensectl.runresult import SUMMARY_COLUMNS, RunResult

if TYPE_CHECKING:
    from sensectl.scenario import Scenario

#: Attempts per task when its worker process dies (the first run plus one retry).
MAX_ATTEMPTS = 2
#: Statuses a run can end with: the simulator's three, plus ``failed`` (no result: an
#: exception or a dead worker). Only ``ok`` enters the statistics.
STATUSES = ("ok", "timeout", "diverged", "failed")


@dataclass(frozen=True)
class Task:
    """One run: a planner at a seed index (and a grid point), with the config it needs.

    Picklable (plain frozen dataclasses only), so it crosses process and machine boundaries.
    ``params`` holds the swept values of the point as ``(dotted name, value)`` pairs;
    ``attempt`` counts from 0 and grows when the task's worker process died (at most
    :data:`MAX_ATTEMPTS` attempts).
    """

    planner: str
    seed: int
    config: RunConfig
    point: str | None = None
    params: tuple[tuple[str, Any], ...] = ()
    attempt: int = 0

    @property
    def label(self) -> str:
        """Short name for messages: ``[point/]planner/seed-k``."""
        prefix = f"{self.point}/" if self.point is not None else ""
        return f"{prefix}{self.planner}/seed-{self.seed}"

    def run_dir(self, root: Path) -> Path:
        """The run's folder below ``root`` (see :func:`sensectl.results.run_dir`)."""
        return results.run_dir(root, self.planner, self.seed, self.point)

    def decorate(self, row: dict[str, Any]) -> dict[str, Any]:
        """The summary row with ``point`` and the swept parameters after ``seed``."""
        out: dict[str, Any] = {"planner": self.planner, "seed": self.seed}
        if self.point is not None:
            out["point"] = self.point
            out.update(self.params)
        out.update((k, v) for k, v in row.items() if k not in out)
        return out


@dataclass(frozen=True)
class Recorded:
    """A run with its recordings, encoded in the worker; the parent only writes the bytes."""

    result: RunResult
    files: dict[str, bytes]  # file name -> content; empty when encoding failed
    warning: str = ""  # why encoding failed (the run's numbers are sound regardless)


#: What a worker returns for one task: a result, a recorded result, or a failure row.
Outcome = RunResult | Recorded | dict[str, Any]


def plan_tasks(
    scenario: Scenario,
    planners: Sequence[str],
    seeds: Iterable[int],
    *,
    use_grid: bool = True,
) -> list[Task]:
    """Every (seed, point, planner) task of ``scenario``, seed indices outermost.

    With ``use_grid`` and a ``[sweep]`` grid, one task per grid point (``p000``, ...);
    otherwise the base scenario only (flat layout).
    """
    points: list[tuple[str | None, tuple[tuple[str, Any], ...], RunConfig]]
    grid = scenario.grid_points() if use_grid else []
    if grid:
        points = [(name, tuple(values.items()), sc.to_config()) for name, values, sc in grid]
    else:
        points = [(None, (), scenario.to_config())]
    return [
        Task(planner=planner, seed=seed, config=config, point=point, params=params)
        for seed in seeds
        for point, params, config in points
        for planner in planners
    ]


def failure_row(task: Task, reason: str, wall_s: float = math.nan) -> dict[str, Any]:
    """A summary row for a run that produced no result (status ``"failed"``)."""
    row: dict[str, Any] = {column: math.nan for column in SUMMARY_COLUMNS}
    row.update(
        planner=task.planner, seed=task.seed, status="failed", reason=reason, wall_s=wall_s
    )
    return row
