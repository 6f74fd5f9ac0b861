"""Test isolation shared by the whole suite.

Every test gets its own ROS_DOMAIN_ID and localhost-only discovery, so parallel runs and
leftover processes never talk to it; processes a test starts through ``procs`` are stopped
(SIGINT, then SIGKILL) when it ends, and their output is shown if the test failed.
"""
from __future__ import annotations

import itertools
import os
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# Domain ids 0..101 are safe with Fast DDS's default ports on Linux; spread them by PID so
# two suites running at once on one machine are unlikely to share one.
_domain_ids = itertools.count((os.getpid() * 7) % 60 + 20)


def _next_domain_id() -> int:
    return next(_domain_ids) % 80 + 20


@pytest.fixture
def ros_domain(monkeypatch: pytest.MonkeyPatch) -> int:
    """A fresh ROS domain id, set in this process's environment (and so its children's)."""
    domain = _next_domain_id()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    monkeypatch.setenv("PYTHONUNBUFFERED", "1")
    return domain


class Procs:
    """Starts processes for one test and stops every one of them afterwards."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self._procs: list[tuple[subprocess.Popen, Path, str]] = []
        self._n = 0

    def start(self, args: list[str], name: str | None = None, env: dict | None = None,
              cwd: Path | None = None) -> subprocess.Popen:
        """Start ``args`` in its own process group, output to a log file."""
        self._n += 1
        name = name or Path(args[0]).name
        log = self.log_dir / f"{self._n:02d}-{name}.log"
        fh = open(log, "wb")
        proc = subprocess.Popen(
            args, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            env={**os.environ, **(env or {})}, cwd=cwd, start_new_session=True,
        )
        fh.close()
        self._procs.append((proc, log, name))
        return proc

    def named(self, name: str) -> subprocess.Popen:
        """The process started last under ``name``."""
        for p, _, n in reversed(self._procs):
            if n == name:
                return p
        raise KeyError(f"no process {name!r} started here")

    def output(self, proc: subprocess.Popen) -> str:
        for p, log, _ in self._procs:
            if p is proc:
                return log.read_text(errors="replace")
        raise KeyError("process not started here")

    def stop(self, proc: subprocess.Popen, timeout_s: float = 10.0) -> int:
        """SIGINT the process group, wait, then SIGKILL; return the exit status."""
        if proc.poll() is None:
            try:
                os.killpg(proc.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
            try:
                proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(5)
        # Children of the group that outlived their parent.
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        return proc.returncode

    def stop_all(self) -> None:
        for proc, _, _ in reversed(self._procs):
            self.stop(proc)

    def dump(self) -> str:
        parts = []
        for proc, log, name in self._procs:
            text = log.read_text(errors="replace")[-4000:]
            parts.append(f"----- {name} (exit {proc.returncode}) -----\n{text}")
        return "\n".join(parts)


@pytest.fixture
def procs(tmp_path: Path, ros_domain: int, request: pytest.FixtureRequest) -> Iterator[Procs]:
    """Start processes in the test's ROS domain; all are stopped when the test ends."""
    p = Procs(tmp_path)
    yield p
    p.stop_all()
    rep = getattr(request.node, "rep_call", None)
    if rep is not None and rep.failed:
        print(p.dump())


TIMING_RERUNS = 2
"""How often a test marked ``timing`` is run again after a failure."""


def pytest_collection_modifyitems(config, items):
    """A test marked ``timing(reason)`` may rerun (pytest-rerunfailures' ``flaky``); no other test does."""
    for item in items:
        marker = item.get_closest_marker("timing")
        if marker is None:
            continue
        reason = marker.kwargs.get("reason") or (marker.args[0] if marker.args else "")
        if not reason:
            raise pytest.UsageError(f"{item.nodeid}: @pytest.mark.timing needs its reason")
        item.add_marker(pytest.mark.flaky(reruns=TIMING_RERUNS, reruns_delay=2))


@pytest.hookimpl(wrapper=True, tryfirst=True)
def pytest_runtest_makereport(item, call):
    rep = yield
    if rep.when == "call":
        item.rep_call = rep
    return rep


def wait_for(predicate, timeout_s: float, what: str, period_s: float = 0.05):
    """Poll ``predicate`` until it returns a truthy value; fail the test after the timeout."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(period_s)
    pytest.fail(f"timed out after {timeout_s} s waiting for {what}")
