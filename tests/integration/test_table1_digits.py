"""Refactoring guard: the Table I seed-0 summaries equal the digits stored in ``tests/data``.

The closed loop is chaotic at the rounding level (3,000 pre-planning updates, then ~1,000
online ones): any change of the arithmetic, even a reordered sum, moves the final lambda_min in
the fourth digit. So a change that is meant to leave the numbers alone (a split module, a renamed
argument, a new layer) is checked here bit for bit, on every non-timing summary column of the
three planners.

Bit-identity holds for one numeric environment (``sensectl.numeric_env.fingerprint``: the
compiled code's target, the BLAS core type, numpy's SIMD level, the C library, the versions of
numpy, scipy, numba and llvmlite), recorded beside the digits by its ``id``. sensectl pins that
environment on every x86-64 CPU with AVX2 and FMA (Intel since Haswell, AMD since Zen), so there
the comparison is bit for bit whatever the CPU's vendor. In any other environment (other
package versions, another architecture, a pin the user overrode) the same runs differ by
rounding, amplified by the loop; there they are compared with :data:`RTOL_OTHER_ENVIRONMENT`, a
bound on that amplification (seen: 2.5e-4 between two machines), not on a change of the method.

A change that *is* meant to move the numbers regenerates the file with
``python tests/integration/test_table1_digits.py`` and says so in its commit.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import pytest

from sensectl import numeric_env, simulate
from sensectl.runresult import TIMING_COLUMNS
from sensectl.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
DIGITS = ROOT / "tests" / "data" / "table1_seed0_digits.json"
SCENARIO = ROOT / "scenarios" / "table1.toml"
PLANNERS = ("cre", "og", "random")
#: Relative tolerance in another numerical environment: rounding amplified by the closed loop.
RTOL_OTHER_ENVIRONMENT = 1e-2


def _environment() -> dict[str, object]:
    """This process's numeric environment, without the entries that do not key it."""
    return {k: v for k, v in numeric_env.fingerprint().items() if k not in ("cpu", "host")}


def _summaries() -> dict[str, dict[str, Any]]:
    config = load_scenario(SCENARIO).to_config()
    return {
        planner: {
            key: value
            for key, value in simulate.run(config, planner, 0).summary.items()
            if key not in TIMING_COLUMNS
        }
        for planner in PLANNERS
    }


def _encode(value: Any) -> Any:
    return value.hex() if isinstance(value, float) else value


_HEX_SPECIALS = ("nan", "inf", "-inf")


def _decode(value: Any) -> Any:
    """A stored float (its ``float.hex()``) back to the float; other values as stored."""
    if isinstance(value, str) and (value.startswith(("0x", "-0x")) or value in _HEX_SPECIALS):
        return float.fromhex(value)
    return value


@pytest.fixture(scope="module")
def stored() -> dict[str, Any]:
    doc: dict[str, Any] = json.loads(DIGITS.read_text())
    return doc


@pytest.fixture(scope="module")
def computed() -> dict[str, dict[str, Any]]:
    return _summaries()


@pytest.mark.parametrize("planner", PLANNERS)
def test_table1_seed0_summary_is_unchanged(
    stored: dict[str, Any], computed: dict[str, dict[str, Any]], planner: str
) -> None:
    expected = {k: _decode(v) for k, v in stored["runs"][planner].items()}
    got = computed[planner]
    assert set(got) == set(expected), "the summary's columns changed"
    same_environment = stored["environment"]["id"] == _environment()["id"]
    for key, want in expected.items():
        have = got[key]
        if isinstance(want, float) and math.isnan(want):
            assert isinstance(have, float) and math.isnan(have), key
        elif same_environment or not isinstance(want, float):
            assert have == want, f"{planner}.{key}: {have!r} != stored {want!r}"
        else:
            assert have == pytest.approx(want, rel=RTOL_OTHER_ENVIRONMENT, abs=1e-12), key


def main() -> None:
    """Regenerate the stored digits (only for a change meant to move the numbers)."""
    doc = {
        "what": "Table I (scenarios/table1.toml), seed index 0: every non-timing summary "
                "column of each planner, floats as float.hex()",
        "environment": _environment(),
        "runs": {p: {k: _encode(v) for k, v in row.items()} for p, row in _summaries().items()},
    }
    DIGITS.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {DIGITS}", file=sys.stderr)


if __name__ == "__main__":
    main()
