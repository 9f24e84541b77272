"""A/B benchmark: the working tree against a revision, on the same machine, in the same run.

Usage (from the repository root)::

    .venv/bin/python benchmarks/ab.py REV                    # 3 rounds of benchmarks/run.py
    .venv/bin/python benchmarks/ab.py REV --quick --rounds 2 # run.py --quick, 2 rounds
    .venv/bin/python benchmarks/ab.py REV --figures cre_cost_grad_ms,table1_cre_run_s --json

Method. This machine is a shared VM whose speed drifts by up to ~1.8x within an hour
(``benchmarks/README.md``), so a figure measured today cannot be compared with one measured
yesterday, nor even with one measured ten minutes earlier. Instead both sides are measured here,
now, interleaved:

* A is ``REV`` (the baseline), exported with ``git archive REV | tar -x`` into a temporary folder
  (nothing is written into the repository: no worktree, no index lock). B is the working tree as
  it is (``HEAD`` plus any uncommitted changes, said so in the output).
* Each side runs its *own* ``benchmarks/run.py --json`` (so a side's figures are measured the way
  its code measures them) with the current interpreter, ``PYTHONPATH`` and the working folder set
  to the side's tree, so that ``import sensectl`` is that side's source (checked before
  measuring). That is only valid when the two ``pyproject.toml`` declare the same dependencies;
  otherwise (or with ``--venv``) A gets a scratch venv layered on the current one (a ``.pth``
  file), into which ``pip`` installs only REV's requirements the current venv does not satisfy.
* Each side has its own ``NUMBA_CACHE_DIR`` in the temporary folder, so compiled code never
  mixes, and is run once untimed first (that run compiles the kernels).
* Then A, B, A, B, ... for ``--rounds`` rounds, each run a fresh process. A slow drift of the
  machine then affects both sides alike, and the ratio B/A of the medians is the figure to read
  (the absolute medians and the min-max of each side are printed beside it: a wide range means
  the machine moved during the measurement).

``B/A < 1`` means the working tree is faster, for time figures (names ending in ``_ms``, ``_s``,
``_us``, or containing ``per_s``: throughputs, where higher is better, as for speed-ups and
efficiencies; such rows say so). Figures that are not measurements (counts, statuses, optimal
values J) are shown with their values and flagged when they differ between the sides (a numbers
change) or between the rounds of one side. Figures present on only one side are reported so.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import math
import os
import platform
import re
import shlex
import shutil
import site
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

ROOT = Path(__file__).resolve().parents[1]

#: Keys of run.py's JSON that describe the machine and the run, not the code (run.py's own list).
META_KEYS = frozenset({"cpu", "cores", "date", "python", "numpy", "numba", "load_average_1min"})
#: Name tokens of a time figure (``cre_cost_grad_ms_n9``, ``table1_cre_run_s``).
_TIME_TOKENS = frozenset({"ms", "s", "us"})
#: Name tokens of a measured figure that is not a time (derived from times, or a size).
_DERIVED_TOKENS = frozenset({"ratio", "speedup", "efficiency", "mb", "kb", "gb"})
#: Name tokens of a measured figure where higher is better.
_HIGHER_TOKENS = frozenset({"speedup", "efficiency"})

Kind = Literal["time", "measured", "value"]
Figures = dict[str, Any]


# --------------------------------------------------------------------------------------------
# pure parts: classification, parsing, the table
# --------------------------------------------------------------------------------------------


def classify(name: str) -> Kind:
    """``time`` (a duration or a throughput), ``measured`` (a ratio of times, a speed-up, a
    size: noisy, compared by ratio) or ``value`` (a count, a status, an optimal value: compared
    for equality).

    A time figure's name ends in ``_ms``, ``_s`` or ``_us`` or contains ``per_s``; the unit may
    also be followed by a qualifier (``cre_cost_grad_ms_n9``, ``table1_cre_ms_per_planner_update``),
    so the rule looks at the name's ``_``-separated tokens.
    """
    tokens = name.lower().split("_")
    if "per_s" in name.lower() or _TIME_TOKENS.intersection(tokens):
        return "time"
    if _DERIVED_TOKENS.intersection(tokens):
        return "measured"
    return "value"


def higher_is_better(name: str) -> bool:
    """Whether a larger value of this measured figure is the better one (throughput, speed-up)."""
    tokens = name.lower().split("_")
    return name.lower().endswith("per_s") or bool(_HIGHER_TOKENS.intersection(tokens))


def parse_figures(stdout: str) -> Figures:
    """The JSON object run.py ``--json`` printed: the last stdout line that is one."""
    for line in reversed(stdout.strip().splitlines()):
        line = line.strip()
        if line.startswith("{"):
            try:
                parsed = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(parsed, dict):
                return parsed
    raise ValueError("no JSON object in run.py's output")


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


@dataclasses.dataclass(frozen=True)
class Row:
    """One figure over the rounds of both sides."""

    name: str
    kind: Kind
    a: tuple[Any, ...]
    b: tuple[Any, ...]

    @property
    def only(self) -> Literal["a", "b"] | None:
        if self.a and not self.b:
            return "a"
        if self.b and not self.a:
            return "b"
        return None

    @staticmethod
    def _median(values: tuple[Any, ...]) -> float | None:
        numbers = [float(v) for v in values if _is_number(v) and math.isfinite(float(v))]
        return statistics.median(numbers) if numbers else None

    @property
    def median_a(self) -> float | None:
        return self._median(self.a)

    @property
    def median_b(self) -> float | None:
        return self._median(self.b)

    @property
    def ratio(self) -> float | None:
        """Median of B over median of A (``None`` where either is missing or A is 0)."""
        a, b = self.median_a, self.median_b
        if a is None or b is None or a == 0:
            return None
        return b / a

    @property
    def differs(self) -> bool:
        """A value figure whose values on the two sides are not the same set."""
        return self.kind == "value" and self.only is None and set(map(_key, self.a)) != set(
            map(_key, self.b)
        )

    @property
    def varies(self) -> list[str]:
        """The sides on which a value figure changed between rounds."""
        if self.kind != "value":
            return []
        return [side for side, vs in (("A", self.a), ("B", self.b)) if len(set(map(_key, vs))) > 1]

    def note(self) -> str:
        notes = []
        if not self.a and not self.b:
            notes.append("in neither")
        elif self.only == "a":
            notes.append("only in A")
        elif self.only == "b":
            notes.append("only in B")
        if self.differs:
            a, b = self.median_a, self.median_b
            if a is not None and b is not None and a != 0:
                notes.append(f"DIFFERS (B/A-1 = {(b - a) / abs(a):.2g})")
            else:
                notes.append("DIFFERS")
        notes.extend(f"varies within {side}" for side in self.varies)
        if self.kind != "value" and higher_is_better(self.name):
            notes.append("higher is better")
        return ", ".join(notes)

    def as_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "a": list(self.a),
            "b": list(self.b),
            "median_a": self.median_a,
            "median_b": self.median_b,
            "ratio_b_over_a": self.ratio,
            "only": self.only,
            "differs": self.differs,
            "varies": self.varies,
            "higher_is_better": self.kind != "value" and higher_is_better(self.name),
        }


def _key(value: object) -> str:
    """A hashable, exact form of a figure's value (floats by repr: a changed digit differs)."""
    return json.dumps(value, sort_keys=True)


def build_rows(
    runs_a: Sequence[Mapping[str, Any]],
    runs_b: Sequence[Mapping[str, Any]],
    only: Sequence[str] | None = None,
) -> list[Row]:
    """One row per figure in either side's runs (meta keys left out), in the order they first
    appear (A's, then B's new ones); ``only`` keeps those names, in its order."""
    names: list[str] = []
    for run in [*runs_a, *runs_b]:
        names.extend(k for k in run if k not in META_KEYS and k not in names)
    if only is not None:
        names = [n for n in only if n in names] + [n for n in only if n not in names]
    return [
        Row(
            name=name,
            kind=classify(name),
            a=tuple(run[name] for run in runs_a if name in run),
            b=tuple(run[name] for run in runs_b if name in run),
        )
        for name in names
    ]


def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if _is_number(value):
        return f"{value:.4g}"
    return str(value)


def _span(values: tuple[Any, ...]) -> str:
    numbers = [v for v in values if _is_number(v)]
    if not values:
        return "-"
    if len(numbers) != len(values):
        distinct = sorted(set(map(str, values)))
        return "/".join(distinct)
    return f"{_fmt(min(numbers))}-{_fmt(max(numbers))}"


def _shown(row: Row, side: tuple[Any, ...], median: float | None) -> str:
    if row.kind == "value" and side and not all(_is_number(v) for v in side):
        return "/".join(sorted(set(map(str, side))))
    if row.kind == "value" and side and len(set(map(_key, side))) == 1 and _is_number(side[0]):
        return f"{side[0]:.10g}"  # shown in full: a numbers change is visible
    return _fmt(median)


def format_table(rows: Sequence[Row], header: Sequence[str] = ()) -> str:
    """The table: figure, median of A and of B, B/A, min-max of each, notes."""
    titles = ("figure", "A median", "B median", "B/A", "A min-max", "B min-max", "note")
    body = [
        (
            row.name,
            _shown(row, row.a, row.median_a),
            _shown(row, row.b, row.median_b),
            "-" if row.ratio is None else f"{row.ratio:.3f}",
            _span(row.a),
            _span(row.b),
            row.note(),
        )
        for row in rows
    ]
    widths = [max(len(t), *(len(r[i]) for r in body)) if body else len(t)
              for i, t in enumerate(titles)]
    right = {1, 2, 3, 4, 5}

    def line(cells: Sequence[str]) -> str:
        padded = (
            c.rjust(w) if i in right else c.ljust(w)
            for i, (c, w) in enumerate(zip(cells, widths, strict=True))
        )
        return "  ".join(padded).rstrip()

    out = [*header, line(titles), "-" * len(line(titles))]
    out.extend(line(r) for r in body)
    return "\n".join(out)


def dependencies(pyproject: Path) -> list[str]:
    """``[project] dependencies`` of a pyproject.toml, normalised (sorted, spaces removed)."""
    with pyproject.open("rb") as fh:
        data = tomllib.load(fh)
    deps = data.get("project", {}).get("dependencies", [])
    return sorted(re.sub(r"\s+", "", str(d)).lower() for d in deps)


def supported_options(help_text: str) -> set[str]:
    """The ``--options`` an argparse help text names."""
    return set(re.findall(r"(?<![\w-])(--[a-zA-Z][\w-]*)", help_text))


# --------------------------------------------------------------------------------------------
# the two sides
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass
class Side:
    """What runs one side's benchmarks: its tree, interpreter and environment."""

    label: str  # "A" or "B"
    revision: str  # what the output names it by
    tree: Path
    python: Path
    env: dict[str, str]
    options: set[str] = dataclasses.field(default_factory=set)

    @property
    def run_py(self) -> Path:
        return self.tree / "benchmarks" / "run.py"

    def run(self, args: Sequence[str], timeout: float) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [str(self.python), *args], cwd=self.tree, env=self.env, capture_output=True,
            text=True, timeout=timeout, check=False,
        )


def git(*args: str) -> str:
    return subprocess.run(
        ["git", "-C", str(ROOT), "--no-optional-locks", *args], capture_output=True, text=True,
        check=True,
    ).stdout.strip()


def export(rev: str, dest: Path) -> None:
    """REV's tracked files into ``dest`` (``git archive | tar -x``: nothing written to .git)."""
    dest.mkdir(parents=True)
    archive = subprocess.Popen(
        ["git", "-C", str(ROOT), "archive", "--format=tar", rev], stdout=subprocess.PIPE
    )
    assert archive.stdout is not None
    subprocess.run(["tar", "-x", "-C", str(dest)], stdin=archive.stdout, check=True)
    archive.stdout.close()
    if archive.wait() != 0:
        raise RuntimeError(f"git archive {rev} failed")


def side_env(tree: Path, cache: Path) -> dict[str, str]:
    """The environment of a side's runs: its tree first on the path, its own kernel cache."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(tree), *filter(None, [os.environ.get("PYTHONPATH")])]
    )
    env["NUMBA_CACHE_DIR"] = str(cache)
    env.pop("PYTHONSTARTUP", None)
    return env


def scratch_venv(folder: Path, deps: Sequence[str]) -> Path:
    """A venv over the current one (a ``.pth`` puts its site-packages after the venv's own) with
    ``deps`` installed: pip adds only what the current venv does not satisfy. Its python."""
    subprocess.run([sys.executable, "-m", "venv", str(folder)], check=True)
    python = folder / "bin" / "python"
    own = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True, text=True, check=True,
    ).stdout.strip()
    current = [p for p in site.getsitepackages() if Path(p).is_dir()]
    (Path(own) / "_ab_current_venv.pth").write_text("\n".join(current) + "\n", encoding="utf-8")
    subprocess.run([str(python), "-m", "pip", "install", "--quiet", *deps], check=True)
    return python


def check_import(side: Side) -> None:
    """Fail unless ``import sensectl`` in a side's environment is that side's source."""
    proc = side.run(["-c", "import sensectl; print(sensectl.__file__)"], timeout=300)
    if proc.returncode != 0:
        raise RuntimeError(f"{side.label}: import sensectl failed:\n{proc.stderr[-2000:]}")
    where = Path(proc.stdout.strip().splitlines()[-1]).resolve()
    if not where.is_relative_to(side.tree.resolve()):
        raise RuntimeError(f"{side.label}: import sensectl resolves to {where}, not {side.tree}")


def run_args(side: Side, quick: bool, jit: bool, extra: Sequence[str]) -> list[str]:
    """run.py's arguments for a side, dropping (with a warning) the options it lacks."""
    wanted = ["--json", *(["--quick"] if quick else []), *([] if jit else ["--no-jit"])]
    if "--json" not in side.options:
        raise RuntimeError(f"{side.label} ({side.revision}): run.py has no --json")
    args = []
    for option in wanted:
        if option in side.options:
            args.append(option)
        else:
            warn(f"{side.label} ({side.revision}): run.py has no {option}; running without it")
    return [str(side.run_py), *args, *extra]


def warn(message: str) -> None:
    print(f"ab: {message}", file=sys.stderr, flush=True)


def measure(side: Side, args: Sequence[str], timeout: float, what: str) -> Figures:
    t0 = time.perf_counter()
    proc = side.run(args, timeout)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(
            f"{what}: {side.label} ({side.revision}) run.py exited {proc.returncode}:\n"
            f"{proc.stderr[-3000:]}"
        )
    figures = parse_figures(proc.stdout)
    load = figures.get("load_average_1min", "?")
    warn(f"{what}: {side.label} ({side.revision}) {wall:.1f} s, load {load}")
    return figures


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def working_tree_state() -> str:
    """``HEAD``'s short hash, with ``+changes`` when tracked files differ from it."""
    head = git("rev-parse", "--short", "HEAD")
    dirty = git("status", "--porcelain", "--untracked-files=no")
    return f"{head}+changes" if dirty else head


# --------------------------------------------------------------------------------------------
# main
# --------------------------------------------------------------------------------------------


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rev", help="the baseline revision A (the working tree is B)")
    parser.add_argument("--rounds", type=int, default=3, help="A, B rounds (default 3)")
    parser.add_argument("--quick", action="store_true", help="run.py --quick on both sides")
    parser.add_argument("--figures", default=None, metavar="NAME,NAME...",
                        help="only these figures in the table")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--keep", type=Path, default=None, metavar="DIR",
                        help="work in DIR and keep it (REV's tree, caches, raw runs)")
    parser.add_argument("--jit", action="store_true",
                        help="also the JIT figures (run.py without --no-jit)")
    parser.add_argument("--venv", action="store_true",
                        help="a scratch venv for REV even when the dependencies are the same")
    parser.add_argument("--run-args", default="", metavar="ARGS",
                        help="more arguments for both sides' run.py, e.g. '--seeds 8'")
    parser.add_argument("--timeout", type=float, default=3600.0,
                        help="seconds one run.py may take (default 3600)")
    args = parser.parse_args(argv)
    if args.rounds < 1:
        parser.error("--rounds must be at least 1")

    try:
        rev_short = git("rev-parse", "--short", f"{args.rev}^{{commit}}")
    except subprocess.CalledProcessError:
        parser.error(f"unknown revision {args.rev!r}")
    if args.keep is not None:
        args.keep.mkdir(parents=True, exist_ok=True)
        tmp = args.keep.resolve()
        if (tmp / "rev").exists():
            parser.error(f"{tmp / 'rev'} exists: --keep wants a new or empty folder")
    else:
        tmp = Path(tempfile.mkdtemp(prefix="sensectl-ab-"))
    load_before = os.getloadavg()
    started = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    notes: list[str] = []
    try:
        export(rev_short, tmp / "rev")
        a = Side("A", rev_short, tmp / "rev", Path(sys.executable),
                 side_env(tmp / "rev", tmp / "numba-cache-a"))
        b = Side("B", working_tree_state(), ROOT, Path(sys.executable),
                 side_env(ROOT, tmp / "numba-cache-b"))
        deps_a = dependencies(a.tree / "pyproject.toml")
        deps_b = dependencies(ROOT / "pyproject.toml")
        if deps_a != deps_b or args.venv:
            why = "--venv" if deps_a == deps_b else "its dependencies differ"
            notes.append(f"A runs in a scratch venv ({why})")
            warn(f"{notes[-1]}: installing into {tmp / 'venv'}")
            a.python = scratch_venv(tmp / "venv", deps_a)
        else:
            notes.append("A runs with the current venv (same dependencies), PYTHONPATH=REV's tree")
        extra = shlex.split(args.run_args)
        for side in (a, b):
            check_import(side)
            side.options = supported_options(side.run([str(side.run_py), "--help"], 300).stdout)
        cmd = {side.label: run_args(side, args.quick, args.jit, extra) for side in (a, b)}
        for side in (a, b):  # untimed: compiles the kernels into the side's cache
            measure(side, cmd[side.label], args.timeout, "warm-up")
        runs: dict[str, list[Figures]] = {"A": [], "B": []}
        for k in range(args.rounds):
            for side in (a, b):
                runs[side.label].append(
                    measure(side, cmd[side.label], args.timeout, f"round {k + 1}/{args.rounds}")
                )
        if args.keep is not None:
            (tmp / "runs.json").write_text(json.dumps(runs, indent=1), encoding="utf-8")
    finally:
        if args.keep is None:
            shutil.rmtree(tmp, ignore_errors=True)
    load_after = os.getloadavg()

    only = [n.strip() for n in args.figures.split(",") if n.strip()] if args.figures else None
    rows = build_rows(runs["A"], runs["B"], only)
    run_loads = {
        side: [r["load_average_1min"] for r in runs[side] if "load_average_1min" in r]
        for side in ("A", "B")
    }
    machine = {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "load_before": [round(x, 2) for x in load_before],
        "load_after": [round(x, 2) for x in load_after],
        "run_load_1min": run_loads,
        "date": started,
    }
    sides = {
        "A": {"revision": rev_short, "command": cmd["A"][1:], "tree": str(a.tree)},
        "B": {"revision": b.revision, "command": cmd["B"][1:], "tree": str(ROOT)},
    }
    if args.json:
        print(json.dumps({
            "machine": machine,
            "sides": sides,
            "rounds": args.rounds,
            "notes": notes,
            "figures": {row.name: row.as_dict() for row in rows},
        }))
        return 0
    loads = "/".join(f"{x:.2f}" for x in load_before), "/".join(f"{x:.2f}" for x in load_after)
    run_a, run_b = " ".join(cmd["A"][1:]), " ".join(cmd["B"][1:])
    commands = f"run.py {run_b}" if run_a == run_b else f"A: run.py {run_a}, B: run.py {run_b}"
    header = [
        f"A/B: A = {rev_short} (REV), B = {b.revision} (working tree); {args.rounds} rounds "
        f"A, B interleaved; {commands}",
        f"machine: {machine['cpu']}, {machine['cores']} cores; load (1/5/15 min) before "
        f"{loads[0]}, after {loads[1]}; {started}",
        *(f"note: {n}" for n in notes),
        "B/A < 1: B (the working tree) takes less time; medians over the rounds",
        "",
    ]
    print(format_table(rows, header))
    return 0


if __name__ == "__main__":
    sys.exit(main())
