"""Where numba keeps the compiled kernels: outside the installed package (issue #20).

In a per-user cache folder keyed by the version (``sensectl.default_jit_cache_dir``), or the
folder ``NUMBA_CACHE_DIR`` names when the user sets one; every process of a sweep uses the same;
a cache that cannot be written costs one warning, not the run. The slow test installs the
package, runs, reinstalls it editable and runs again from outside the clone, as a user switching
install modes does (the kernel cache written into ``site-packages/sensectl`` used to survive the
uninstall and shadow the editable install).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from cli_helpers import QUICK, Tmpfs
from probe_worker import numba_cache_dir

import sensectl
from sensectl.config import RunConfig
from sensectl.sweep import DaskExecutor, ProcessExecutor, Task

PACKAGE = Path(sensectl.__file__).resolve().parent
CLONE = PACKAGE.parent
#: Compile one small kernel and say where the cache is.
COMPILE_ONE = ("import sensectl; from sensectl.core.angles import wrap; wrap(7.0); "
               "print(sensectl.JIT_CACHE_DIR)")


def python(code: str, env: dict[str, str], cwd: Path | None = None
           ) -> subprocess.CompletedProcess[str]:
    clean = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**clean, **env}, cwd=cwd, timeout=300)


def new_kernel_files(root: Path, since: float) -> list[Path]:
    return [p for p in root.rglob("*") if p.suffix in (".nbi", ".nbc")
            and p.stat().st_mtime >= since]


def test_the_kernel_cache_is_per_user_and_keyed_by_version(tmp_path: Path) -> None:
    start = time.time() - 1
    done = python(COMPILE_ONE, {"XDG_CACHE_HOME": str(tmp_path / "xdg")})
    assert done.returncode == 0, done.stderr
    expected = (tmp_path / "xdg" / "sensectl" / sensectl.__version__
                / f"numba-{sensectl.compiled_sources_digest()}")
    assert done.stdout.strip() == str(expected)
    assert list(expected.rglob("angles.wrap-*.nbi"))
    assert not new_kernel_files(PACKAGE, start)  # nothing written into the package
    assert done.stderr == ""


def test_numba_cache_dir_set_by_the_user_is_used(tmp_path: Path) -> None:
    mine = tmp_path / "mine"
    done = python(COMPILE_ONE, {"NUMBA_CACHE_DIR": str(mine)})
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == str(mine)
    assert list(mine.rglob("angles.wrap-*.nbi"))


def test_numba_imported_first_still_caches_outside_the_package(tmp_path: Path) -> None:
    start = time.time() - 1
    done = python("import numba; " + COMPILE_ONE, {"XDG_CACHE_HOME": str(tmp_path / "xdg")})
    assert done.returncode == 0, done.stderr
    assert list((tmp_path / "xdg").rglob("angles.wrap-*.nbi"))
    assert not new_kernel_files(PACKAGE, start)


def test_every_worker_of_a_sweep_uses_the_parents_cache() -> None:
    task = Task(planner="random", seed=0, config=RunConfig())
    pool = ProcessExecutor(1)
    try:
        assert pool.submit(numba_cache_dir, task).result(timeout=120) == str(
            sensectl.JIT_CACHE_DIR)
    finally:
        pool.close(cancel=True)
    pytest.importorskip("distributed")
    cluster = DaskExecutor(1)
    try:
        assert cluster.submit(numba_cache_dir, task).result(timeout=120) == str(
            sensectl.JIT_CACHE_DIR)
    finally:
        cluster.close(cancel=True)


def unwritable(tmp_path: Path, tmpfs: Tmpfs, how: str) -> Path:
    """A cache folder numba cannot write: a read-only file system (root), a read-only folder
    (others; root ignores the mode), or a path below a regular file (anyone)."""
    if how == "below-a-file":
        (tmp_path / "a-file").write_text("")
        return tmp_path / "a-file" / "cache"
    if os.geteuid() == 0:
        return tmpfs.mount("ro,size=64k") / "cache"
    folder = tmp_path / "read-only"
    folder.mkdir()
    folder.chmod(0o555)
    return folder / "cache"


#: COMPILE_ONE, then the same in a child process (which inherits the environment).
CHILD_TOO = COMPILE_ONE + f"""
import subprocess, sys
child = subprocess.run([sys.executable, "-c", {COMPILE_ONE!r}], capture_output=True, text=True)
assert child.returncode == 0, child.stderr
print(child.stdout.strip()); print(child.stderr, end="", file=sys.stderr)
"""


@pytest.mark.parametrize("how", ["read-only", "below-a-file"])
def test_an_unwritable_cache_warns_once_and_the_kernels_still_compile(
    tmp_path: Path, tmpfs: Tmpfs, how: str
) -> None:
    start = time.time() - 1
    cache = unwritable(tmp_path, tmpfs, how)
    done = python(CHILD_TOO, {"NUMBA_CACHE_DIR": str(cache)})
    assert done.returncode == 0, done.stderr
    lines = done.stderr.splitlines()
    assert len(lines) == 1, lines  # the child process inherits the choice, silently
    assert lines[0].startswith(f"warning: cannot write the compiled-kernel cache {cache} (")
    assert "compiling the kernels for this command only" in lines[0]
    assert "NUMBA_CACHE_DIR" in lines[0]
    parent, child = done.stdout.split()
    assert parent == child  # both processes used the same temporary folder ...
    assert not Path(parent).exists()  # ... removed when the command ended
    assert not new_kernel_files(PACKAGE, start)


def test_a_whole_run_loads_and_saves_kernels_only_in_the_cache_folder(tmp_path: Path) -> None:
    """A `sensectl run` (parent, fork server, worker) with the usual cache: every index numba
    loads or saves (its ``NUMBA_DEBUG_CACHE`` log) is in ``sensectl.JIT_CACHE_DIR``."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    done = subprocess.run([sys.executable, "-m", "sensectl.cli", "run", str(QUICK), "--planner",
                           "random", "--no-record", "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=300,
                          env={**env, "NUMBA_DEBUG_CACHE": "1"})
    assert done.returncode == 0, done.stderr
    used = [line.split(" from ", 1)[-1].split(" to ", 1)[-1].strip("'")
            for line in done.stdout.splitlines() if line.startswith("[cache] index")]
    assert used, done.stdout[-2000:]
    outside = [path for path in used if not Path(path).is_relative_to(sensectl.JIT_CACHE_DIR)]
    assert outside == []


def venv(path: Path) -> Path:
    """A virtual environment whose dependencies are this one's (a ``.pth`` entry), without
    sensectl; returns its site-packages."""
    subprocess.run([sys.executable, "-m", "venv", str(path)], check=True)
    python = path / "bin" / "python"
    site = Path(subprocess.run([python, "-c", "import sysconfig; print(sysconfig.get_paths()"
                                "['purelib'])"], capture_output=True, text=True,
                               check=True).stdout.strip())
    deps = [p for p in sys.path if p.endswith("site-packages")]
    (site / "_sensectl_test_deps.pth").write_text("\n".join(deps) + "\n")
    return site


def recorded(site: Path) -> set[Path]:
    """The files pip's RECORD lists for the installed sensectl."""
    (info,) = site.glob("sensectl-*.dist-info")
    return {(site / line.split(",")[0]).resolve()
            for line in (info / "RECORD").read_text().splitlines() if line}


@pytest.mark.slow
def test_install_run_reinstall_editable_and_run_again(tmp_path: Path) -> None:
    """`pip install .`, a run; `pip install -e .`, a run from outside the clone (~2 min: each
    install compiles the kernels once, in a fresh cache)."""
    source = tmp_path / "clone"
    shutil.copytree(CLONE, source, ignore=shutil.ignore_patterns(
        ".venv", ".git", "results", "__pycache__", "*.egg-info", "build", ".*_cache"))
    site = venv(tmp_path / "venv")
    bindir = tmp_path / "venv" / "bin"
    env = {k: v for k, v in os.environ.items()
           if k not in ("NUMBA_CACHE_DIR", "VIRTUAL_ENV", "PYTHONPATH")}
    env.update(XDG_CACHE_HOME=str(tmp_path / "xdg"), PATH=f"{bindir}:{env['PATH']}")
    outside = tmp_path / "elsewhere"
    outside.mkdir()

    def pip(*args: str) -> None:
        subprocess.run([bindir / "pip", "install", "--no-deps", "-q", *args], check=True,
                       env=env, cwd=outside, timeout=600)

    def run(out: str) -> None:
        done = subprocess.run([bindir / "sensectl", "run", str(source / "scenarios/quick.toml"),
                               "--planner", "random", "--no-record", "--out", out],
                              capture_output=True, text=True, env=env, cwd=outside, timeout=600)
        assert done.returncode == 0, done.stderr

    pip(str(source))
    run("first")
    files = {p.resolve() for p in (site / "sensectl").rglob("*") if p.is_file()}
    assert files - recorded(site) == set()  # the run added nothing pip does not know of
    assert list((tmp_path / "xdg" / "sensectl").rglob("*.nbi"))

    pip("-e", str(source))
    assert not (site / "sensectl").exists()  # the uninstall left nothing behind
    run("second")
    where = subprocess.run([bindir / "python", "-c", "import sensectl; print(sensectl.__file__)"],
                           capture_output=True, text=True, env=env, cwd=outside, check=True)
    assert Path(where.stdout.strip()) == source / "sensectl" / "__init__.py"
    assert not list((source / "sensectl").rglob("*.nbi"))


def test_the_cache_folder_changes_with_any_compiled_file(tmp_path: Path) -> None:
    """numba re-validates a function's cache against its own file only: a change to a callee in
    another file must lead to another folder (a copy of the package's compiled sources, edited)."""
    copy = tmp_path / "sensectl"
    shutil.copytree(PACKAGE / "core", copy / "core")
    (copy / "recording").mkdir()
    shutil.copy(PACKAGE / "recording" / "simplify.py", copy / "recording" / "simplify.py")
    digest = sensectl.compiled_sources_digest(copy)
    assert digest == sensectl.compiled_sources_digest(PACKAGE)
    callee = copy / "core" / "kernels" / "spline.py"  # called from law, riccati, gramian, ...
    callee.write_text(callee.read_text() + "\n# an edit\n")
    assert sensectl.compiled_sources_digest(copy) != digest
    (copy / "recording" / "simplify.py").unlink()
    assert sensectl.compiled_sources_digest(copy) not in (digest, "")
