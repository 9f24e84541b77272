"""The ``sensectl`` command line: thin Typer commands (parse -> validate -> call -> format errors).

Commands: ``validate``, ``schema``, ``run``, ``sweep``, ``report``, ``view`` (``docs/method.md``,
"Results contract"). stdout carries each command's result (tables, paths, JSON); progress bars,
notes and errors go to stderr. Exit codes: 0 success; 2 the command could not start (bad input,
an unusable output folder, an unreachable Dask scheduler, damaged files given to ``report`` or
``view``, a folder whose links or names lead outside it, :mod:`sensectl.safepath`): nothing is
written; 1 some run not ``ok`` (after all the others finished), or a fault
of the environment stopped the command after it started (disk full, a folder made read-only or
deleted, the Dask scheduler or every worker lost): finished runs are kept and the same command
resumes; 130 interrupted (Ctrl-C), 143 terminated (SIGTERM).

Every error is one ``error: ...`` line on stderr, never a traceback: :class:`_FaultReporting`
turns what the commands do not handle themselves into that line; ``--debug`` (anywhere on the
command line) or ``SENSECTL_DEBUG=1`` prints the traceback before it.

The work happens in :mod:`sensectl.sweep`; this module only turns options into a validated
:class:`~sensectl.cli_options.SweepOptions` (which names the options in its messages) and
results into text.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import sys
import threading
import traceback
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal, NoReturn

import typer
from typer.core import TyperGroup

if TYPE_CHECKING:
    from rich.console import Console

    from sensectl.cli_options import SweepOptions
    from sensectl.scenario import Scenario
    from sensectl.sweep import SweepOutcome, Task

#: Environment variable that, set to anything but "" or "0", shows tracebacks (as --debug does).
DEBUG_VARIABLE = "SENSECTL_DEBUG"
_DEBUG_FLAG = "--debug"


#: What the command line framework raises itself (exits, usage errors), and a closed output pipe
#: (`sensectl ... | head`: the framework then exits 1 without a word, as it does when the pipe
#: closes while it prints help): passed through.
_FRAMEWORK_EXCEPTIONS: tuple[type[BaseException], ...] = (
    typer.Exit, typer.Abort, KeyboardInterrupt, BrokenPipeError,
    *[c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException"],
)


def _debug() -> bool:
    """Whether this invocation shows tracebacks (``--debug`` or ``SENSECTL_DEBUG``)."""
    return os.environ.get(DEBUG_VARIABLE, "") not in ("", "0")


class _FaultReporting(TyperGroup):
    """The command group: ``--debug`` is accepted anywhere on the command line (it sets
    ``SENSECTL_DEBUG`` for the invocation), and an error no command handled becomes one
    ``error:`` line (exit 1) instead of a traceback."""

    def parse_args(self, ctx: Any, args: list[str]) -> list[str]:  # click.Context
        end = args.index("--") if "--" in args else len(args)
        if _DEBUG_FLAG in args[:end]:
            args = [a for a in args[:end] if a != _DEBUG_FLAG] + args[end:]
            previous = os.environ.get(DEBUG_VARIABLE)
            os.environ[DEBUG_VARIABLE] = "1"
            ctx.call_on_close(lambda: _restore_variable(DEBUG_VARIABLE, previous))
        return super().parse_args(ctx, args)

    def invoke(self, ctx: Any) -> Any:  # click.Context (typer vendors click)
        try:
            return super().invoke(ctx)
        except _FRAMEWORK_EXCEPTIONS:
            raise
        except Exception as exc:  # noqa: BLE001 - the last line of defence: never a traceback
            _fail(_unexpected(exc), code=1, exc=exc)


def _not_recorded(run: Path) -> str:
    """The line for a run folder without ``recording.rrd``: what to view instead (its seed side
    by side, from the tables) and how to record it."""
    from sensectl import results

    run = run.resolve()
    root = next((p for p in run.parents if (p / results.MANIFEST).is_file()), None)
    seed = run.name.removeprefix("seed-")
    runs = None if root is None else root / results.RUNS
    # (planner, seed) or (point, planner, seed) below runs/
    below = run.relative_to(runs).parts if runs is not None and run.is_relative_to(runs) else ()
    if root is None or not seed.isdigit() or len(below) not in (2, 3):
        return f"{run}: no recording.rrd (the run was not recorded, or is not finished)"
    point = f" --point {below[0]}" if len(below) == 3 else ""
    return (f"{run}: no recording.rrd: this run was not recorded (--record chose other seeds); "
            f"`sensectl view {root} --seed {seed}{point}` draws every planner of its seed from "
            f"their tables, and the sweep's command again with a --record that includes seed "
            f"{seed} records it (the same numbers)")


def _restore_variable(name: str, value: str | None) -> None:
    if value is None:
        os.environ.pop(name, None)
    else:
        os.environ[name] = value


def _unexpected(exc: Exception) -> str:
    """The line of an error no command expected: an ``OSError`` names the file and the fact,
    anything else is a bug."""
    if isinstance(exc, OSError):
        from sensectl.cli_options import write_fix
        from sensectl.sweep import os_error_fact

        where = f"{exc.filename}: " if exc.filename else ""
        return (f"{where}{os_error_fact(exc)}; {write_fix(exc)} and run the same command again "
                f"(--debug shows where it happened)")
    text = " ".join(str(exc).split())  # one line, whatever the message
    return (f"unexpected {type(exc).__name__}: {text} (a bug in sensectl? run the same command "
            f"with --debug, or {DEBUG_VARIABLE}=1, for the traceback, and report it)")


app = typer.Typer(
    name="sensectl",
    help="Optimal active sensing with process and measurement noise (Cognetti et al., ICRA 2018).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
    cls=_FaultReporting,
)


@app.callback()
def _main(
    debug: Annotated[bool, typer.Option(
        _DEBUG_FLAG, help=f"Print the traceback of an error (also {DEBUG_VARIABLE}=1); "
                          "accepted anywhere on the command line (default: off, an error is "
                          "one line).")] = False,
) -> None:
    """Optimal active sensing with process and measurement noise (Cognetti et al., ICRA 2018)."""

# Help strings give their defaults as "(default: ...)" (or Typer appends "[default: VALUE]"):
# the help is rich markup, and rich drops "[default: ...]" written into a help string as an
# unknown tag (tests/unit/test_cli_help.py).
ScenarioArg = Annotated[Path, typer.Argument(help="Scenario TOML file.", show_default=False)]
OutOpt = Annotated[
    Path | None,
    typer.Option("--out", "-o", help="Results folder (default: results/<scenario name> in "
                 "the current folder).", show_default=False),
]
RecordOpt = Annotated[
    str | None,
    typer.Option("--record", metavar="all|first:K|none",
                 help="Which runs keep their record (recording.rrd, recording.mcap and the plan "
                      "history plan.parquet): every run, every planner and grid point of the K "
                      "lowest seed indices, or none (every run keeps its summary and time "
                      "series; a wider choice later re-runs the runs it adds, with the same "
                      "numbers); default: the scenario's simulation.record (first:3 unless the "
                      "scenario sets it).",
                 show_default=False),
]
NoRecordOpt = Annotated[
    bool, typer.Option("--no-record", help="No records: the same as --record none (default: "
                       "off, --record decides).")
]


def _record_choice(record: str | None, no_record: bool) -> str | None:
    """``--record`` and its alias ``--no-record`` as one choice (``None``: the scenario's)."""
    if no_record and record is not None and record.strip().lower() != "none":
        _fail([f"--record: {record!r} contradicts --no-record (the same as --record none)"])
    return "none" if no_record else record
ForceOpt = Annotated[
    bool, typer.Option("--force", help="Replace results of another scenario in --out (default: "
                       "off, such a folder stops the command and nothing is written).")
]


class _Terminated(KeyboardInterrupt):
    """SIGTERM, handled like Ctrl-C (clean stop) but reported with exit code 143."""


def _error(message: str) -> None:
    typer.echo(f"error: {message}", err=True)


def _fail(messages: str | Sequence[str], code: int = 2,
          exc: BaseException | None = None) -> NoReturn:
    """Print one ``error:`` line per message and exit with ``code``; with ``--debug``, the
    traceback of ``exc`` first."""
    if exc is not None and _debug():
        traceback.print_exception(exc, file=sys.stderr)
    for message in [messages] if isinstance(messages, str) else messages:
        _error(message)
    raise typer.Exit(code)


def _stderr() -> Console:
    from rich.console import Console

    return Console(stderr=True, highlight=False)


def _load(path: Path) -> Scenario:
    """Load a scenario or exit 2 with one ``error:`` line per problem."""
    from sensectl.scenario import ScenarioError, load_scenario

    try:
        return load_scenario(path)
    except ScenarioError as exc:
        _fail(exc.problems)


def _options(names: dict[str, str] | None = None, **fields: Any) -> SweepOptions:
    """Build the validated options or exit 2 with one ``error: --option: problem`` line each.

    ``names`` overrides the option spelled for a field (``run`` says ``--seed``).
    """
    from sensectl.cli_options import OptionsError, sweep_options

    try:
        return sweep_options(names, **fields)
    except OptionsError as exc:
        _fail(exc.problems)


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM stops the sweep like Ctrl-C does (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        raise _Terminated()

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


#: What the first command after an install says, once, before it compiles the kernels (on a
#: 2-core AMD EPYC the compile takes about 90 s: ``benchmarks/run.py``'s ``jit_compile_s``).
COLD_CACHE_NOTE = ("note: compiling sensectl's kernels for this machine into {where} (once, "
                   "about 1-2 minutes on 2 cores; later commands start in seconds)")
#: The progress bar's description while the kernels compile (until the first run ends).
COMPILING = "compiling, once"


class RichProgress:
    """A rich progress bar on stderr: done/total, failures, elapsed, remaining. ``cold``: the
    kernel cache is empty (:func:`sensectl.jit_cache_is_cold`), so the first runs compile the
    kernels: one line says so when runs start, and the bar says it until the first run ends."""

    def __init__(self, console: Console, *, enabled: bool, label: str,
                 cold: bool = False) -> None:
        self.console = console
        self.enabled = enabled
        self.label = label
        self.cold = cold
        self._bar: Any = None
        self._task: Any = None
        self._failures = 0

    def start(self, total: int, done: int) -> None:
        if done == total:
            self.console.print(f"all {total} runs already done", markup=False)
        elif done:
            self.console.print(f"{done} of {total} runs already done: resuming", markup=False)
        if self.cold and done < total:
            import sensectl

            self.note(COLD_CACHE_NOTE.format(where=sensectl.JIT_CACHE_DIR))
        if not self.enabled or done == total:
            return
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self._bar = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("failures {task.fields[failures]}"),
            TextColumn("elapsed"),
            TimeElapsedColumn(),
            TextColumn("remaining"),
            TimeRemainingColumn(),
            console=self.console,
        )
        self._bar.start()
        label = f"{self.label} ({COMPILING})" if self.cold else self.label
        self._task = self._bar.add_task(label, total=total, completed=done, failures=0)

    def advance(self, task: Task, status: str) -> None:
        if status != "ok":
            self._failures += 1
        if self._bar is not None:
            self._bar.update(self._task, advance=1, failures=self._failures,
                             description=self.label)

    def note(self, message: str) -> None:
        self.console.print(message, markup=False, soft_wrap=True)  # one line: grep-able

    def stop(self) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.4g}"
    return str(value)


def _table(rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> str:
    """Whitespace-aligned text table with a header of column names (machine-readable)."""
    cells = [list(columns)] + [[_fmt(row.get(c, math.nan)) for c in columns] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(columns))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()
                     for r in cells)


def _err_pos(row: dict[str, Any]) -> float:
    try:
        return math.hypot(float(row["err_x"]), float(row["err_y"]))
    except (KeyError, TypeError, ValueError):
        return math.nan


def _execute(scenario: Scenario, options: SweepOptions, *, label: str, quiet: bool) -> SweepOutcome:
    """Run the sweep engine with a progress bar; map its errors to exit codes and to lines
    naming the options that fix them."""
    import sensectl
    from sensectl.cli_options import folder_problems, stopped_message
    from sensectl.sweep import SweepError, SweepStopped, run_sweep

    console = _stderr()
    progress = RichProgress(console, enabled=not quiet, label=label,
                            cold=sensectl.jit_cache_is_cold())
    try:
        with _sigterm_as_interrupt():
            return run_sweep(scenario, options, progress=progress)
    except SweepError as exc:
        _fail(folder_problems(exc), exc=exc)
    except SweepStopped as exc:
        progress.stop()
        _fail(stopped_message(exc), code=1, exc=exc)
    except KeyboardInterrupt as exc:
        progress.stop()
        console.print("interrupted: finished runs are kept; run the same command again to resume",
                      markup=False)
        raise typer.Exit(143 if isinstance(exc, _Terminated) else 130) from None


def _report_not_ok(outcome: SweepOutcome) -> None:
    not_ok = outcome.report.not_ok
    if not not_ok:
        return
    counts = ", ".join(f"{n} {status}" for status, n in sorted(outcome.report.statuses.items())
                       if status != "ok")
    typer.echo(f"{len(not_ok)} of {outcome.report.total} runs not ok ({counts}):", err=True)
    for label, status, reason in not_ok[:20]:
        typer.echo(f"  {label}: {status}" + (f": {reason}" if reason else ""), err=True)
    if len(not_ok) > 20:
        typer.echo(f"  ... and {len(not_ok) - 20} more (see summary.parquet)", err=True)


def _default_out(scenario: Scenario, out: Path | None) -> Path:
    return out if out is not None else Path("results") / scenario.name


# --- commands ---------------------------------------------------------------------------------


@app.command()
def validate(scenario: ScenarioArg) -> None:
    """Check a scenario file: exit 0 ("ok: NAME (N runs)") or 2 with one line per problem."""
    sc = _load(scenario)
    points = max(1, len(sc.grid_points()))
    typer.echo(f"ok: {sc.name} ({sc.seeds * len(sc.planners) * points} runs)")


@app.command()
def schema() -> None:
    """Print the JSON schema of scenario files."""
    from sensectl.scenario import scenario_json_schema

    typer.echo(json.dumps(scenario_json_schema(), indent=2))


@app.command()
def run(
    scenario: ScenarioArg,
    planner: Annotated[
        list[str] | None,
        typer.Option("--planner", "-p", help="Planner to run, repeatable (default: the "
                     "scenario's `planners`).", show_default=False),
    ] = None,
    seed: Annotated[int, typer.Option("--seed", help="Seed index k (0-based).")] = 0,
    out: OutOpt = None,
    record: RecordOpt = None,
    no_record: NoRecordOpt = False,
    force: ForceOpt = False,
) -> None:
    """Run each planner once on the base scenario (one seed) and print a summary table."""
    sc = _load(scenario)
    options = _options(
        {"seeds": "--seed"}, out=_default_out(sc, out), seeds=(seed,),
        planners=tuple(planner) if planner else None, use_grid=False,
        jobs=max(1, min(len(planner or sc.planners), os.cpu_count() or 1)),
        record=_record_choice(record, no_record), force=force, command=tuple(sys.argv),
    )
    if sc.grid_points():
        typer.echo("note: the [sweep] grid is ignored by `sensectl run` (the base scenario "
                   "runs); use `sensectl sweep` for the grid", err=True)
    outcome = _execute(sc, options, label=f"run {sc.name}", quiet=False)
    from sensectl.sweep import iter_rows

    rows = [dict(row, err_pos=_err_pos(row)) for row in iter_rows(outcome)]
    typer.echo(_table(rows, ("planner", "seed", "status", "info_lambda_min", "info_lambda_max",
                             "err_pos", *_map_columns(rows), "energy", "wall_s")))
    typer.echo(f"results: {outcome.root}", err=True)
    _report_not_ok(outcome)
    raise typer.Exit(outcome.exit_code)


@app.command()
def sweep(
    scenario: ScenarioArg,
    seeds: Annotated[
        int | None,
        typer.Option("--seeds", help="Seed indices 0..N-1 (default: the scenario's `seeds`).",
                     show_default=False),
    ] = None,
    jobs: Annotated[
        int | None,
        typer.Option("--jobs", "-j", help="Workers (default: the number of CPUs).",
                     show_default=False),
    ] = None,
    executor: Annotated[
        Literal["process", "dask"],
        typer.Option("--executor", help="Where runs execute: process (worker processes on this "
                                        "machine) or dask (a Dask cluster, see --scheduler)."),
    ] = "process",
    scheduler: Annotated[
        str | None,
        typer.Option("--scheduler", help="Dask scheduler address, tcp://HOST:PORT or "
                                           "tls://HOST:PORT (default: a local cluster).",
                     show_default=False),
    ] = None,
    connect_timeout: Annotated[
        float,
        typer.Option("--connect-timeout", metavar="SECONDS",
                     help="How long to wait for the Dask scheduler and a worker, at the start "
                          "and whenever they are lost."),
    ] = 10.0,
    tls_ca: Annotated[
        Path | None,
        typer.Option("--tls-ca", metavar="PEM", help="For a tls:// --scheduler: the CA "
                     "certificate that signed the cluster's certificates, with --tls-cert and "
                     "--tls-key (default: Dask's TLS configuration, distributed.comm.tls.*).",
                     show_default=False),
    ] = None,
    tls_cert: Annotated[
        Path | None,
        typer.Option("--tls-cert", metavar="PEM", help="This client's certificate, signed by "
                     "that CA (default: Dask's TLS configuration).", show_default=False),
    ] = None,
    tls_key: Annotated[
        Path | None,
        typer.Option("--tls-key", metavar="PEM", help="The unencrypted key of --tls-cert "
                     "(default: Dask's TLS configuration).", show_default=False),
    ] = None,
    out: OutOpt = None,
    record: RecordOpt = None,
    no_record: NoRecordOpt = False,
    force: ForceOpt = False,
    quiet: Annotated[bool, typer.Option(
        "--quiet", "-q", help="No progress bar (default: off, a progress bar on stderr).")
    ] = False,
) -> None:
    """Run seeds x grid points x planners, resuming what a previous sweep left undone."""
    sc = _load(scenario)
    if executor == "process":
        from sensectl import forkserver

        forkserver.start()  # its imports overlap ours (the sweep engine's, below)
    n_seeds = sc.seeds if seeds is None else seeds
    options = _options(
        out=_default_out(sc, out), seeds=tuple(range(max(n_seeds, 0))), use_grid=True,
        executor=executor, jobs=os.cpu_count() or 1 if jobs is None else jobs,
        scheduler=scheduler, connect_timeout=connect_timeout, tls_ca=tls_ca, tls_cert=tls_cert,
        tls_key=tls_key, record=_record_choice(record, no_record), force=force,
        command=tuple(sys.argv),
    )
    outcome = _execute(sc, options, label=f"sweep {sc.name}", quiet=quiet)
    _print_sweep_table(outcome)
    typer.echo(
        f"results: {outcome.root} ({outcome.report.total} runs: {outcome.report.ran} ran, "
        f"{outcome.report.skipped} already done)", err=True,
    )
    _report_not_ok(outcome)
    raise typer.Exit(outcome.exit_code)


#: The estimated markers' columns the run and sweep tables add when a run estimated any: the
#: landmarks' RMS position error [m] and the largest eigenvalue of their block of P [m^2].
MAP_COLUMNS = ("landmark_err_rms", "landmark_cov_lambda_max")


def _map_columns(rows: Sequence[dict[str, Any]]) -> tuple[str, ...]:
    """:data:`MAP_COLUMNS` when some row estimated markers (a finite map error), else none."""
    estimated = any(isinstance(r.get(MAP_COLUMNS[0]), float) and math.isfinite(r[MAP_COLUMNS[0]])
                    for r in rows)
    return MAP_COLUMNS if estimated else ()


def _print_sweep_table(outcome: SweepOutcome) -> None:
    """Per (point,) planner: runs, ok runs, medians of the ok runs' key metrics."""
    from sensectl.sweep import iter_rows

    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for row in iter_rows(outcome):
        point = row.get("point")
        key = (point if isinstance(point, str) else "", str(row["planner"]))
        groups.setdefault(key, []).append(row)

    def median(values: list[float]) -> float:
        values = sorted(v for v in values if not math.isnan(v))
        if not values:
            return math.nan
        mid = len(values) // 2
        return values[mid] if len(values) % 2 else 0.5 * (values[mid - 1] + values[mid])

    table = []
    mapped = _map_columns([r for rows in groups.values() for r in rows])
    for (point, planner), rows in sorted(groups.items()):
        ok = [r for r in rows if r.get("status") == "ok"]
        entry: dict[str, Any] = {"point": point, "planner": planner, "runs": len(rows),
                                 "ok": len(ok)}
        for column in ("info_lambda_min", "cov_lambda_max", *mapped):
            entry[f"median_{column}"] = median([float(r[column]) for r in ok])
        entry["median_err_pos"] = median([_err_pos(r) for r in ok])
        table.append(entry)
    columns = ["planner", "runs", "ok", "median_info_lambda_min", "median_cov_lambda_max",
               "median_err_pos", *(f"median_{c}" for c in mapped)]
    if any(e["point"] for e in table):
        columns.insert(0, "point")
    typer.echo(_table(table, columns))


@app.command()
def report(
    results_dir: Annotated[Path, typer.Argument(help="A results folder.", show_default=False)],
    fmt: Annotated[
        Literal["md", "html", "json"], typer.Option("--format", "-f", help="Report format.")
    ] = "md",
    figure_formats: Annotated[
        str,
        typer.Option("--figures", metavar="FORMATS",
                     help="Figure formats, comma-separated: png, pdf, svg (vector formats embed "
                          "their fonts). The report shows the PNG (the SVG if only vector "
                          "formats are asked; with pdf alone the PNG is written too)."),
    ] = "png",
    figure_width: Annotated[
        str,
        typer.Option("--figure-width", metavar="WIDTH",
                     help="Figure width: column (3.5 in, one column of a two-column paper), "
                          "page (7 in, both columns) or inches (2-20); several comma-separated "
                          "write the first into report/figures/ and each further one into "
                          "report/figures/<width>/."),
    ] = "page",
) -> None:
    """Build the report of a results folder; print its path (or its data as JSON).

    Writes report.md/.html/.json, stats.csv, figures/ (each with its data as CSV), tables/*.tex.
    """
    if not results_dir.is_dir():
        _fail(f"{results_dir}: no such results folder")
    from sensectl.report import ReportError, build_report

    try:
        output = build_report(results_dir, fmt, figure_formats=figure_formats,
                              figure_width=figure_width)
    except ReportError as exc:
        _fail(str(exc), exc=exc)
    except OSError as exc:
        from sensectl.cli_options import write_fix
        from sensectl.sweep import os_error_fact

        where = f" ({exc.filename})" if exc.filename else ""
        _fail(f"cannot write the report into {results_dir / 'report'}: {os_error_fact(exc)}"
              f"{where}; the previous report, if any, is unchanged; {write_fix(exc)} and run "
              "the same command again", code=1, exc=exc)
    for note in output.notes:
        typer.echo(f"warning: {note}", err=True)
    if fmt == "json":
        typer.echo(json.dumps(output.data, indent=2, default=str))
    else:
        typer.echo(str(output.path))


@app.command()
def view(
    folder: Annotated[Path, typer.Argument(
        help="A run folder (runs/.../seed-k), or a results folder: then every planner of "
             "--seed side by side.", show_default=False)],
    seed: Annotated[int | None, typer.Option(
        "--seed", help="With a results folder: the seed index whose planners are shown side "
                       "by side (default: 0).", show_default=False)] = None,
    point: Annotated[str | None, typer.Option(
        "--point", help="The grid point (p000, p001, ...): required with a grid sweep's "
                        "folder, unused otherwise.",
        show_default=False)] = None,
    web: Annotated[bool, typer.Option(
        "--web", help="Serve the recording to a browser (Rerun's web viewer) and print its "
                      "URL, instead of opening a window; Ctrl-C stops (default: off, a viewer "
                      "window opens).")] = False,
    web_port: Annotated[int, typer.Option(
        "--web-port", help="With --web: the web viewer's HTTP port (0: a free one).")] = 9090,
    grpc_port: Annotated[int, typer.Option(
        "--grpc-port", help="With --web: the port the recording is served on (0: a free "
                            "one).")] = 9876,
    bind: Annotated[str | None, typer.Option(
        "--bind", metavar="ADDR",
        help="With --web: the IP address both servers listen on (default: 127.0.0.1, this "
             "machine only; reach it from elsewhere over SSH). 0.0.0.0 (or ::) is every "
             "interface: anyone who reaches ADDR can then read the recording.",
        show_default=False)] = None,
) -> None:
    """Open a recording in the Rerun viewer: one run's, or every planner of one seed side by
    side (drawn from the run folders' tables, cached in DIR/views/)."""
    from sensectl.recording.combined import DEFAULT_BIND, bind_problem

    problems = [f"{option}: must be a port number 0-65535, not {port}"
                for option, port in (("--web-port", web_port), ("--grpc-port", grpc_port))
                if not 0 <= port <= 65535]
    if bind is not None and not web:
        problems.append("--bind: only with --web (a viewer window serves nothing to others)")
    elif bind is not None and (problem := bind_problem(bind)) is not None:
        problems.append(problem)
    if problems:
        _fail(problems)
    address = DEFAULT_BIND if bind is None else bind
    if not folder.is_dir():
        _fail(f"{folder}: no such run folder or results folder")
    one_run = (folder / "recording.rrd").is_file() or (folder / "summary.json").is_file()
    if one_run:
        _refuse_unsafe_run(folder)
        if seed is not None or point is not None:
            option = "--seed" if seed is not None else "--point"
            _fail(f"{option}: {folder} is one run's folder; give the results folder (the one "
                  "holding runs/) to see every planner of a seed side by side")
        if not (folder / "recording.rrd").is_file():
            _fail(_not_recorded(folder))
    from sensectl.recording.rerun import DamagedRecordingError, RecordingError

    try:
        if web:  # before anything is drawn: an address or port it cannot serve on writes nothing
            from sensectl.recording.combined import check_listen

            check_listen(address, web_port, grpc_port)
        if one_run:
            _view_run(folder, web=web, web_port=web_port, grpc_port=grpc_port, bind=address)
        else:
            _view_seed(folder, 0 if seed is None else seed, point, web=web, web_port=web_port,
                       grpc_port=grpc_port, bind=address)
    except DamagedRecordingError as exc:
        _fail(str(exc), exc=exc)
    except RecordingError as exc:
        from sensectl.recording.combined import ViewError

        _fail(str(exc), code=2 if isinstance(exc, ViewError) else 1, exc=exc)


def _refuse_unsafe_run(run_dir: Path) -> None:
    """Exit 2 with one line when the results folder of ``run_dir`` (or the run folder alone)
    holds a symbolic link leading outside it or a badly named folder
    (:func:`sensectl.safepath.check_run_folder`)."""
    from sensectl.safepath import UnsafeFolderError, check_run_folder

    try:
        check_run_folder(run_dir)
    except UnsafeFolderError as exc:
        _fail(str(exc), exc=exc)


def _view_run(run_dir: Path, *, web: bool, web_port: int, grpc_port: int, bind: str) -> None:
    from sensectl.recording.rerun import view as open_viewer

    if not web:
        open_viewer(run_dir)
        return
    from sensectl.recording.combined import run_recording
    from sensectl.recording.rerun import folder_blueprint

    _serve(run_recording(run_dir), None, web_port=web_port, grpc_port=grpc_port, bind=bind,
           layout=folder_blueprint(run_dir))


def _view_seed(root: Path, seed: int, point: str | None, *, web: bool, web_port: int,
               grpc_port: int, bind: str) -> None:
    from sensectl.recording.combined import combined_recording, spawn_viewer

    combined = combined_recording(root, seed, point)
    for note in combined.notes:
        typer.echo(f"warning: {note}", err=True)
    planners = ", ".join(run.planner for run in combined.runs.runs)
    typer.echo(f"{'drew' if combined.built else 'cached'}: {combined.path} ({planners})",
               err=True)
    if web:
        _serve(combined.path, combined.runs, web_port=web_port, grpc_port=grpc_port, bind=bind)
    else:
        spawn_viewer(combined.path)


def _serve(path: Path, runs: Any, *, web_port: int, grpc_port: int, bind: str,
           layout: Any = None) -> None:
    """Serve ``path`` to browsers on ``bind`` until Ctrl-C (or SIGTERM); the URL goes to stdout,
    a warning to stderr when ``bind`` is reachable from other machines."""
    import time

    from sensectl.recording.combined import is_loopback, is_wildcard, serve_web, url_host

    viewer = serve_web(path, runs, web_port=web_port, grpc_port=grpc_port, bind=bind,
                       layout=layout)
    try:
        typer.echo(viewer.url)
        ports = f"ports {viewer.web_port} and {viewer.grpc_port}"
        if is_loopback(bind):
            at = url_host(bind)
            how = (f"from another machine forward both ports: ssh -L {viewer.web_port}:{at}:"
                   f"{viewer.web_port} -L {viewer.grpc_port}:{at}:{viewer.grpc_port} HOST")
        else:
            every = " (every interface)" if is_wildcard(bind) else ""
            typer.echo(f"warning: --bind {bind}: listening on {bind}{every}, {ports}: anyone "
                       f"who can reach this machine there can read the recording", err=True)
            how = ("the URL names this machine by its host name; any name or address it is "
                   "reached by works" if is_wildcard(bind) else f"from machines that reach {bind}")
        typer.echo(f"serving {path} on {bind}, {ports}: open the URL above ({how}); Ctrl-C "
                   "stops", err=True)
        with _sigterm_as_interrupt():
            while True:
                time.sleep(3600)
    except KeyboardInterrupt:
        typer.echo("stopped serving", err=True)
    finally:
        viewer.close()


if __name__ == "__main__":  # pragma: no cover - `python -m sensectl.cli`
    app()
