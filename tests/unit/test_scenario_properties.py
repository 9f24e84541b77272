"""Property tests of the scenario validator: any mutation of table1 either validates or raises
ScenarioError whose every line starts with a dotted path that exists in the mutated document."""

from __future__ import annotations

import json
import math
import re
import tomllib
from pathlib import Path
from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sensectl.config import PLANNER_NAMES
from sensectl.scenario import ScenarioError, parse_scenario

# No float tolerances here: every comparison is exact (paths, strings, digests).

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
with (SCENARIOS / "table1.toml").open("rb") as _fh:
    TABLE1: dict[str, Any] = tomllib.load(_fh)

Loc = tuple[str | int, ...]
PROPERTY_SETTINGS = settings(max_examples=200, deadline=None,
                             suppress_health_check=[HealthCheck.too_slow])


def fresh() -> dict[str, Any]:
    copy: dict[str, Any] = json.loads(json.dumps(TABLE1))
    return copy


def leaves(node: Any, loc: Loc = ()) -> list[tuple[Loc, Any]]:
    """Every scalar of the document with its location, tables and lists walked in order."""
    if isinstance(node, dict):
        return [leaf for key, child in node.items() for leaf in leaves(child, loc + (key,))]
    if isinstance(node, list):
        return [leaf for i, child in enumerate(node) for leaf in leaves(child, loc + (i,))]
    return [(loc, node)]


def containers(node: Any, kind: type, loc: Loc = ()) -> list[Loc]:
    """Locations of every dict (kind=dict) or non-empty list (kind=list) in the document."""
    found: list[Loc] = [loc] if isinstance(node, kind) and (kind is dict or node) else []
    children = node.items() if isinstance(node, dict) else enumerate(node) \
        if isinstance(node, list) else []
    for key, child in children:
        found += containers(child, kind, loc + (key,))
    return found


NUMERIC_LEAVES = [loc for loc, value in leaves(TABLE1)
                  if isinstance(value, int | float) and not isinstance(value, bool)]
TABLES = containers(TABLE1, dict)
LISTS = containers(TABLE1, list)


def get(doc: Any, loc: Loc) -> Any:
    for part in loc:
        doc = doc[part]
    return doc


_TOKEN = re.compile(r"(?:^|\.)(?P<name>[A-Za-z_][A-Za-z0-9_]*)"
                    r'|(?:^|\.)(?P<quoted>"(?:[^"\\]|\\.)*")'
                    r"|\[(?P<index>\d+)\]")


def split_line(line: str) -> tuple[Loc, str]:
    """``'markers.noise[1]: must be > 0'`` -> ``(('markers', 'noise', 1), 'must be > 0')``."""
    loc: list[str | int] = []
    pos = 0
    while (match := _TOKEN.match(line, pos)) is not None and match.end() > pos:
        if match["name"] is not None:
            loc.append(match["name"])
        elif match["quoted"] is not None:
            loc.append(json.loads(match["quoted"]))
        else:
            loc.append(int(match["index"]))
        pos = match.end()
    assert loc, f"no dotted path at the start of {line!r}"
    assert line[pos:pos + 2] == ": " and line[pos + 2:], f"no ': message' after the path: {line!r}"
    return tuple(loc), line[pos + 2:]


def exists(doc: Any, loc: Loc) -> bool:
    try:
        get(doc, loc)
    except (KeyError, IndexError, TypeError):
        return False
    return True


def check_outcome(doc: dict[str, Any]) -> list[tuple[Loc, str]] | None:
    """Validate doc: None if valid (and then it round-trips), else the parsed problem lines.

    Any exception other than ScenarioError propagates and fails the test.
    """
    try:
        scenario = parse_scenario(doc)
    except ScenarioError as exc:
        assert exc.problems, "a ScenarioError without problems"
        assert str(exc) == "\n".join(exc.problems)
        parsed = [split_line(line) for line in exc.problems]
        for loc, _ in parsed:
            assert exists(doc, loc), f"{loc} is not in the document: {exc.problems}"
        return parsed
    assert parse_scenario(scenario.resolved()) == scenario
    return None


BAD_VALUES = st.sampled_from([math.nan, math.inf, -math.inf, -1, 0, 0.0, "text", True, False])
NEVER_NUMBERS = (str, bool)


@PROPERTY_SETTINGS
@given(loc=st.sampled_from(NUMERIC_LEAVES), bad=BAD_VALUES)
def test_bad_numeric_leaf(loc: Loc, bad: Any) -> None:
    doc = fresh()
    get(doc, loc[:-1])[loc[-1]] = bad
    outcome = check_outcome(doc)
    if isinstance(bad, NEVER_NUMBERS) or (isinstance(bad, float) and not math.isfinite(bad)):
        # a non-number or a non-finite one is always wrong, and reported at exactly that leaf
        assert outcome is not None and [loc for loc, _ in outcome] == [loc]


@PROPERTY_SETTINGS
@given(data=st.data())
def test_deleted_list_element(data: st.DataObject) -> None:
    doc = fresh()
    loc = data.draw(st.sampled_from(LISTS))
    target = get(doc, loc)
    index = data.draw(st.integers(0, len(target) - 1))
    del target[index]
    outcome = check_outcome(doc)
    if loc != ("planners",):  # every other list of table1 has a fixed or marker-tied length
        assert outcome is not None


KEYS = st.text(alphabet="abcxyz_-. :\"\\01", min_size=1, max_size=8)


@PROPERTY_SETTINGS
@given(table=st.sampled_from(TABLES), key=KEYS, value=st.one_of(st.integers(), st.text(),
                                                                  st.booleans()))
def test_unknown_key(table: Loc, key: str, value: Any) -> None:
    doc = fresh()
    node = get(doc, table)
    if key in node:
        return  # not an unknown key
    node[key] = value
    outcome = check_outcome(doc)
    assert outcome == [(table + (key,), "unknown key")]


SCALARS = st.one_of(st.floats(), st.integers(-3, 300), st.booleans(),
                    st.sampled_from(["text", "straight", "random", "sum", "propagated"]))
SCALAR_PATHS = [f"{section}.{name}" for section, fields in TABLE1.items()
                if isinstance(fields, dict) for name, value in fields.items()
                if not isinstance(value, list)]


@PROPERTY_SETTINGS
@given(path=st.sampled_from(SCALAR_PATHS), values=st.lists(SCALARS, min_size=1, max_size=4))
def test_random_sweep(path: str, values: list[Any]) -> None:
    doc = fresh()
    doc["sweep"] = {path: values}
    outcome = check_outcome(doc)
    if outcome is None:
        scenario = parse_scenario(doc)
        points = scenario.grid_points()
        assert len(points) == len(values)
        section, name = path.split(".")
        for (_, point_values, point), value in zip(points, scenario.sweep[path], strict=True):
            assert point_values == {path: value}
            assert getattr(getattr(point, section), name) == value
    else:
        assert all(loc[0] == "sweep" for loc, _ in outcome)


@PROPERTY_SETTINGS
@given(seeds=st.integers(1, 10_000),
       planners=st.lists(st.sampled_from(PLANNER_NAMES), min_size=1, max_size=3, unique=True))
def test_digest_ignores_seeds_and_planners(seeds: int, planners: list[str]) -> None:
    base = parse_scenario(fresh())
    doc = fresh()
    doc.update(seeds=seeds, planners=planners)
    assert parse_scenario(doc).digest() == base.digest()
