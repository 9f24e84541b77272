"""The ``[sweep]`` grid of a scenario: which dotted paths may be swept and how a grid is laid out.

:func:`check_sweep` validates the ``sweep`` table (each key a scalar field of a section, each
value valid for that field), :func:`grid` lays out the cartesian product in file order with
the point labels ``p000``, ``p001``, ..., and :func:`point_data` writes one point's values into
a resolved scenario dict; the ``Scenario`` model in :mod:`sensectl.scenario` calls them.
Layering: this module imports :mod:`sensectl.scenario_errors` and
:mod:`sensectl.scenario_sections` (and pydantic), nothing else from sensectl.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from typing import Annotated, Any, cast, get_origin

from pydantic import BaseModel, TypeAdapter, ValidationError

from sensectl.scenario_errors import Loc, _error_problems, _rules_error, _show
from sensectl.scenario_sections import _SECTIONS

#: Top-level fields a sweep may not vary: they name the run, its seeds and planners, or the grid.
_UNSWEEPABLE = ("name", "seed", "seeds", "planners", "sweep", "simulation.record")


def _scalar_adapters() -> tuple[dict[str, TypeAdapter[Any]], frozenset[str]]:
    """Validators of every sweepable dotted path, and the set of list-valued paths."""
    scalars: dict[str, TypeAdapter[Any]] = {}
    lists: set[str] = set()
    for section, model in _SECTIONS.items():
        for field_name, info in model.model_fields.items():
            path = f"{section}.{field_name}"
            if path in _UNSWEEPABLE:
                continue
            if get_origin(info.annotation) in (tuple, list):
                lists.add(path)
            elif isinstance(info.annotation, type) and issubclass(info.annotation, BaseModel):
                # a nested table (markers.noise_growth): each of its fields, one level down
                for sub, sub_info in info.annotation.model_fields.items():
                    nested = cast(Any, Annotated)[(sub_info.annotation, *sub_info.metadata)]
                    scalars[f"{path}.{sub}"] = TypeAdapter(nested)
            else:
                annotation: Any = info.annotation
                if info.metadata:  # the field's constraints (Strict, Gt, ...) travel along
                    annotation = cast(Any, Annotated)[(annotation, *info.metadata)]
                scalars[path] = TypeAdapter(annotation)
    return scalars, frozenset(lists)



_SCALAR_ADAPTERS, _LIST_PATHS = _scalar_adapters()
#: The sweepable fields of nested tables, ``section.table.field`` (also ``--set`` paths).
SWEEPABLE_NESTED = frozenset(p for p in _SCALAR_ADAPTERS if p.count(".") == 2)


def check_sweep(sweep: dict[str, list[Any]]) -> dict[str, list[Any]]:
    """Each key a sweepable path, each value valid for its field (normalised: 1 -> 1.0)."""
    problems: list[tuple[Loc, str]] = []
    normalised: dict[str, list[Any]] = {}
    for key, values in sweep.items():
        adapter = _SCALAR_ADAPTERS.get(key)
        if adapter is None:
            if key in _UNSWEEPABLE:
                reason = ("cannot be swept (it chooses what is recorded, not what is run)"
                          if key == "simulation.record" else
                          "cannot be swept (it names the run, its seeds or its planners)")
            elif key in _LIST_PATHS:
                reason = "is a list; only scalar parameters can be swept"
            elif any(p.startswith(key + ".") for p in SWEEPABLE_NESTED):
                fields = ", ".join(sorted(p for p in SWEEPABLE_NESTED if p.startswith(key + ".")))
                reason = f"is a table; sweep its fields ({fields})"
            else:
                reason = "unknown parameter (expected a dotted path such as actuation.scale)"
            problems.append(((key,), reason))
            continue
        if not values:
            problems.append(((key,), "must not be empty"))
            continue
        out: list[Any] = []
        for j, value in enumerate(values):
            try:
                out.append(adapter.validate_python(value))
            except ValidationError as exc:
                problems.extend(_error_problems(exc, (key, j)))
        for j, value in enumerate(out):
            if value in out[:j]:
                problems.append(((key,), f"duplicate value {_show(value)}"))
                break
        normalised[key] = out
    if problems:
        raise _rules_error(problems)
    return normalised


def grid(sweep: Mapping[str, Sequence[Any]]) -> list[tuple[str, dict[str, Any]]]:
    """``[(label, {path: value}), ...]``: the cartesian product of ``sweep`` in file order.

    Labels are ``p000``, ``p001``, ... (wider when the grid has over 1000 points); the last key
    varies fastest. No sweep: ``[]``.
    """
    if not sweep:
        return []
    keys = list(sweep)
    combos = list(itertools.product(*sweep.values()))
    width = max(3, len(str(len(combos) - 1)))
    return [(f"p{i:0{width}d}", dict(zip(keys, combo, strict=True)))
            for i, combo in enumerate(combos)]


def point_data(resolved: dict[str, Any], values: Mapping[str, Any]) -> dict[str, Any]:
    """``resolved`` (a scenario's :meth:`~sensectl.scenario.Scenario.resolved` dict, changed in
    place) with an empty ``sweep`` and one grid point's ``{"section.field": value}`` applied."""
    resolved["sweep"] = {}
    for path, value in values.items():
        section, field_name, *sub = path.split(".")
        if sub:  # a field of a nested table (markers.noise_growth.exponent)
            resolved[section][field_name][sub[0]] = value
        else:
            resolved[section][field_name] = value
    return resolved
