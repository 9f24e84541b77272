"""The layers point one way (``docs/architecture.md``): a module imports only from its own layer
and the layers below it, and only the recorders import the recording SDKs.

Imports are read from the source (``ast``), function-level imports included.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "sensectl"

#: Layers from the bottom up; a module belongs to the first layer whose prefix matches.
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("core", ("sensectl.core",)),
    ("models", ("sensectl.config", "sensectl.runresult", "sensectl.initial_paths",
                "sensectl.seeds",
                "sensectl.planners", "sensectl.preplanning", "sensectl.numeric_env",
                "sensectl.planner_registry")),
    ("simulation", ("sensectl.simulate", "sensectl.runlog")),
    ("orchestration", ("sensectl.scenario", "sensectl.scenario_errors",
                       "sensectl.scenario_sections", "sensectl.scenario_grid",
                       "sensectl.sweep", "sensectl.results",
                       "sensectl.recording", "sensectl.report", "sensectl.palette",
                       "sensectl.forkserver", "sensectl.warmup", "sensectl.safepath")),
    ("cli", ("sensectl.cli", "sensectl.cli_options")),
)
RANK = {name: i for i, (name, _) in enumerate(LAYERS)}
#: Third-party packages only the recorder modules may import.
RECORDING_SDKS = ("rerun", "mcap", "mcap_protobuf", "foxglove_schemas_protobuf")


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _layer(module: str) -> str | None:
    for name, prefixes in LAYERS:
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return name
    return None


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    out: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.extend(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append(node.module)
            out.extend(f"{node.module}.{alias.name}" for alias in node.names)
    return out


MODULES = sorted(PACKAGE.rglob("*.py"))


def test_every_module_has_a_layer() -> None:
    orphans = [_module_name(p) for p in MODULES if _layer(_module_name(p)) is None]
    assert orphans in ([], ["sensectl"]), orphans


@pytest.mark.parametrize("path", MODULES, ids=[_module_name(p) for p in MODULES])
def test_imports_point_down(path: Path) -> None:
    module = _module_name(path)
    layer = _layer(module)
    if layer is None:
        return
    for imported in _imports(path):
        target = _layer(imported)
        if imported.startswith("sensectl") and target is not None:
            assert RANK[target] <= RANK[layer], f"{module} ({layer}) imports {imported} ({target})"
        if imported.split(".")[0] in RECORDING_SDKS:
            assert module.startswith("sensectl.recording."), f"{module} imports {imported}"
