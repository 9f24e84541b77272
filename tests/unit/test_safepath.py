"""The name rule and the folder walk of :mod:`sensectl.safepath` (inputs from others, #29)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from sensectl import results
from sensectl.safepath import (
    UnsafeFolderError,
    check_results_folder,
    check_run_folder,
    name_problem,
    shown,
)


@pytest.mark.parametrize("name", ["quick", "fig2", "noise-sweep", "p000", "seed-12", "cre",
                                  "a.b", "actuation.scale", "x..y", "-x", "_"])
def test_names_that_stay_where_they_are_put_are_accepted(name: str) -> None:
    assert name_problem(name) is None


@pytest.mark.parametrize("name", ["", ".", "..", "...", ".hidden", "a/b", "../x", "/etc", "a\\b",
                                  "a\x00b", "a\nb", "a\tb", "a b", "é", "a:b", 3, None])
def test_names_that_could_lead_elsewhere_are_refused(name: object) -> None:
    problem = name_problem(name)
    assert problem is not None and "\n" not in problem and "\x00" not in problem


def test_shown_keeps_one_line_and_readable_text() -> None:
    assert shown("a\nb\x00c\x1b") == "a\\nb\\x00c\\x1b"
    assert shown("résumé/ü") == "résumé/ü"


def _folder(tmp_path: Path) -> Path:
    root = tmp_path / "root"
    (root / results.RUNS / "cre" / "seed-0").mkdir(parents=True)
    return root


def test_an_empty_or_fresh_folder_passes(tmp_path: Path) -> None:
    check_results_folder(tmp_path)
    check_results_folder(_folder(tmp_path))


def test_links_inside_pass_even_in_a_loop_or_dangling(tmp_path: Path) -> None:
    root = _folder(tmp_path)
    run = root / results.RUNS / "cre" / "seed-0"
    (run / "loop").symlink_to("../..", target_is_directory=True)
    (run / results.TIMESERIES).symlink_to("missing.parquet")
    check_results_folder(root)
    with pytest.raises(UnsafeFolderError, match="loop: a symbolic link to ../.., outside"):
        check_run_folder(run)  # a run folder on its own: the loop leads out of it
    (root / results.MANIFEST).write_text("{}")
    check_run_folder(run)  # in its results folder: inside


@pytest.mark.parametrize("target", ["../../../../elsewhere", "/", "../../../../root-twin"])
def test_a_link_out_is_refused_even_dangling_or_to_a_twin_prefix(
    tmp_path: Path, target: str
) -> None:
    root = _folder(tmp_path)
    (tmp_path / "root-twin").mkdir()  # shares the prefix "root": still outside
    link = root / results.RUNS / "cre" / "seed-0" / results.RUN_SUMMARY
    link.symlink_to(target)
    with pytest.raises(UnsafeFolderError, match="a symbolic link to .*, outside the results "
                                                "folder; refusing to read it$"):
        check_results_folder(root)


def test_a_results_folder_given_through_a_link_is_its_target(tmp_path: Path) -> None:
    root = _folder(tmp_path)
    alias = tmp_path / "alias"
    alias.symlink_to(root, target_is_directory=True)
    (root / results.RUNS / "cre" / "seed-0" / "back").symlink_to(
        Path(os.path.relpath(root, root / results.RUNS / "cre" / "seed-0")))
    check_results_folder(alias)
