"""The options of ``sensectl run`` / ``sensectl sweep``: validated once, at the edge, into the
sweep engine's :class:`~sensectl.sweep.SweepRequest`, with every message naming the option that
fixes it (``--seeds: ...``, ``--scheduler needs --executor dask``, ``--out: ...``).

:class:`SweepOptions` is a :class:`~sensectl.sweep.SweepRequest` validated by pydantic:
:func:`sweep_options` builds one or raises :class:`OptionsError` with one line per problem;
:func:`folder_problems` words the engine's errors that stop a sweep before it starts (exit 2)
and :func:`stopped_message` those that stop it after (exit 1), for the command line. The engine
itself knows no option names (and imports no pydantic).
"""

from __future__ import annotations

import importlib.util
from collections.abc import Mapping
from typing import Any

from pydantic import ConfigDict, ValidationError, field_validator, model_validator
from pydantic.dataclasses import dataclass

from sensectl.config import PLANNER_NAMES, parse_record
from sensectl.sweep import (
    FolderLockedError,
    FolderMismatchError,
    OutputFolderError,
    SchedulerUnreachableError,
    SweepError,
    SweepRequest,
    SweepStopped,
    TLSConfigError,
    check_output_dir,
)
from sensectl.sweep.tls import DASK_KEYS, uses_tls

#: Option spelled on the command line for each field (error messages).
OPTION_NAMES = {
    "out": "--out", "seeds": "--seeds", "planners": "--planner", "executor": "--executor",
    "jobs": "--jobs", "scheduler": "--scheduler", "record": "--record", "force": "--force",
    "connect_timeout": "--connect-timeout", "tls_ca": "--tls-ca", "tls_cert": "--tls-cert",
    "tls_key": "--tls-key",
}
#: The option of each TLS file (:data:`sensectl.sweep.tls.TLSRole`).
TLS_OPTIONS = {"ca": "--tls-ca", "cert": "--tls-cert", "key": "--tls-key"}


class OptionsError(Exception):
    """Bad options (exit code 2, nothing written): one ``--option: problem`` line each."""

    def __init__(self, problems: list[str]) -> None:
        self.problems = problems
        super().__init__("; ".join(problems))


@dataclass(frozen=True, kw_only=True, config=ConfigDict(extra="forbid"))
class SweepOptions(SweepRequest):
    """A :class:`~sensectl.sweep.SweepRequest` validated from the command line.

    ``seeds`` are the seed indices to run; ``planners`` default to the scenario's.
    """

    @field_validator("out")
    @classmethod
    def _out_writable(cls, value: Any) -> Any:
        problems = check_output_dir(value)
        if problems:
            raise ValueError("; ".join(problems))
        return value

    @field_validator("seeds")
    @classmethod
    def _seeds_nonnegative(cls, value: tuple[int, ...]) -> tuple[int, ...]:
        if not value:
            raise ValueError("at least one seed is needed")
        if any(k < 0 for k in value):
            raise ValueError("seed indices are 0-based and cannot be negative")
        if len(set(value)) != len(value):
            raise ValueError("seed indices repeat")
        return value

    @field_validator("planners")
    @classmethod
    def _known_planners(cls, value: tuple[str, ...] | None) -> tuple[str, ...] | None:
        if value is None:
            return None
        if not value:
            raise ValueError("at least one planner is needed")
        unknown = [p for p in value if p not in PLANNER_NAMES]
        if unknown:
            raise ValueError(
                f"unknown planner {', '.join(map(repr, unknown))} "
                f"(known: {', '.join(PLANNER_NAMES)})"
            )
        return tuple(dict.fromkeys(value))

    @field_validator("record")
    @classmethod
    def _record_choice(cls, value: bool | str | None) -> bool | str | None:
        if isinstance(value, str):
            parse_record(value)  # ValueError: the accepted forms
            return value.strip().lower()
        return value

    @field_validator("jobs")
    @classmethod
    def _at_least_one_job(cls, value: int) -> int:
        if value < 1:
            raise ValueError(f"at least one worker is needed (got {value})")
        return value

    @field_validator("connect_timeout")
    @classmethod
    def _positive_timeout(cls, value: float) -> float:
        if not value > 0:
            raise ValueError(f"must be a positive number of seconds (got {value:g})")
        return value

    @model_validator(mode="after")
    def _scheduler_needs_dask(self) -> SweepOptions:
        if self.scheduler is not None and self.executor != "dask":
            raise ValueError("--scheduler needs --executor dask")
        if self.executor == "dask" and importlib.util.find_spec("distributed") is None:
            raise ValueError("--executor dask needs Dask, which is not installed: "
                             "pip install 'sensectl[dask]'")
        return self

    @model_validator(mode="after")
    def _tls_files_together(self) -> SweepOptions:
        given = {"ca": self.tls_ca, "cert": self.tls_cert, "key": self.tls_key}
        if all(value is None for value in given.values()):
            return self
        missing = [TLS_OPTIONS[role] for role, value in given.items() if value is None]
        if missing:
            raise ValueError(f"--tls-ca, --tls-cert and --tls-key go together: "
                             f"{' and '.join(missing)} {'is' if len(missing) == 1 else 'are'} "
                             "missing")
        if not uses_tls(self.scheduler):
            got = (f"got {self.scheduler}" if self.scheduler is not None
                   else "none given: the local cluster does not use TLS")
            raise ValueError(f"--tls-ca, --tls-cert and --tls-key need a tls:// --scheduler "
                             f"({got})")
        return self


def sweep_options(names: Mapping[str, str] | None = None, **fields: Any) -> SweepOptions:
    """The validated options, or :class:`OptionsError` with one ``--option: problem`` line each.

    ``names`` overrides the option spelled for a field (``run`` says ``--seed``).
    """
    spelled = {**OPTION_NAMES, **(names or {})}
    try:
        return SweepOptions(**fields)
    except ValidationError as exc:
        lines = []
        for err in exc.errors():
            field = str(err["loc"][0]) if err["loc"] else ""
            name = spelled.get(field, field)
            message = str(err["msg"]).removeprefix("Value error, ")
            lines.append(f"{name}: {message}" if name else message)
        raise OptionsError(lines) from None


def folder_problems(exc: SweepError) -> list[str]:
    """The lines a :class:`~sensectl.sweep.SweepError` prints, with the options that fix it."""
    if isinstance(exc, OutputFolderError):
        return [f"--out: {problem}" for problem in exc.problems]
    if isinstance(exc, FolderLockedError):
        return [f"{exc}; wait for it to finish or choose another --out"]
    if isinstance(exc, FolderMismatchError):
        hint = " (`sensectl run` ignores the grid, `sensectl sweep` uses it)" if exc.layouts else ""
        return [f"--out: {exc}{hint}; use --force to replace them or choose another --out"]
    if isinstance(exc, SchedulerUnreachableError):
        return [f"--scheduler: {exc}; nothing was written. {_SCHEDULER_FIXES[exc.kind]}"]
    if isinstance(exc, TLSConfigError):
        return [_tls_problem(exc)]
    return list(exc.problems)


def _tls_problem(exc: TLSConfigError) -> str:
    """The line of a :class:`~sensectl.sweep.TLSConfigError`: the option of the file at fault
    (``--scheduler`` for the Dask configuration's), and how to give certificates when none
    are."""
    if exc.kind == "file" and exc.role is not None and exc.setting is None:
        return f"{TLS_OPTIONS[exc.role]}: {exc}; nothing was written"
    if exc.kind == "missing":
        ca, cert, key = DASK_KEYS.values()
        return (f"--scheduler: {exc}; nothing was written. Give --tls-ca, --tls-cert and "
                f"--tls-key, or set {ca}, {cert} and {key} in the Dask configuration")
    return f"--scheduler: {exc}; nothing was written"


#: What to do about a Dask scheduler that cannot be used (``SchedulerUnreachableError.kind``).
_SCHEDULER_FIXES = {
    "address": "Give it as tcp://HOST:PORT (tls://HOST:PORT for a TLS scheduler)",
    "unreachable": "Check the address and that the scheduler runs, or wait longer with "
                   "--connect-timeout",
    "not-dask": "Check the address: the scheduler's own port (8786 unless set), not its "
                "dashboard's",
    "idle": "Start a worker (`dask worker ADDRESS`), or wait longer with --connect-timeout",
    "tls": "Check that --tls-ca (or distributed.comm.tls.ca-file) is the CA that signed the "
           "scheduler's certificate and that the scheduler's CA signed --tls-cert",
}


#: What to do before resuming, per kind of fault (``SweepStopped.kind``).
_FIXES = {
    "space": "free some space (or raise the quota), then ",
    "access": "make it writable again, then ",
    "cluster": "once the scheduler and a worker are back, ",
    "io": "",
}


def write_fix(exc: OSError) -> str:
    """What to do about a write that failed with ``exc``, as the start of a sentence."""
    from sensectl.sweep.faults import write_fault

    return {"space": "free some space (or raise the quota)",
            "access": "make it writable"}.get(write_fault(exc), "fix that")


def stopped_message(exc: SweepStopped) -> str:
    """The line a sweep stopped by its environment prints (exit 1): what happened, what is
    kept, what to do."""
    if exc.kind == "deleted":
        return (f"{exc.fact}: the {exc.finished} of {exc.total} runs that had finished went with "
                "it; the same command starts again")
    if exc.kind == "moved":
        there = f" (or resume there with --out {exc.path})" if exc.path is not None else ""
        return (f"{exc.fact}: {exc.finished} of {exc.total} runs finished and are kept in it; "
                f"move it back and run the same command to resume{there}")
    if exc.kind == "cluster":
        return (f"{exc.fact}: {exc.finished} of {exc.total} runs finished and are kept; "
                f"{_FIXES['cluster']}run the same command to resume")
    return (f"{exc.fact}: {exc.finished} of {exc.total} runs finished and are kept, nothing "
            f"partial; {_FIXES[exc.kind]}run the same command to resume")
