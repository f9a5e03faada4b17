"""Shared test setup: headless pygame, one math-library thread, the tests' time budget.

The networks and matrices of the tests are small: a second torch/BLAS thread only adds
synchronisation (several times slower on a busy 2-core machine). One thread is also what the
study workers use (``cartpole_lab.study.worker.limit_threads``), and subprocesses the tests start
inherit it. Set before any test module imports torch or numpy's BLAS; a value given in the
environment wins.

The budget (docs/development.md, "Time budget"): every test's CPU seconds (its process and the
subprocesses it waited for, setup and teardown included) are measured; at the end the summary
gives the suite's total and its costliest tests, and a test over its budget fails the run: a
test marked ``slow`` may take :data:`SLOW_TEST_CPU_S`, one of the fast tier
:data:`FAST_TEST_CPU_S`. CPU time, not wall time: it hardly depends on what else runs on the
machine. ``CARTPOLE_LAB_TEST_BUDGET=report`` only reports, ``off`` turns the check off.
"""

from __future__ import annotations

import os
import resource
from typing import Any

import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
for _variable in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

SLOW_TEST_CPU_S = 20.0
"""CPU seconds a test marked ``slow`` may take: the longest one bounds the suite's wall time on
two workers; split a longer one, or make it cheaper (a shorter log, a smaller budget)."""

FAST_TEST_CPU_S = 3.0
"""CPU seconds a test of the fast tier may take (thirty times the 0.1 s that makes a test
``slow``: a margin for the first use of a library in a process; mark a test that needs more ``slow``)."""

SHOWN = 15
"""How many of the costliest tests the summary lists."""

_MODE = os.environ.get("CARTPOLE_LAB_TEST_BUDGET", "check")

WAITING_MODULES = ("test_firmware_avr_loop.py", "test_study_ray.py", "test_study_reliability.py")
"""Modules whose tests wait on the wall clock more than they compute (a real-time loop against
simavr, a Ray instance starting, runners killed and restarted): run first, while the other worker
computes, so that no such wait is left at the end of the run."""


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The order of the run: :data:`WAITING_MODULES`, then the modules with a test marked ``slow``,
    then the others.

    pytest-xdist's ``worksteal`` hands each worker a contiguous half of this order and lets an idle
    worker take the queued end of the other's: with the long tests first, the run ends on short
    ones and neither worker waits long for the other. A module's tests stay together, in the
    collection's order, so that its module fixtures are made once.
    """
    with_slow = {item.path for item in items if item.get_closest_marker("slow")}

    def group(item: pytest.Item) -> int:
        if item.path.name in WAITING_MODULES:
            return 0
        return 1 if item.path in with_slow else 2

    items[:] = sorted(items, key=group)  # stable: the collection's order within a group


def _cpu_seconds() -> float:
    """User and system CPU of this process and of its waited-for children so far."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


_START = pytest.StashKey[float]()


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    item.stash[_START] = _cpu_seconds()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Any:
    if call.when == "teardown" and _START in item.stash:
        # the teardown report carries the test's CPU seconds (to the xdist controller too)
        item.user_properties.append(("cpu_s", round(_cpu_seconds() - item.stash[_START], 3)))
    return (yield)


class _Budget:
    """The tally of one process (the xdist controller's is the one shown): CPU and wall seconds
    per test, from the reports."""

    def __init__(self) -> None:
        self.cpu: dict[str, float] = {}
        self.wall: dict[str, float] = {}
        self.slow: dict[str, bool] = {}

    def add(self, report: pytest.TestReport) -> None:
        self.wall[report.nodeid] = self.wall.get(report.nodeid, 0.0) + report.duration
        if report.when == "teardown":
            self.slow[report.nodeid] = "slow" in report.keywords
            cpu = dict(report.user_properties).get("cpu_s")
            if isinstance(cpu, (int, float)):
                self.cpu[report.nodeid] = float(cpu)

    def over(self) -> list[tuple[str, float, float]]:
        """``(test, CPU seconds, budget)`` of each test over its budget, costliest first."""
        out = []
        for test, cpu in self.cpu.items():
            budget = SLOW_TEST_CPU_S if self.slow.get(test) else FAST_TEST_CPU_S
            if cpu > budget:
                out.append((test, cpu, budget))
        return sorted(out, key=lambda row: -row[1])


_TALLY = _Budget()


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    if _MODE != "off":
        _TALLY.add(report)


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    if _MODE == "check" and exitstatus == pytest.ExitCode.OK and _TALLY.over():
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter: Any, exitstatus: int, config: pytest.Config) -> None:
    if _MODE == "off" or not _TALLY.cpu:
        return
    write = terminalreporter.write_line
    terminalreporter.section("time budget")
    write(
        f"{len(_TALLY.cpu)} tests: {sum(_TALLY.cpu.values()):.0f} CPU-s in the test processes, "
        f"{sum(_TALLY.wall.values()):.0f} s of test time (setup, call and teardown)"
    )
    for test, cpu in sorted(_TALLY.cpu.items(), key=lambda row: -row[1])[:SHOWN]:
        write(f"{cpu:7.2f} CPU-s {_TALLY.wall.get(test, 0.0):7.2f} s  {test}")
    over = _TALLY.over()
    for test, cpu, limit in over:
        kind = "slow" if limit == SLOW_TEST_CPU_S else "fast-tier"
        write(f"OVER BUDGET: {test}: {cpu:.2f} CPU-s, a {kind} test may take {limit:g}")
    if over and _MODE == "check":
        write("the run fails: see 'Time budget' in docs/development.md (or CARTPOLE_LAB_TEST_BUDGET=report)")
