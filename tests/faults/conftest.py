"""Shared by the fault-injection suite: the table of faults and invariants, printed at the end.

Every test of the suite records each invariant it checks with :meth:`FaultLog.check` (fault,
invariant, held or not, and why), then calls :meth:`FaultLog.verify`, which fails the test
if any did not hold, naming every one. The terminal summary prints one row per fault and
invariant: how many runs checked it and in how many it held.
"""
from __future__ import annotations

from collections.abc import Iterator

import pytest

_TABLE: dict[tuple[str, str], list[int]] = {}
"""(fault, invariant) -> [runs, held], over the whole test run."""


class FaultLog:
    """The invariants one test checked, and which did not hold."""

    def __init__(self) -> None:
        self.failures: list[str] = []

    def check(self, fault: str, invariant: str, held: bool, detail: str = "") -> bool:
        """Record one check of ``invariant`` under ``fault``; return ``held``."""
        row = _TABLE.setdefault((fault, invariant), [0, 0])
        row[0] += 1
        row[1] += bool(held)
        if not held:
            self.failures.append(f"{fault}: {invariant} did not hold" + (f" ({detail})" if detail else ""))
        return bool(held)

    def verify(self) -> None:
        """Fail the test, naming every invariant that did not hold."""
        if self.failures:
            pytest.fail("\n".join(self.failures), pytrace=False)


@pytest.fixture
def faults() -> Iterator[FaultLog]:
    yield FaultLog()


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:
    if not _TABLE:
        return
    tr = terminalreporter
    tr.section("fault injection: invariants")
    w_fault = max(len("fault"), *(len(f) for f, _ in _TABLE))
    w_inv = max(len("invariant"), *(len(i) for _, i in _TABLE))
    tr.write_line(f"{'fault'.ljust(w_fault)}  {'invariant'.ljust(w_inv)}  runs  held")
    for (fault, inv), (runs, held) in _TABLE.items():
        mark = "yes" if held == runs else f"NO ({held}/{runs})"
        tr.write_line(f"{fault.ljust(w_fault)}  {inv.ljust(w_inv)}  {runs:4d}  {mark}")
