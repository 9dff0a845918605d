"""Shared helpers for tests that run real processes over Zenoh, on loopback only.

- :func:`free_port`, :func:`wait_until` (a bounded wait on a condition, never a bare sleep),
  :func:`never_within` (a window of nothing, only beside a positive control);
- ``zenoh_router`` (one per test session): a Zenoh router opened in the test process, listening
  on ``tcp/127.0.0.1:<free port>`` with multicast scouting off; ``router`` is its endpoint and
  ``bus`` its session, from which a test publishes and subscribes;
- ``fleet_name``: a fresh ``test-<hex>`` fleet per test, so tests sharing the router never see
  each other's keys;
- ``spawn(args)``: ``python ARGS...`` in a new process group with its output in a file; at
  teardown every process group it started is killed by pid, and the output is printed if the
  test failed;
- :class:`Recorder`: everything published on a key expression, with arrival times.

Children connect with :func:`fleet.node.zsession.child_args`: peers that join through the router
and listen on an ephemeral loopback port, multicast scouting off.

The property tests (hypothesis) have a ``thorough`` profile for a deeper search.

Every test that starts processes (it uses ``spawn`` or ``procs``, or lives in ``tests/live/``) is
marked ``live``, so ``pytest -m "not live"`` is the quick inner loop.

No silent skips in CI: under ``FLEET_REQUIRE_NETNS=1`` (``.ci/run`` sets it; one variable for
everything CI must run, namespaces first) every skip is a failure with its reason, whatever made
it: ``pytest.skip``, ``importorskip`` (pybullet), a ``skipif`` mark (systemd-analyze), a fixture
(Python 3.10 and 3.12), at collection too. Elsewhere a skip stays a skip; an xfail stays an xfail.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Generator, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, TypeVar

import msgspec
import pytest
import zenoh
from hypothesis import settings

from fleet.node import realtime
from lab.bench.transport import free_port
from lab.live import latch
from tests.live.netns import REQUIRE, required

if TYPE_CHECKING:
    from typing_extensions import Self  # typing.Self from Python 3.11

ROOT = Path(__file__).resolve().parents[1]

# `pytest --hypothesis-profile thorough tests/fleet` searches the property tests that set no
# max_examples of their own 30 times as hard. CI runs `ci` (FLEET_HYPOTHESIS_PROFILE=ci in
# .ci/run): the same examples on every run, so that a landing is not refused for a case found
# by chance there. Every other run searches afresh and keeps what fails in .hypothesis/.
settings.register_profile("thorough", max_examples=3000, deadline=None)
settings.register_profile("ci", derandomize=True, database=None)
if os.environ.get("FLEET_HYPOTHESIS_PROFILE"):
    settings.load_profile(os.environ["FLEET_HYPOTHESIS_PROFILE"])
T = TypeVar("T")


def fail_skip_under_ci(report: pytest.TestReport | pytest.CollectReport) -> None:
    """Under ``FLEET_REQUIRE_NETNS=1``, turn a skipped ``report`` into a failed one that says why
    the test skipped (an xfail is left as it is); elsewhere do nothing."""
    if not report.skipped or hasattr(report, "wasxfail") or not required():
        return
    longrepr = report.longrepr
    reason = longrepr[2] if isinstance(longrepr, tuple) else str(longrepr)
    reason = reason.removeprefix("Skipped: ")
    report.outcome = "failed"
    report.longrepr = f"{REQUIRE} is set (CI), so this skip is a failure: {reason}"


def need_fifo(prio: int) -> None:
    """Return if this process may run threads at SCHED_FIFO ``prio`` (``--realtime``); else skip
    the calling test, or fail it under ``FLEET_REQUIRE_NETNS=1``: CI runs as root (it makes
    network namespaces) and must run these tests, not skip them."""
    why = realtime.refusal(prio)
    if why is None:
        return
    if required():
        pytest.fail(f"{REQUIRE} is set and {why}", pytrace=False)
    pytest.skip(f"{why} (set {REQUIRE}=1 to fail instead)")


def thread_policies(pid: int) -> dict[int, tuple[int, int]]:
    """Each thread of process ``pid``: its scheduling policy and priority (``--realtime``)."""
    found = {}
    for name in os.listdir(f"/proc/{pid}/task"):
        with contextlib.suppress(ProcessLookupError):
            tid = int(name)
            found[tid] = (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority)
    return found


def wait_until(condition: Callable[[], bool], timeout: float, what: str) -> None:
    """Poll ``condition`` until it holds; AssertionError naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(0.01)


def never_within(condition: Callable[[], bool], window: float, what: str) -> None:
    """Poll ``condition`` for ``window`` s; AssertionError naming ``what`` as soon as it holds.

    A window in which nothing may happen proves nothing unless the same test shows, in the same
    run, that a window this long catches it when it does happen: pair it with a positive
    control, a :func:`wait_until` of the allowed case bounded by the same ``window``."""
    deadline = time.monotonic() + window
    while time.monotonic() < deadline:
        if condition():
            raise AssertionError(f"{what} within the {window:g} s window")
        time.sleep(0.01)
    if condition():
        raise AssertionError(f"{what} within the {window:g} s window")


def router_config(endpoint: str) -> zenoh.Config:
    config: zenoh.Config = zenoh.Config()  # annotated: the stubs' Self is Any before 3.11
    config.insert_json5("mode", json.dumps("router"))
    config.insert_json5("listen/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    return config


@dataclass(frozen=True)
class Router:
    endpoint: str
    session: zenoh.Session


@pytest.fixture(scope="session")
def zenoh_router() -> Iterator[Router]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with zenoh.open(router_config(endpoint)) as session, latch.hold(session):
        yield Router(endpoint, session)


@pytest.fixture
def router(zenoh_router: Router) -> str:
    """The endpoint of the test router, e.g. ``tcp/127.0.0.1:40123``."""
    return zenoh_router.endpoint


@pytest.fixture
def bus(zenoh_router: Router) -> zenoh.Session:
    """The test router's own session: publish and subscribe from the test with it."""
    return zenoh_router.session


@pytest.fixture
def fleet_name() -> str:
    return f"test-{uuid.uuid4().hex[:12]}"


class Spawned(subprocess.Popen[bytes]):
    """A child process in its own process group, stdout and stderr together in ``log``."""

    def __init__(self, args: Sequence[str], log: Path) -> None:
        self.log = log
        self.argv = [sys.executable, *args]
        with log.open("wb") as out:
            super().__init__(
                self.argv, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
            )

    def output(self) -> str:
        return self.log.read_text(errors="replace")

    def signal_group(self, signum: int) -> None:
        """Send ``signum`` to the child's process group (its pgid is its pid)."""
        if self.poll() is None:
            os.killpg(self.pid, signum)

    def stop(self, signum: int = signal.SIGINT, timeout: float = 10.0) -> int:
        """Signal the group and wait for the exit status."""
        self.signal_group(signum)
        return self.wait(timeout)

    def kill_group(self) -> None:
        """SIGKILL the group if the child still runs (not yet reaped, so its pid is still its)."""
        if self.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.pid, signal.SIGKILL)
            self.wait(10.0)


Spawn = Callable[[Sequence[str]], Spawned]

_REPORTS = pytest.StashKey[dict[str, pytest.TestReport]]()


_STARTS_PROCESSES = frozenset({"spawn", "procs"})
# pytest-xdist (`make test`: -n 2 --dist loadgroup) runs a module-, package- or session-scoped
# fixture once per worker that needs it: a fleet started for a module, the paper's scenarios
# run once, three venvs built. So each test that uses one of a file's own goes in its file's
# group, which one worker runs whole; the shared router is per worker, and cheap.
_PER_WORKER = frozenset({"zenoh_router"})


def xdist_group(item: pytest.Item) -> str | None:
    """The group pytest-xdist runs ``item`` in (on one worker, one test after another): its
    file's, if it uses a wider-scoped fixture (see above); else None, any worker."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return None
    for name, defs in info.name2fixturedefs.items():
        ours = [d for d in defs if d.baseid]  # a plugin's (tmp_path_factory) has none
        if name not in _PER_WORKER and any(d.scope != "function" for d in ours):
            return item.path.relative_to(ROOT).as_posix()
    return None


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark ``live`` every test that starts processes, so the mark cannot be forgotten; put in
    its xdist group every test that has one (:func:`xdist_group`) and names none itself. Every
    live test is in one group, ``live``: one worker runs them one after another, so two fleets
    never share the 2 cores (each counts on its sim keeping near real time), while the other
    worker runs the rest."""
    live_dir = ROOT / "tests" / "live"
    for item in items:
        fixtures = set(getattr(item, "fixturenames", ()))
        live = bool(fixtures & _STARTS_PROCESSES) or live_dir in item.path.parents
        if live:
            item.add_marker(pytest.mark.live)
        group = "live" if live else xdist_group(item)
        if group is not None and item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(group))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(
    item: pytest.Item, call: pytest.CallInfo[None]
) -> Generator[None, pytest.TestReport, pytest.TestReport]:
    """Keep each phase's report on the item, so that ``spawn`` knows whether the test failed."""
    report = yield
    fail_skip_under_ci(report)
    item.stash.setdefault(_REPORTS, {})[report.when] = report
    return report


@pytest.hookimpl(wrapper=True)
def pytest_make_collect_report(
    collector: pytest.Collector,
) -> Generator[None, pytest.CollectReport, pytest.CollectReport]:
    """A module skipped as it is collected (``importorskip`` at its top) fails under CI too."""
    report = yield
    fail_skip_under_ci(report)
    return report


@pytest.fixture
def spawn(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Spawn]:
    """``spawn(["-m", "sim", ...])`` starts ``python -m sim ...``; all are killed at teardown."""
    started: list[Spawned] = []

    def start(args: Sequence[str]) -> Spawned:
        child = Spawned(args, tmp_path / f"child-{len(started)}.log")
        started.append(child)
        return child

    yield start
    for child in started:
        child.kill_group()
    reports = request.node.stash.get(_REPORTS, {})
    if any(r.failed for r in reports.values()):
        for child in started:
            print(f"----- {' '.join(child.argv)} (exit {child.returncode})\n{child.output()}")


@dataclass(frozen=True)
class Received:
    at: float  # s, time.time() on arrival
    key: str
    payload: bytes
    encoding: str


class Recorder:
    """Records every sample on ``key``; thread-safe; a context manager that undeclares."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self._lock = threading.Lock()
        self._samples: list[Received] = []
        self._resources = contextlib.ExitStack()
        self._resources.enter_context(session.declare_subscriber(key, self._on_sample))

    def _on_sample(self, sample: zenoh.Sample) -> None:
        item = Received(
            time.time(), str(sample.key_expr), sample.payload.to_bytes(), str(sample.encoding)
        )
        with self._lock:
            self._samples.append(item)

    def samples(self) -> list[Received]:
        with self._lock:
            return list(self._samples)

    def decoded(self, kind: type[T]) -> list[T]:
        """Every sample decoded as ``kind`` (msgpack); fails on one that does not decode."""
        decoder = msgspec.msgpack.Decoder(kind)
        return [decoder.decode(s.payload) for s in self.samples()]

    def __len__(self) -> int:
        with self._lock:
            return len(self._samples)

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._resources.close()
