"""Scenario problems as text: :class:`ScenarioError` and the helpers that make its lines.

Each problem is a (location, message) pair, formatted as one line ``dotted.path[i]: message``
(:func:`_line`): pydantic's ``ValidationError`` entries become such pairs in
:func:`_error_problems`, cross-field rules raise them through :func:`_rules_error`, and keys
that contain dots (the ``[sweep]`` parameters) are quoted as in TOML:
``sweep."actuation.scale"[2]: must be > 0``. Layering: this module imports pydantic, nothing
from sensectl.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

from pydantic import ValidationError
from pydantic_core import PydanticCustomError

Loc = tuple[str | int, ...]

_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


class ScenarioError(Exception):
    """A scenario that cannot be used; ``problems`` holds one line per problem.

    Each line starts with the dotted path of the offending field (``path.energy: must be > 0``);
    problems with the file itself (missing, unreadable, empty, not TOML) start with the file
    path instead. ``str(exc)`` is the lines joined by newlines; ``source`` names the file or
    ``"<dict>"``.
    """

    problems: list[str]
    source: str

    def __init__(self, problems: Sequence[str], source: str = "<dict>") -> None:
        self.problems = list(problems)
        self.source = source
        super().__init__("\n".join(self.problems))

    def __str__(self) -> str:
        return "\n".join(self.problems)

    def __reduce__(self) -> tuple[Any, ...]:  # picklable across process pools
        return (type(self), (self.problems, self.source))


def _format_loc(loc: Loc) -> str:
    """``('markers', 'positions', 1)`` -> ``markers.positions[1]``; dotted keys are quoted."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            key = part if _IDENTIFIER.fullmatch(part) else json.dumps(part)
            out += f".{key}" if out else key
    return out


def _line(loc: Loc, message: str) -> str:
    path = _format_loc(loc)
    return f"{path}: {message}" if path else message


def _num(value: Any) -> str:
    """A bound or value as a human writes it: 0.0 -> '0', 1e-09 -> '1e-09'."""
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return str(value)


def _show(value: Any) -> str:
    """What the user wrote, in TOML spelling, short."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, Mapping):
        return "a table"
    if isinstance(value, list | tuple):
        return f"a list of {len(value)}"
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _rules_error(problems: Sequence[tuple[Loc, str]]) -> PydanticCustomError:
    """Cross-field problems of one validator, with locations relative to where it runs."""
    summary = "; ".join(_line(loc, msg) for loc, msg in problems)
    return PydanticCustomError("scenario_rules", "{summary}", {"summary": summary,
                                                               "problems": list(problems)})


def _length_error_is_spurious(error: Mapping[str, Any]) -> bool:
    """pydantic adds a length error when an *item* fails; drop it if the raw length was fine."""
    raw = error.get("input")
    ctx = error.get("ctx") or {}
    if not isinstance(raw, list | tuple):
        return False
    return int(ctx.get("min_length", 0)) <= len(raw) <= int(ctx.get("max_length", len(raw)))


#: The tags of the scenario's tagged unions (a marker's noise: a number or a list), which
#: pydantic puts in an error's location and a reader does not need.
UNION_TAGS = ("number", "list")


def _error_problems(exc: ValidationError, prefix: Loc = ()) -> list[tuple[Loc, str]]:
    """Turn a pydantic ValidationError into short (location, message) pairs."""
    out: list[tuple[Loc, str]] = []
    for error in exc.errors(include_url=False):
        loc: Loc = prefix + tuple(part for part in error["loc"] if part not in UNION_TAGS)
        kind = error["type"]
        ctx = error.get("ctx") or {}
        got = _show(error.get("input"))
        message: str
        if kind == "scenario_rules":
            out.extend((loc + tuple(sub), msg) for sub, msg in ctx["problems"])
            continue
        if kind in ("too_short", "too_long") and _length_error_is_spurious(error):
            continue
        if kind == "invalid_key" or (loc and loc[-1] == "[key]"):
            # a non-string key (only possible from Python dicts): name the table holding it
            table = loc[:-2] if loc and loc[-1] == "[key]" else loc[:-1]
            out.append((table, f"keys must be strings, got {got}"))
            continue
        if kind == "missing":
            message = "required"
        elif kind == "extra_forbidden":
            message = "unknown key"
        elif kind in ("float_type", "float_parsing"):
            message = f"expected a number, got {got}"
        elif kind in ("int_type", "int_parsing", "int_from_float"):
            message = f"expected an integer, got {got}"
        elif kind in ("bool_type", "bool_parsing"):
            message = f"expected true or false, got {got}"
        elif kind == "string_type":
            message = f"expected a string, got {got}"
        elif kind == "finite_number":
            message = f"must be finite, got {got}"
        elif kind == "greater_than":
            message = f"must be > {_num(ctx['gt'])}"
        elif kind == "greater_than_equal":
            message = f"must be >= {_num(ctx['ge'])}"
        elif kind == "less_than":
            message = f"must be < {_num(ctx['lt'])}"
        elif kind == "less_than_equal":
            message = f"must be <= {_num(ctx['le'])}"
        elif kind == "too_short":
            n = int(ctx["min_length"])
            message = "must not be empty" if n == 1 else f"expected at least {n} values, got {got}"
        elif kind == "too_long":
            message = f"expected at most {ctx['max_length']} values, got {got}"
        elif kind in ("list_type", "tuple_type"):
            message = f"expected a list, got {got}"
        elif kind in ("dict_type", "model_type", "model_attributes_type"):
            message = f"expected a table, got {got}"
        elif kind == "literal_error":
            message = f"must be {ctx['expected']}, got {got}"
        else:  # our own PydanticCustomErrors carry a finished message
            message = str(error["msg"])
        out.append((loc, message))
    return out


def _lines(problems: Sequence[tuple[Loc, str]]) -> list[str]:
    lines = [_line(loc, msg) for loc, msg in problems]
    return list(dict.fromkeys(lines))  # dedupe, keep order
