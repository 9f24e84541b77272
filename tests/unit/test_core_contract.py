"""The core keeps its promise (``sensectl/core/__init__.py``, ``docs/architecture.md``): numpy,
scipy and numba only, no files, no printing, no global state.

``tests/unit/test_layers.py`` checks which sensectl modules the core imports; this checks what
it does, from the source (``ast``) of every module below ``sensectl/core``:

* **imports**: third-party packages are numpy, scipy and numba only; no standard module that
  reaches files, the terminal, processes, the network or process-wide state
  (:data:`FORBIDDEN_MODULES`);
* **calls**: none of the builtins that read or write files or the terminal
  (:data:`IO_BUILTINS`), of numpy's file functions (:data:`NUMPY_FILE_FUNCTIONS`), of numpy's
  process-wide settings or its legacy global random generator;
* **global state**: no ``global`` statement; module level holds imports, definitions,
  docstrings and constants only: every value bound there (and every class attribute) is
  immutable by construction (:func:`_immutable`: numbers, strings, tuples of them, type
  aliases, and calls of :data:`IMMUTABLE_CONSTRUCTORS`, of the core's NamedTuples and frozen
  dataclasses, of the compile decorators and of ``functools``' caches); no statement runs at
  import for its effect (a call, a loop, an assignment to an attribute or an item).

A memoising decorator (``functools.lru_cache``) is allowed: it caches a pure function's result.
"""

from __future__ import annotations

import ast
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

CORE = Path(__file__).resolve().parents[2] / "sensectl" / "core"
MODULES = sorted(CORE.rglob("*.py"))

#: Third-party packages the core may import (its docstring: "numpy/scipy/numba only").
THIRD_PARTY = frozenset({"numpy", "scipy", "numba"})
#: Standard modules the core may not import, by what they reach.
FORBIDDEN_MODULES: dict[str, frozenset[str]] = {
    "files": frozenset({
        "os", "io", "pathlib", "shutil", "tempfile", "glob", "fileinput", "filecmp", "stat",
        "mmap", "zipfile", "tarfile", "gzip", "bz2", "lzma", "csv", "json", "pickle", "shelve",
        "marshal", "sqlite3", "dbm", "configparser", "tomllib", "plistlib",
    }),
    "the terminal": frozenset({
        "sys", "logging", "warnings", "pprint", "traceback", "getpass", "curses", "readline",
    }),
    "processes and the network": frozenset({
        "subprocess", "multiprocessing", "concurrent", "threading", "signal", "atexit",
        "socket", "ssl", "select", "selectors", "asyncio", "http", "urllib", "ftplib",
        "smtplib", "xmlrpc", "webbrowser",
    }),
    "process-wide state": frozenset({"random", "builtins", "importlib", "gc"}),
}
#: Builtins that read or write files or the terminal (or stop in a debugger).
IO_BUILTINS = frozenset({"open", "print", "input", "breakpoint"})
#: numpy functions (``np.NAME``) that read or write files; ``.tofile`` on any array.
NUMPY_FILE_FUNCTIONS = frozenset({
    "save", "savez", "savez_compressed", "savetxt", "load", "loadtxt", "genfromtxt", "fromfile",
    "fromregex", "memmap",
})
#: numpy functions (``np.NAME``) that change process-wide settings.
NUMPY_GLOBAL_SETTINGS = frozenset({
    "seterr", "seterrcall", "setbufsize", "set_printoptions", "set_string_function",
})
#: ``np.random.NAME`` that make a generator of its own; any other draws from (or seeds) the
#: legacy global one.
NUMPY_OWN_GENERATORS = frozenset({
    "default_rng", "Generator", "SeedSequence", "BitGenerator", "PCG64", "PCG64DXSM", "Philox",
    "SFC64", "MT19937",
})
#: Callables whose result is immutable (module-level constants may be built by them).
IMMUTABLE_CONSTRUCTORS = frozenset({
    "tuple", "frozenset", "range", "int", "float", "complex", "str", "bytes", "bool",
    "MappingProxyType", "TypeVar", "ParamSpec", "NewType",
})
#: Decorators that may be called at module level: compiled functions (``sensectl.core._jit``,
#: numba's own) and memoised ones.
FUNCTION_WRAPPERS = frozenset({"jit", "jit_inline", "njit", "cache", "lru_cache"})


def _callee(func: ast.expr) -> str:
    """The name a call calls: ``f``, ``mod.f`` and ``f(...)(...)`` give ``f``."""
    while isinstance(func, ast.Call):
        func = func.func
    if isinstance(func, ast.Name):
        return func.id
    if isinstance(func, ast.Attribute):
        return func.attr
    return ""


def _dotted(node: ast.expr) -> str:
    """``np.random.seed`` for that attribute chain, "" for anything else."""
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if not isinstance(node, ast.Name):
        return ""
    return ".".join([node.id, *reversed(parts)])


def _immutable_classes(trees: list[ast.Module]) -> frozenset[str]:
    """The core's NamedTuples and frozen dataclasses: constructing one gives a constant."""
    names = set()
    for tree in trees:
        for node in ast.walk(tree):
            if not isinstance(node, ast.ClassDef):
                continue
            if any(_callee(b) == "NamedTuple" for b in node.bases):
                names.add(node.name)
            for deco in node.decorator_list:
                if (isinstance(deco, ast.Call) and _callee(deco) == "dataclass"
                        and any(k.arg == "frozen" and isinstance(k.value, ast.Constant)
                                and k.value.value is True for k in deco.keywords)):
                    names.add(node.name)
    return frozenset(names)


IMMUTABLE_CLASSES = _immutable_classes([ast.parse(p.read_text()) for p in MODULES])


def _immutable(node: ast.expr | None, classes: frozenset[str] = IMMUTABLE_CLASSES) -> bool:
    """Whether the value of ``node`` is immutable by construction: a constant, a tuple of
    such, a name or attribute (what it names is checked where it is defined), a subscript (type
    aliases), a lambda, operators on such, or a call of an immutable constructor, of a
    NamedTuple or frozen dataclass of the core, or of a function wrapper. A list, dict or set
    (display or comprehension) and any other call are not."""
    if node is None:
        return True
    if isinstance(node, ast.Constant | ast.Name | ast.Attribute | ast.Subscript | ast.Lambda
                  | ast.JoinedStr):
        return True
    if isinstance(node, ast.Tuple):
        return all(_immutable(e, classes) for e in node.elts)
    if isinstance(node, ast.BinOp):
        return _immutable(node.left, classes) and _immutable(node.right, classes)
    if isinstance(node, ast.UnaryOp):
        return _immutable(node.operand, classes)
    if isinstance(node, ast.Call):
        name = _callee(node.func)
        return name in IMMUTABLE_CONSTRUCTORS or name in classes or name in FUNCTION_WRAPPERS
    return False


def _module_statements(body: list[ast.stmt]) -> Iterator[ast.stmt]:
    """The statements that run at import, into ``if``/``try`` blocks (``if TYPE_CHECKING:``)."""
    for stmt in body:
        if isinstance(stmt, ast.If):
            yield from _module_statements(stmt.body)
            yield from _module_statements(stmt.orelse)
        elif isinstance(stmt, ast.Try):
            for block in (stmt.body, *(h.body for h in stmt.handlers), stmt.orelse,
                          stmt.finalbody):
                yield from _module_statements(block)
        else:
            yield stmt


def _binding(stmt: ast.Assign | ast.AnnAssign, where: str, classes: frozenset[str]
             ) -> Iterator[str]:
    """What is wrong with a module-level or class-level assignment."""
    targets = stmt.targets if isinstance(stmt, ast.Assign) else [stmt.target]
    for target in targets:
        elts = target.elts if isinstance(target, ast.Tuple) else [target]
        if not all(isinstance(e, ast.Name) for e in elts):
            yield f"{where}: assigns to {ast.unparse(target)} (state outside the module)"
    if not _immutable(stmt.value, classes):
        value = ast.unparse(stmt.value) if stmt.value is not None else ""
        yield f"{where}: mutable value {value[:60]!r} (make it a tuple, frozenset, ...)"


def violations(source: str, name: str = "<source>") -> list[str]:
    """Every break of the promise in one module's ``source``, as ``name:line: what``."""
    tree = ast.parse(source)
    classes = IMMUTABLE_CLASSES | _immutable_classes([tree])
    found: list[str] = []

    def at(node: ast.AST) -> str:
        return f"{name}:{getattr(node, 'lineno', 0)}"

    for node in ast.walk(tree):
        if isinstance(node, ast.Import | ast.ImportFrom):
            modules = ([a.name for a in node.names] if isinstance(node, ast.Import)
                       else [node.module or ""] if node.level == 0 else [])
            for module in modules:
                top = module.split(".")[0]
                for reach, forbidden in FORBIDDEN_MODULES.items():
                    if top in forbidden:
                        found.append(f"{at(node)}: imports {module} ({reach})")
                if (top not in sys.stdlib_module_names and top not in THIRD_PARTY
                        and module != "sensectl.core" and not module.startswith("sensectl.core.")):
                    found.append(f"{at(node)}: imports {module} (numpy, scipy, numba only)")
        elif isinstance(node, ast.Global):
            found.append(f"{at(node)}: global {', '.join(node.names)}")
        elif isinstance(node, ast.Call):
            dotted = _dotted(node.func)
            head, _, rest = dotted.partition(".")
            numpy_name = rest if head in ("np", "numpy") else ""
            if isinstance(node.func, ast.Name) and node.func.id in IO_BUILTINS:
                found.append(f"{at(node)}: calls {node.func.id}()")
            elif numpy_name in NUMPY_FILE_FUNCTIONS or (
                    isinstance(node.func, ast.Attribute) and node.func.attr == "tofile"):
                found.append(f"{at(node)}: calls {dotted or 'tofile'}() (files)")
            elif numpy_name in NUMPY_GLOBAL_SETTINGS:
                found.append(f"{at(node)}: calls {dotted}() (process-wide settings)")
            elif (numpy_name.startswith("random.")
                  and numpy_name.split(".")[1] not in NUMPY_OWN_GENERATORS):
                found.append(f"{at(node)}: calls {dotted}() (numpy's global generator)")
        elif isinstance(node, ast.ClassDef):
            for stmt in node.body:
                if isinstance(stmt, ast.Assign | ast.AnnAssign):
                    found.extend(_binding(stmt, f"{at(stmt)} (class {node.name})", classes))

    for stmt in _module_statements(tree.body):
        if isinstance(stmt, ast.Assign | ast.AnnAssign):
            found.extend(_binding(stmt, at(stmt), classes))
        elif isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant):
            continue  # a docstring
        elif not isinstance(stmt, ast.Import | ast.ImportFrom | ast.FunctionDef
                            | ast.AsyncFunctionDef | ast.ClassDef):
            found.append(f"{at(stmt)}: {type(stmt).__name__.lower()} statement at module level "
                         f"(runs at import): {ast.unparse(stmt)[:60]!r}")
    return found


def test_the_core_has_modules() -> None:
    assert len(MODULES) > 20


@pytest.mark.parametrize("path", MODULES, ids=[p.relative_to(CORE).as_posix() for p in MODULES])
def test_no_files_no_printing_no_global_state(path: Path) -> None:
    assert violations(path.read_text(), path.relative_to(CORE).as_posix()) == []


# --- the check itself -------------------------------------------------------------------------

#: One violation each, as a core module might commit it.
BROKEN = {
    "print": "def f() -> None:\n    print('x')\n",
    "open": "def f(p):\n    with open(p) as fh:\n        return fh.read()\n",
    "import os": "import os\n",
    "from pathlib": "from pathlib import Path\n",
    "import logging": "import logging.handlers\n",
    "third party": "import pandas as pd\n",
    "np.save": "import numpy as np\ndef f(a):\n    np.save('a.npy', a)\n",
    "tofile": "def f(a):\n    a.tofile('a.bin')\n",
    "np.seterr": "import numpy as np\ndef f():\n    np.seterr(all='raise')\n",
    "legacy rng": "import numpy as np\ndef f():\n    return np.random.normal()\n",
    "global": "_N = 0\ndef f():\n    global _N\n    _N += 1\n",
    "module list": "CACHE = []\n",
    "module dict": "OPTIONS: dict[str, int] = {'a': 1}\n",
    "module set": "FLAGS = {'contract'}\n",
    "comprehension": "UNITS = {n: n for n in ('a', 'b')}\n",
    "array": "import numpy as np\nW = np.zeros(3)\n",
    "list product": "ROW = [0.0] * 3\n",
    "class attribute": "class A:\n    seen = []\n",
    "call at import": "import numba\nnumba.config.reload_config()\n",
    "attribute assignment": "import numpy as np\nnp.core.x = 1\n",
    "item assignment": "vars()['x'] = 1\n",
    "augmented assignment": "N = 0\nN += 1\n",
    "loop at import": "for k in range(3):\n    pass\n",
    "nested in if": "if True:\n    CACHE = {}\n",
}

#: What the rule allows (the kinds the core has).
ALLOWED = '''
"""docstring"""
from __future__ import annotations
import functools
import math
from typing import NamedTuple, TypeVar
import numpy as np
from numpy.typing import NDArray
from sensectl.core._jit import jit
_F = TypeVar("_F")
FloatArray = NDArray[np.float64]
Arg = tuple[int, ...] | None
RCOND = 1e-8
NEG = -1.0
NAME = "bearing"
ANGLE = True
A, B, C = range(3)
X, Y = 0, 1
NAMES: tuple[str, ...] = tuple(n for n in ("a", "b"))
KINDS = frozenset({"a"})
class Spec(NamedTuple):
    n: int
    tol: float = 1e-9
DEFAULT = Spec(3)
@functools.lru_cache(maxsize=32)
def nodes(n: int) -> tuple[float, ...]:
    return tuple(math.cos(k) for k in range(n))
@jit
def step(x: float) -> float:
    out = []
    out.append(x)
    return out[0]
def rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(seed)
'''


@pytest.mark.parametrize("source", BROKEN.values(), ids=BROKEN)
def test_the_check_finds_each_kind_of_violation(source: str) -> None:
    assert violations(source), source


def test_the_check_allows_constants_compiled_and_cached_functions() -> None:
    assert violations(ALLOWED) == []
