"""benchmarks/ab.py's pure parts: figure classification, parsing, the median/ratio table.

No benchmark is run and nothing is timed.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path
from types import ModuleType

import pytest

AB_PATH = Path(__file__).resolve().parents[2] / "benchmarks" / "ab.py"


@pytest.fixture(scope="module")
def ab() -> ModuleType:
    spec = importlib.util.spec_from_file_location("benchmarks_ab", AB_PATH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look the module up
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    ("name", "kind"),
    [
        ("cre_cost_grad_ms", "time"),
        ("cre_cost_grad_ms_n9", "time"),
        ("cre_cost_grad_ms_squared_range", "time"),
        ("table1_cre_run_s", "time"),
        ("table1_cre_ms_per_planner_update", "time"),
        ("jit_compile_s", "time"),
        ("kernel_us", "time"),
        ("scale_runs_per_s", "time"),
        ("scale_unrecorded_runs_per_s", "time"),
        ("speedup_2_workers", "measured"),
        ("cre_cost_grad_ratio_n13", "measured"),
        ("parallel_efficiency", "measured"),
        ("sweep_peak_rss_mb", "measured"),
        ("preplan_value", "value"),
        ("optimum_distinct", "value"),
        ("sweep_seeds", "value"),
        ("table1_cre_planner_updates", "value"),
        ("table1_cre_status", "value"),
        ("horizon_steps", "value"),
    ],
)
def test_classify(ab: ModuleType, name: str, kind: str) -> None:
    assert ab.classify(name) == kind


def test_higher_is_better(ab: ModuleType) -> None:
    assert ab.higher_is_better("scale_runs_per_s")
    assert ab.higher_is_better("speedup_2_workers")
    assert ab.higher_is_better("parallel_efficiency")
    assert not ab.higher_is_better("table1_cre_run_s")
    assert not ab.higher_is_better("table1_cre_ms_per_planner_update")


def test_parse_figures_takes_the_json_line(ab: ModuleType) -> None:
    out = "a warning\n" + json.dumps({"x_ms": 1.5, "cpu": "EPYC"}) + "\n"
    assert ab.parse_figures(out) == {"x_ms": 1.5, "cpu": "EPYC"}
    with pytest.raises(ValueError):
        ab.parse_figures("no json here\n{broken")


def test_rows_medians_ratio_and_flags(ab: ModuleType) -> None:
    a = [
        {"cpu": "x", "date": "d1", "t_ms": 2.0, "n_updates": 10, "old_s": 1.0, "status": "ok"},
        {"cpu": "x", "date": "d2", "t_ms": 4.0, "n_updates": 10, "old_s": 1.2, "status": "ok"},
        {"cpu": "x", "date": "d3", "t_ms": 3.0, "n_updates": 10, "old_s": 1.1, "status": "ok"},
    ]
    b = [
        {"cpu": "x", "t_ms": 1.0, "n_updates": 11, "new_s": 5.0, "status": "ok"},
        {"cpu": "x", "t_ms": 2.0, "n_updates": 11, "new_s": 6.0, "status": "ok"},
        {"cpu": "x", "t_ms": 1.5, "n_updates": 12, "new_s": 7.0, "status": "ok"},
    ]
    rows = {row.name: row for row in ab.build_rows(a, b)}
    assert set(rows) == {"t_ms", "n_updates", "old_s", "status", "new_s"}  # meta keys left out
    t = rows["t_ms"]
    assert (t.median_a, t.median_b, t.ratio) == (3.0, 1.5, 0.5)
    assert not t.differs and t.note() == ""  # times are not compared for equality
    n = rows["n_updates"]
    assert n.kind == "value" and n.differs and n.varies == ["B"]
    assert "DIFFERS" in n.note() and "varies within B" in n.note()
    assert rows["status"].kind == "value" and not rows["status"].differs
    assert rows["old_s"].only == "a" and rows["old_s"].ratio is None
    assert rows["new_s"].only == "b" and "only in B" in rows["new_s"].note()
    d = t.as_dict()
    assert d["ratio_b_over_a"] == 0.5 and d["a"] == [2.0, 4.0, 3.0]


def test_rows_only_these_figures(ab: ModuleType) -> None:
    rows = ab.build_rows([{"a_ms": 1.0, "b_ms": 2.0}], [{"a_ms": 1.0, "b_ms": 1.0}],
                         only=["b_ms", "missing_s"])
    assert [r.name for r in rows] == ["b_ms", "missing_s"]
    assert rows[0].ratio == 0.5
    assert rows[1].note() == "in neither"


def test_value_that_changed_a_digit_differs(ab: ModuleType) -> None:
    (row,) = ab.build_rows([{"j_value": 18.99}], [{"j_value": 18.990000000000002}])
    assert row.differs


def test_format_table(ab: ModuleType) -> None:
    rows = ab.build_rows(
        [{"t_ms": 2.0, "j_value": 1.0}, {"t_ms": 4.0, "j_value": 1.0}],
        [{"t_ms": 1.0, "j_value": 2.0}, {"t_ms": 3.0, "j_value": 2.0}],
    )
    text = ab.format_table(rows, ["header line"])
    lines = text.splitlines()
    assert lines[0] == "header line"
    assert lines[1].split() == ["figure", "A", "median", "B", "median", "B/A", "A", "min-max",
                                "B", "min-max", "note"]
    t_line = next(line for line in lines if line.startswith("t_ms"))
    assert t_line.split() == ["t_ms", "3", "2", "0.667", "2-4", "1-3"]
    j_line = next(line for line in lines if line.startswith("j_value"))
    assert "DIFFERS" in j_line


def test_dependencies_and_options(ab: ModuleType, tmp_path: Path) -> None:
    (tmp_path / "pyproject.toml").write_text(
        '[project]\nname = "x"\ndependencies = ["scipy >= 1.13", "NumPy>=2.0"]\n'
    )
    assert ab.dependencies(tmp_path / "pyproject.toml") == ["numpy>=2.0", "scipy>=1.13"]
    help_text = "usage: run.py [-h] [--quick] [--json]\n  --no-jit   skip the JIT\n"
    assert ab.supported_options(help_text) == {"--quick", "--json", "--no-jit"}
