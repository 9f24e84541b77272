"""Headless Chromium for the tests: finding it, and driving it over its DevTools protocol.

:func:`chromium` finds Debian's ``chromium`` (``.ci/run`` installs it when missing);
:data:`needs_chromium` skips a test without it. :class:`DevTools` starts a headless Chromium
with ``--remote-debugging-pipe`` (the protocol's JSON messages, NUL-terminated, on the
browser's file descriptors 3 and 4: no websocket, no driver, no Node) and keeps every event it
sends, so a test can watch the network and the console and take screenshots.

The browser may reach only this machine: every host name but ``localhost`` and the address
``127.0.0.1`` resolves to nothing (``--host-resolver-rules``, whose rules apply to an address
written in a URL too; :func:`resolver_flag` adds names that resolve to 127.0.0.1), so a page's
fonts or links elsewhere (Rerun's web viewer asks for both) fail at once instead of leaving the
machine.
"""

from __future__ import annotations

import base64
import json
import os
import select
import shutil
import subprocess
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

#: Executable names of Chromium (Debian: chromium).
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def chromium() -> str | None:
    """Path of a Chromium (or Chrome) executable, or None."""
    return next((path for name in CHROMIUM_NAMES if (path := shutil.which(name))), None)


needs_chromium = pytest.mark.skipif(
    chromium() is None,
    reason=f"no Chromium ({', '.join(CHROMIUM_NAMES)}) on PATH: apt-get install chromium "
           "(.ci/run installs it)")

#: The host resolver's rules of every browser: this machine's loopback names only.
LOOPBACK_ONLY = "MAP * ~NOTFOUND, EXCLUDE localhost, EXCLUDE 127.0.0.1"


def resolver_flag(*names: str) -> str:
    """The ``--host-resolver-rules`` flag that resolves ``names`` to 127.0.0.1 and nothing
    beyond this machine (given after :data:`BASE_FLAGS`, it replaces theirs)."""
    return "--host-resolver-rules=" + ", ".join([*(f"MAP {n} 127.0.0.1" for n in names),
                                                 LOOPBACK_ONLY])


#: Flags of every headless browser the tests start (no network but this machine's).
BASE_FLAGS = ("--headless", "--no-sandbox", "--no-first-run", "--disable-background-networking",
              "--disable-component-update", "--disable-sync", "--disable-quic",
              "--disable-default-apps", resolver_flag())


class DevTools:
    """A headless Chromium driven over ``--remote-debugging-pipe``; one page (a target).

    Use as a context manager: the browser is closed (and killed if it does not close) on exit.
    ``events`` holds every event received so far (``{"method": ..., "params": ...}``).
    """

    def __init__(self, *, width: int = 1600, height: int = 900,
                 flags: tuple[str, ...] = ()) -> None:
        exe = chromium()
        assert exe is not None
        self._tmp = tempfile.TemporaryDirectory(prefix="sensectl-devtools-")
        to_browser_r, self._to_browser = os.pipe()
        self._from_browser, from_browser_w = os.pipe()

        def on_fds_3_and_4() -> None:  # in the child: the pipe ends become fds 3 and 4
            read_end, write_end = os.dup(to_browser_r), os.dup(from_browser_w)
            os.dup2(read_end, 3)
            os.dup2(write_end, 4)

        self.log = Path(self._tmp.name) / "chromium.log"
        with open(self.log, "wb") as log:
            self.process = subprocess.Popen(
                [exe, *BASE_FLAGS, *flags, "--remote-debugging-pipe",
                 f"--user-data-dir={Path(self._tmp.name) / 'profile'}",
                 f"--window-size={width},{height}", "about:blank"],
                pass_fds=(3, 4), preexec_fn=on_fds_3_and_4, stdin=subprocess.DEVNULL,
                stdout=log, stderr=log)
        os.close(to_browser_r)
        os.close(from_browser_w)
        self._buffer = b""
        self._next_id = 0
        self.events: list[dict[str, Any]] = []
        self.session: str | None = None

    def __enter__(self) -> DevTools:
        target = self.call("Target.createTarget", {"url": "about:blank"}, session=False)
        attached = self.call("Target.attachToTarget",
                             {"targetId": target["targetId"], "flatten": True}, session=False)
        self.session = str(attached["sessionId"])
        for domain in ("Page", "Runtime", "Network"):
            self.call(f"{domain}.enable")
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self._send("Browser.close", {}, session=False)
            self.process.wait(10)
        except Exception:  # noqa: BLE001 - a browser that does not close is killed
            self.process.kill()
            self.process.wait(10)
        finally:
            os.close(self._to_browser)
            os.close(self._from_browser)
            self._tmp.cleanup()

    # -- the protocol ---------------------------------------------------------------------------

    def _send(self, method: str, params: dict[str, Any], *, session: bool = True) -> int:
        self._next_id += 1
        message: dict[str, Any] = {"id": self._next_id, "method": method, "params": params}
        if session and self.session is not None:
            message["sessionId"] = self.session
        os.write(self._to_browser, json.dumps(message).encode() + b"\0")
        return self._next_id

    def _pump(self, timeout: float) -> list[dict[str, Any]]:
        """Messages that arrive within ``timeout`` seconds (at least one read attempt)."""
        ready, _, _ = select.select([self._from_browser], [], [], max(timeout, 0.0))
        if ready:
            chunk = os.read(self._from_browser, 1 << 20)
            if not chunk:
                raise EOFError(f"Chromium closed its pipe: {self.log.read_text()[-2000:]}")
            self._buffer += chunk
        messages = []
        while b"\0" in self._buffer:
            raw, self._buffer = self._buffer.split(b"\0", 1)
            messages.append(json.loads(raw))
        return messages

    def call(self, method: str, params: dict[str, Any] | None = None, *, session: bool = True,
             timeout: float = 60.0) -> dict[str, Any]:
        """Send a command and return its result (events that arrive meanwhile are kept)."""
        wanted = self._send(method, params or {}, session=session)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for message in self._pump(deadline - time.monotonic()):
                if message.get("id") == wanted:
                    assert "error" not in message, (method, message["error"])
                    return dict(message.get("result", {}))
                if "method" in message:
                    self.events.append(message)
        raise TimeoutError(f"no answer to {method} within {timeout} s")

    def wait_for(self, done: Callable[[list[dict[str, Any]]], bool], timeout: float) -> bool:
        """Collect events until ``done(events)`` holds (True) or ``timeout`` seconds (False)."""
        deadline = time.monotonic() + timeout
        while not done(self.events):
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            self.events.extend(m for m in self._pump(min(left, 0.5)) if "method" in m)
        return True

    # -- conveniences ---------------------------------------------------------------------------

    def navigate(self, url: str) -> None:
        self.call("Page.navigate", {"url": url})

    def screenshot(self, path: Path) -> Path:
        """The page as PNG, written to ``path``."""
        data = self.call("Page.captureScreenshot", {"format": "png"})["data"]
        path.write_bytes(base64.b64decode(data))
        return path

    def console(self) -> list[str]:
        """Every console message so far, its arguments joined."""
        return [" ".join(str(arg.get("value", "")) for arg in event["params"].get("args", []))
                for event in self.events if event.get("method") == "Runtime.consoleAPICalled"]

    def bytes_received(self, url_part: str) -> int:
        """Bytes received so far by the requests whose URL contains ``url_part``."""
        ids = {event["params"]["requestId"] for event in self.events
               if event.get("method") == "Network.requestWillBeSent"
               and url_part in event["params"]["request"]["url"]}
        return sum(int(event["params"]["dataLength"]) for event in self.events
                   if event.get("method") == "Network.dataReceived"
                   and event["params"]["requestId"] in ids)
