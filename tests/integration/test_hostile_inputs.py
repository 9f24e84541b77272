"""Inputs from others (#29): a scenario or results folder received from someone else cannot make
sensectl write outside ``--out`` (or the folder given), read outside it, or execute anything.

``report`` and ``view`` refuse, in one ``error:`` line naming the path and why, exit 2, with
nothing written (inside the folder or where its links lead): symbolic links that lead outside
the folder (a run folder, ``summary.json``, the tables, ``recording.rrd``, ``manifest.json``,
``summary.parquet``, ``.lock``, ``views/``, ``report/``, or a folder on the way), FIFOs, run
folders whose names hold a separator, a control character or a leading dot, and summaries
whose ``planner``, ``point`` or ``seed`` would build a path elsewhere. ``run`` and ``sweep``
refuse a scenario name that would leave ``--out`` (one line naming the field) and a folder
whose links lead outside it. A link that stays inside the folder is fine.
"""

from __future__ import annotations

import ast
import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from cli_helpers import QUICK, derived, invoke

from sensectl import results
from sensectl.recording.combined import VIEWS
from sensectl.safepath import NAME
from sensectl.scenario import load_scenario


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A flat sweep of quick.toml: cre and random, one seed, recorded (recording.rrd)."""
    folder = tmp_path_factory.mktemp("hostile")
    scenario = derived(folder, "quick", planners=["cre", "random"])
    out = folder / "base"
    done = invoke("sweep", scenario, "--seeds", "1", "--jobs", "2", "--record", "all", "--quiet",
                  "--out", out)
    assert done.exit_code == 0, done.output
    return out


@pytest.fixture
def folder(base: Path, tmp_path: Path) -> Path:
    """A fresh copy of :func:`base` to tamper with."""
    copy = tmp_path / "received"
    shutil.copytree(base, copy, symlinks=True)
    return copy


@pytest.fixture
def outside(tmp_path: Path) -> Path:
    """A folder outside the results folder (where a link may lead)."""
    path = tmp_path / "outside"
    path.mkdir()
    return path


def _tree(*roots: Path) -> dict[Path, tuple[bool, int, int]]:
    """Every entry below ``roots`` (links not followed): is it a link, its size and mtime."""
    out = {}
    for root in roots:
        for dirpath, dirs, files in os.walk(root):
            for name in (*dirs, *files):
                path = Path(dirpath) / name
                info = path.lstat()
                out[path] = (path.is_symlink(), info.st_size, info.st_mtime_ns)
    return out


def _one_error(done: Any, *fragments: str) -> str:
    assert done.exit_code == 2, done.output
    lines = [line for line in done.stderr.splitlines() if line.startswith("error: ")]
    assert len(lines) == 1 and "Traceback" not in done.output, done.stderr
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    return lines[0]


def _move_out(path: Path, outside: Path) -> Path:
    """Move ``path`` outside and leave a symbolic link to it in its place; the link."""
    target = outside / path.name
    shutil.move(path, target)
    path.symlink_to(target, target_is_directory=target.is_dir())
    return path


def _link_run_folder(root: Path, outside: Path) -> Path:
    return _move_out(results.run_dir(root, "cre", 0), outside)


def _link_planner_folder(root: Path, outside: Path) -> Path:  # a link on the way
    return _move_out(root / results.RUNS / "cre", outside)


def _link_file(name: str) -> Callable[[Path, Path], Path]:
    def tamper(root: Path, outside: Path) -> Path:
        return _move_out(results.run_dir(root, "cre", 0) / name, outside)
    return tamper


def _link_top(name: str) -> Callable[[Path, Path], Path]:
    def tamper(root: Path, outside: Path) -> Path:
        path = root / name
        if not path.exists():
            path.mkdir()
        return _move_out(path, outside)
    return tamper


def _link_to_etc(root: Path, outside: Path) -> Path:
    path = results.run_dir(root, "random", 0) / results.RUN_SUMMARY
    path.unlink()
    path.symlink_to("/etc/passwd")
    return path


LINKS = {
    "run-folder": _link_run_folder,
    "planner-folder-on-the-way": _link_planner_folder,
    "summary.json-to-etc-passwd": _link_to_etc,
    "summary.json": _link_file(results.RUN_SUMMARY),
    "timeseries.parquet": _link_file(results.TIMESERIES),
    "plan.parquet": _link_file(results.PLAN),
    "recording.rrd": _link_file("recording.rrd"),
    "manifest.json": _link_top(results.MANIFEST),
    "summary.parquet": _link_top(results.SUMMARY),
    "lock": _link_top(results.LOCK),
    "runs": _link_top(results.RUNS),
    "views": _link_top(VIEWS),
    "report": _link_top(results.REPORT),
}


@pytest.mark.parametrize("command", ["report", "view"])
@pytest.mark.parametrize("tamper", list(LINKS.values()), ids=list(LINKS))
def test_report_and_view_refuse_a_link_that_leads_outside_the_folder(
    folder: Path, outside: Path, command: str, tamper: Callable[[Path, Path], Path]
) -> None:
    link = tamper(folder, outside)
    before = _tree(folder, outside)
    line = _one_error(invoke(command, folder), f"{link}: a symbolic link to ",
                      "outside the results folder; refusing to read it")
    assert "\n" not in line
    assert _tree(folder, outside) == before, "something was written"


def test_view_of_one_run_refuses_a_recording_that_leads_outside(
    folder: Path, outside: Path
) -> None:
    link = _link_file("recording.rrd")(folder, outside)
    before = _tree(folder, outside)
    _one_error(invoke("view", link.parent), f"{link}: a symbolic link to ", "outside the results "
               "folder")
    assert _tree(folder, outside) == before


def test_view_of_a_run_folder_on_its_own_refuses_a_recording_that_leads_outside(
    folder: Path, outside: Path, tmp_path: Path
) -> None:
    alone = tmp_path / "alone"
    shutil.copytree(results.run_dir(folder, "cre", 0), alone)
    link = _move_out(alone / "recording.rrd", outside)
    _one_error(invoke("view", alone), f"{link}: a symbolic link to ")


def test_view_of_one_run_through_a_linked_run_folder_is_refused(
    folder: Path, outside: Path
) -> None:
    link = _link_run_folder(folder, outside)
    _one_error(invoke("view", link), f"{link}: a symbolic link to ")


def test_a_fifo_in_the_folder_is_refused_not_read(folder: Path) -> None:
    """A FIFO where a table should be would hang its reader."""
    table = results.run_dir(folder, "cre", 0) / results.TIMESERIES
    table.unlink()
    os.mkfifo(table)
    for command in ("report", "view"):
        _one_error(invoke(command, folder), f"{table}: not a file or a folder")


def _rename_run(folder: Path, planner: str) -> Path:
    target = folder / results.RUNS / planner
    (folder / results.RUNS / "cre").rename(target)
    return target


@pytest.mark.parametrize("command", ["report", "view"])
@pytest.mark.parametrize("planner, shown", [
    ("cr\ne", "cr\\ne"), (".hidden", ".hidden"), ("cr\x7fe", "cr\\x7fe"), ("c re", "c re"),
], ids=["newline", "leading-dot", "control-character", "space"])
def test_a_badly_named_run_folder_is_refused(
    folder: Path, command: str, planner: str, shown: str
) -> None:
    _rename_run(folder, planner)
    before = _tree(folder)
    line = _one_error(invoke(command, folder), f"{folder / results.RUNS}/{shown}: a folder name "
                      "that must use only letters, digits, '_', '.', '-' and not start with '.'")
    assert repr(planner) in line
    assert _tree(folder) == before


def _edit_summary(folder: Path, **changes: Any) -> Path:
    path = results.run_dir(folder, "cre", 0) / results.RUN_SUMMARY
    row = json.loads(path.read_text())
    row.update(changes)
    path.write_text(json.dumps(row))
    return path


@pytest.mark.parametrize("field, value, fragment", [
    ("planner", "../../../../outside", "planner must use only letters"),
    ("planner", "/etc", "planner must use only letters"),
    ("point", "p000/../../x", "point must use only letters"),
    ("point", "a\x00b", "point must use only letters, digits, '_', '.', '-' and not start with "
                        "'.', got 'a\\x00b'"),
    ("seed", "../x", "seed must be an integer >= 0, got '../x'"),
    ("seed", -1, "seed must be an integer >= 0, got -1"),
    ("a./../x", 1.0, "a column name that must use only letters"),
], ids=["planner-relative", "planner-absolute", "point-dots", "point-nul", "seed-text",
        "seed-negative", "column-name"])
def test_report_refuses_a_summary_whose_names_lead_elsewhere(
    folder: Path, field: str, value: Any, fragment: str
) -> None:
    path = _edit_summary(folder, **{field: value})
    before = _tree(folder)
    _one_error(invoke("report", folder), f"{path}: {fragment}", "refusing to read it")
    assert _tree(folder) == before


def test_report_refuses_a_summary_table_whose_names_lead_elsewhere(folder: Path) -> None:
    table = pd.read_parquet(folder / results.SUMMARY)
    table.loc[0, "planner"] = "../../x"
    table.to_parquet(folder / results.SUMMARY, index=False)
    _one_error(invoke("report", folder), f"{folder / results.SUMMARY}: column planner: must use")


def test_report_refuses_a_manifest_whose_scenario_name_leads_elsewhere(folder: Path) -> None:
    path = folder / results.MANIFEST
    manifest = json.loads(path.read_text())
    manifest["scenario"]["name"] = "../../x"
    path.write_text(json.dumps(manifest))
    _one_error(invoke("report", folder), f"{path}: scenario.name must use")
    _one_error(invoke("view", folder), "its scenario does not validate (name: must use")


def test_a_link_that_stays_inside_the_folder_is_fine(
    folder: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import sensectl.recording.combined as combined

    run = results.run_dir(folder, "cre", 0)
    kept = folder / "tables-kept-elsewhere-inside"
    kept.mkdir()
    shutil.move(run / results.TIMESERIES, kept / results.TIMESERIES)
    (run / results.TIMESERIES).symlink_to(Path("../../..") / kept.name / results.TIMESERIES)
    (run / "loop").symlink_to("..", target_is_directory=True)  # a loop: walked once
    calls: list[list[str]] = []
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(combined.subprocess, "Popen", lambda args, **_: calls.append(args))
    done = invoke("view", folder)
    assert done.exit_code == 0, done.output
    assert calls and calls[0][1:] == [str(folder / VIEWS / "seed-0.rrd")]
    done = invoke("report", folder)
    assert done.exit_code == 0, done.output
    assert "damaged" not in done.stderr, done.stderr


# --- run and sweep --------------------------------------------------------------------------

HOSTILE_NAMES = {
    "parent": "../escaped", "absolute": "/tmp/escaped", "separator": "a/b",
    "backslash": "a\\b", "nul": "a\x00b", "newline": "a\nb", "dots": "..",
    "leading-dot": ".hidden",
}


@pytest.mark.parametrize("command", ["run", "sweep"])
@pytest.mark.parametrize("name", list(HOSTILE_NAMES.values()), ids=list(HOSTILE_NAMES))
def test_run_and_sweep_refuse_a_scenario_name_that_leaves_out(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, command: str, name: str
) -> None:
    scenario = derived(tmp_path, "named", name=name)
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    _one_error(invoke(command, scenario), "name: must use only letters, digits, '_', '.', '-' "
               "and not start with '.' (it names the results folder), got " + repr(name))
    assert list(work.iterdir()) == [] and not Path("/tmp/escaped").exists()


def test_shipped_scenarios_names_and_grid_labels_are_names() -> None:
    for path in sorted(QUICK.parent.glob("*.toml")):
        scenario = load_scenario(path)
        assert NAME.fullmatch(scenario.name), path
        assert all(NAME.fullmatch(label) for label, _, _ in scenario.grid_points()), path


def test_grid_labels_and_planners_cannot_be_chosen(tmp_path: Path) -> None:
    """Grid labels are made by sensectl (p000, ...), never taken from the scenario; planners
    are names from a fixed list."""
    done = invoke("validate", derived(tmp_path, "label", sweep={"name": ["../x"]}))
    _one_error(done, "sweep.name: cannot be swept")
    _one_error(invoke("validate", derived(tmp_path, "planner", planners=["../x"])),
               "planners[0]: unknown planner '../x'")
    _one_error(invoke("run", QUICK, "--planner", "../x", "--out", tmp_path / "o"),
               "--planner: unknown planner '../x'")


@pytest.mark.parametrize("tamper", [_link_top(results.LOCK), _link_run_folder,
                                    _link_top(results.RUNS), _link_top(VIEWS)],
                         ids=["lock", "run-folder", "runs", "views"])
def test_sweep_into_a_folder_whose_links_lead_outside_is_refused(
    folder: Path, outside: Path, tamper: Callable[[Path, Path], Path]
) -> None:
    link = tamper(folder, outside)
    before = _tree(folder, outside)
    scenario = derived(folder.parent, "quick", planners=["cre", "random"])
    _one_error(invoke("sweep", scenario, "--seeds", "2", "--force", "--out", folder),
               f"--out: {link}: a symbolic link to ", "refusing to write into it")
    assert _tree(folder, outside) == before


# --- nothing from a folder is executed -------------------------------------------------------

#: Modules and calls that would run code stored in a file (unpickling, evaluating text).
_EXECUTING_MODULES = {"pickle", "cPickle", "dill", "cloudpickle", "joblib", "marshal", "shelve",
                      "yaml", "jsonpickle"}
_EXECUTING_CALLS = {"eval", "exec", "read_pickle"}


def test_nothing_read_from_a_folder_is_executed() -> None:
    """No sensectl module imports an unpickler or evaluates text: folders are read as JSON,
    Parquet (pyarrow) and Rerun files only; ``numpy.load`` (pickles) is not used either."""
    package = Path(results.__file__).parent
    found = []
    for path in sorted(package.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [alias.name.split(".")[0] for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module.split(".")[0]]
            elif isinstance(node, ast.Call):
                func = node.func
                name = func.id if isinstance(func, ast.Name) else (
                    func.attr if isinstance(func, ast.Attribute) else "")
                is_np_load = (isinstance(func, ast.Attribute) and func.attr == "load"
                              and isinstance(func.value, ast.Name) and func.value.id == "np")
                if name in _EXECUTING_CALLS or is_np_load:
                    found.append(f"{path.relative_to(package)}:{node.lineno}: {name}()")
                continue
            else:
                continue
            found += [f"{path.relative_to(package)}:{node.lineno}: import {n}" for n in names
                      if n in _EXECUTING_MODULES]
    assert found == []
