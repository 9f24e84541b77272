"""``sensectl view DIR --seed K [--point P] [--web]``: every planner of one seed side by side.

The recording is drawn from the run folders' tables (read back here with Rerun's own reader
and compared with the tables), cached in ``DIR/views/`` and drawn again when a run changes.
``--web`` is checked in a real headless Chromium: the page loads Rerun's web viewer, the viewer
starts, receives the recording over gRPC and draws every planner in its colour.
"""

from __future__ import annotations

import ipaddress
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.parse
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from chromium import DevTools, needs_chromium, resolver_flag
from cli_helpers import QUICK, derived, invoke

from sensectl import palette, results
from sensectl.recording.combined import VIEWS, combined_recording

#: Seconds the web viewer may take to start and take in the recording (about 5 s here).
VIEWER_TIMEOUT_S = 90
#: Fraction of the recording's bytes the browser must receive over gRPC (it received 92 %: the
#: file's own framing and footer are not sent).
RECEIVED_FRACTION = 0.5
#: How far a drawn pixel may be from a planner's colour, per channel (anti-aliasing, blending).
COLOR_TOLERANCE = 24
#: Pixels of each planner's colour the viewer must draw (its trajectory, plots and legend draw
#: thousands).
MIN_PIXELS = 200
#: Seconds a connection to a listening port on this machine may take (it takes microseconds).
CONNECT_TIMEOUT_S = 2.0
#: An address that is no machine's (TEST-NET-3, RFC 5737): nothing here can listen on it.
NOT_THIS_MACHINE = "203.0.113.7"


@pytest.fixture(scope="module")
def flat(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A quick sweep, 2 seeds x cre, og, random: seed 0 recorded (its plan history kept),
    seed 1 not."""
    out = tmp_path_factory.mktemp("view") / "flat"
    done = invoke("sweep", QUICK, "--seeds", "2", "--jobs", "2", "--record", "first:1",
                  "--quiet", "--out", out)
    assert done.exit_code == 0, done.output
    return out


@pytest.fixture(scope="module")
def grid(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A grid sweep: two points of quick.toml, one seed, no recordings."""
    base = tmp_path_factory.mktemp("view-grid")
    scenario = derived(base, "grid", sweep={"actuation.scale": [1.0, 2.0]}, planners=["cre", "og"])
    out = base / "out"
    done = invoke("sweep", scenario, "--seeds", "1", "--jobs", "2", "--no-record", "--quiet",
                  "--out", out)
    assert done.exit_code == 0, done.output
    return out


def _chunks(path: Path) -> list[Any]:
    """Every chunk of a Rerun file (Rerun's own reader)."""
    from rerun.chunk import RrdReader

    return list(RrdReader(path).stream().to_chunks())


def _entity(chunk: Any) -> str:
    return str(chunk.entity_path).lstrip("/")


def test_the_side_by_side_recording_holds_every_planner_and_the_tables_values(
    flat: Path,
) -> None:
    combined = combined_recording(flat, 1)
    assert combined.built and combined.path == flat / VIEWS / "seed-1.rrd"
    assert [run.planner for run in combined.runs.runs] == ["cre", "og", "random"]
    chunks = _chunks(combined.path)
    paths = {_entity(c) for c in chunks}
    planned = {_entity(c) for c in _chunks(combined_recording(flat, 0).path)}
    for planner in ("cre", "og", "random"):
        for entity in ("map/{p}/truth/trail", "map/{p}/estimate/covariance",
                       "plots/info_lambda_min/{p}", "plots/position_error/{p}",
                       "plots/energy/{p}"):
            assert entity.format(p=planner) in paths, (entity, sorted(paths))
        # the planned path: from the plan history, which only recorded runs (seed 0) keep
        assert f"map/{planner}/plan/spline" in planned
        assert f"map/{planner}/plan/spline" not in paths
    # the plotted lambda_min is the table's, bit for bit, at every step
    ts = pd.read_parquet(results.run_dir(flat, "og", 1) / results.TIMESERIES)
    plotted = _scalars(chunks, "plots/info_lambda_min/og")
    np.testing.assert_array_equal(plotted, ts["info_lambda_min"].to_numpy())


def _scalars(chunks: list[Any], entity: str) -> np.ndarray:
    """The scalar values of ``entity`` in step order."""
    values: list[float] = []
    steps: list[int] = []
    for chunk in chunks:
        if _entity(chunk) != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        values += [v[0] for v in batch.column("Scalars:scalars").to_pylist()]
        steps += batch.column("step").to_pylist()
    assert values, f"no scalars of {entity}"
    return np.asarray(values, dtype=np.float64)[np.argsort(steps, kind="stable")]


def test_the_recording_is_cached_and_drawn_again_when_a_run_changes(flat: Path) -> None:
    for cached in (flat / VIEWS).glob("seed-0.*"):  # drawn by an earlier test
        cached.unlink()
    first = combined_recording(flat, 0)
    again = combined_recording(flat, 0)
    assert first.built and not again.built and again.path == first.path
    stamp = first.path.stat().st_mtime_ns
    table = results.run_dir(flat, "cre", 0) / results.PLAN
    os.utime(table, ns=(time.time_ns(), time.time_ns()))  # a resumed sweep rewrote the run
    redrawn = combined_recording(flat, 0)
    assert redrawn.built and redrawn.path.stat().st_mtime_ns != stamp
    assert not list((flat / VIEWS).glob("*.tmp")), "a temporary file was left behind"


def test_view_opens_the_combined_recording_in_the_viewer(
    flat: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import sensectl.recording.combined as combined

    calls: list[list[str]] = []
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(combined.subprocess, "Popen", lambda args, **_: calls.append(args))
    done = invoke("view", flat, "--seed", "1")
    assert done.exit_code == 0, done.output
    assert calls and calls[0][1:] == [str(flat / VIEWS / "seed-1.rrd")]
    assert "(cre, og, random)" in done.stderr


def test_a_grid_point_is_drawn_from_its_own_runs(grid: Path) -> None:
    shown = combined_recording(grid, 0, "p001")
    assert shown.path == grid / VIEWS / "p001" / "seed-0.rrd"
    assert [run.planner for run in shown.runs.runs] == ["cre", "og"]
    assert shown.runs.label == "quick / p001 / seed 0"
    assert all(run.folder.parent.parent.name == "p001" for run in shown.runs.runs)


@pytest.mark.parametrize("args, fragment", [
    (("--seed", "7"), "--seed: no finished run of seed 7"),
    (("--seed", "0", "--point", "p000"), "--point: {root} has no grid"),
    ((), "not a results folder"),
    (("--seed", "0", "--web-port", "-1"), "--web-port: must be a port number"),
    (("--seed", "0", "--web", "--bind", "everywhere"), "--bind: must be an IP address"),
    (("--seed", "0", "--web", "--bind", NOT_THIS_MACHINE, "--web-port", "0", "--grpc-port", "0"),
     f"--bind: cannot listen on {NOT_THIS_MACHINE}"),
    (("--seed", "0", "--bind", "0.0.0.0"), "--bind: only with --web"),
], ids=["no-such-seed", "point-on-a-flat-folder", "not-a-results-folder", "bad-port",
        "bind-not-an-address", "bind-not-this-machine", "bind-without-web"])
def test_bad_input_is_one_error_line_and_writes_nothing(
    flat: Path, tmp_path: Path, args: tuple[str, ...], fragment: str
) -> None:
    root = tmp_path if fragment == "not a results folder" else flat
    shutil.rmtree(flat / VIEWS, ignore_errors=True)  # a recording drawn now would show
    before = sorted(p.relative_to(root) for p in root.rglob("*"))
    done = invoke("view", root, *args)
    _assert_one_error(done, fragment.format(root=root))
    assert sorted(p.relative_to(root) for p in root.rglob("*")) == before


@pytest.mark.parametrize("args, fragment", [
    (("--seed", "0"), "--point: {root} is a grid sweep: name a point with --point (p000, p001)"),
    (("--seed", "0", "--point", "p009"), "--point: no point p009 in {root}"),
], ids=["point-missing", "unknown-point"])
def test_a_grid_sweep_needs_a_point_that_exists(
    grid: Path, args: tuple[str, ...], fragment: str
) -> None:
    _assert_one_error(invoke("view", grid, *args), fragment.format(root=grid))


def test_seed_on_a_run_folder_says_to_give_the_results_folder(flat: Path) -> None:
    _assert_one_error(invoke("view", results.run_dir(flat, "og", 0), "--seed", "0"),
                      "--seed:", "give the results folder")


def _assert_one_error(done: Any, *fragments: str) -> None:
    assert done.exit_code == 2, done.output
    lines = [line for line in done.stderr.splitlines() if line.startswith("error: ")]
    assert len(lines) == 1 and "Traceback" not in done.output, done.stderr
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])


# --- in a real browser ------------------------------------------------------------------------


def _pixels_near(png: Path, rgb: tuple[int, int, int]) -> int:
    from PIL import Image

    pixels = np.asarray(Image.open(png).convert("RGB"), dtype=np.int16)
    return int((np.abs(pixels - np.asarray(rgb, dtype=np.int16)) <= COLOR_TOLERANCE).all(
        axis=-1).sum())


def _listening(pid: int) -> dict[int, set[str]]:
    """``{port: {address, ...}}`` of every TCP socket the process ``pid`` listens on, read back
    from the kernel (psutil: ``/proc/net/tcp`` and ``tcp6``)."""
    import psutil

    process = psutil.Process(pid)
    sockets = (process.net_connections(kind="tcp") if hasattr(process, "net_connections")
               else process.connections(kind="tcp"))
    out: dict[int, set[str]] = {}
    for conn in sockets:
        if conn.status == psutil.CONN_LISTEN:
            out.setdefault(conn.laddr.port, set()).add(conn.laddr.ip)
    return out


def _outward_address() -> str | None:
    """An IPv4 address of this machine that is not a loopback one (None when it has none)."""
    import psutil

    for addresses in psutil.net_if_addrs().values():
        for address in addresses:
            if (address.family == socket.AF_INET
                    and not ipaddress.ip_address(address.address).is_loopback):
                return str(address.address)
    return None


def _answers(address: str, port: int) -> bool:
    """Whether a TCP connection to ``address:port`` is accepted."""
    try:
        socket.create_connection((address, port), timeout=CONNECT_TIMEOUT_S).close()
    except OSError:
        return False
    return True


def _ports(url: str) -> tuple[int, int]:
    """The web viewer's and the gRPC relay's ports named by the printed URL."""
    page = urllib.parse.urlsplit(url)
    relay = urllib.parse.urlsplit(urllib.parse.parse_qs(page.query)["url"][0])
    assert page.port is not None and relay.port is not None, url
    return page.port, relay.port


@needs_chromium
@pytest.mark.parametrize("bind", [None, "0.0.0.0"], ids=["default-private", "bind-every"])
def test_web_serves_the_recording_to_a_real_browser_where_it_was_told_to(
    flat: Path, tmp_path: Path, bind: str | None
) -> None:
    """Both servers listen on 127.0.0.1 by default (nothing else of the process listens, and
    this machine's outward address is refused), on every interface with ``--bind 0.0.0.0``
    (with the warning); in both cases the page, opened at the printed URL, draws the seed."""
    expose = () if bind is None else ("--bind", bind)
    server = subprocess.Popen(
        [sys.executable, "-m", "sensectl.cli", "view", str(flat), "--seed", "0", "--web",
         "--web-port", "0", "--grpc-port", "0", *expose],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    listens_on = "127.0.0.1" if bind is None else bind
    named = "127.0.0.1" if bind is None else socket.gethostname()
    try:
        assert server.stdout is not None
        url = server.stdout.readline().strip()  # the URL is the first line of stdout
        assert url.startswith(f"http://{named}:") and "?url=rerun%2Bhttp" in url, (
            url, server.stderr.read() if server.poll() is not None and server.stderr else "")
        web_port, grpc_port = _ports(url)
        assert urllib.parse.unquote(url).count(f"{named}:") == 2, url  # the page and the relay
        assert _listening(server.pid) == {web_port: {listens_on}, grpc_port: {listens_on}}
        outward = _outward_address()
        if outward is not None:
            assert _answers(outward, web_port) is (bind is not None)
            assert _answers(outward, grpc_port) is (bind is not None)
        size = (flat / VIEWS / "seed-0.rrd").stat().st_size
        # the browser reaches this machine's host name as 127.0.0.1 (no lookup leaves it)
        with DevTools(flags=(resolver_flag(named),)) as browser:
            browser.navigate(url)
            received = browser.wait_for(
                lambda _: any("App started" in line for line in browser.console())
                and browser.bytes_received("MessageProxyService") >= RECEIVED_FRACTION * size,
                VIEWER_TIMEOUT_S)
            got = browser.bytes_received("MessageProxyService")
            assert received, (f"the viewer received {got} of {size} bytes; console: "
                              f"{[c[:120] for c in browser.console() if 'DEBUG' not in c]}")
            # then it draws: every planner's colour appears (map, plots and legends)
            deadline = time.monotonic() + VIEWER_TIMEOUT_S
            while True:
                shot = browser.screenshot(tmp_path / "viewer.png")
                counts = {p: _pixels_near(shot, palette.planner_rgb(p))
                          for p in ("cre", "og", "random")}
                if min(counts.values()) >= MIN_PIXELS or time.monotonic() > deadline:
                    break
                browser.wait_for(lambda _: False, 1.0)
        assert min(counts.values()) >= MIN_PIXELS, counts
    finally:
        server.terminate()
        _, stderr = server.communicate(timeout=30)
    assert server.returncode == 0, stderr
    assert "stopped serving" in stderr and "error" not in stderr, stderr
    warnings = [line for line in stderr.splitlines() if line.startswith("warning: --bind")]
    if bind is None:
        assert not warnings, stderr
    else:
        assert len(warnings) == 1 and "anyone who can reach" in warnings[0], stderr


def test_view_of_one_run_still_opens_its_recording(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import sensectl.recording.rerun as rec_rerun

    out = tmp_path / "one"
    assert invoke("run", QUICK, "--planner", "random", "--out", out).exit_code == 0
    run = results.run_dir(out, "random", 0)
    calls: list[list[str]] = []
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(rec_rerun.subprocess, "Popen", lambda args, **_: calls.append(args))
    done = invoke("view", run)
    assert done.exit_code == 0, done.output
    assert calls and calls[0][1:] == [str(run / "recording.rrd")]
