"""Run a node's ``main`` with its start-up objects frozen out of the garbage collector.

    python -m quad_hw_bridge.frozen_gc g2p_learner.learner_node --ros-args -p use_sim_time:=false

A process that imports torch, rclpy and numpy holds about a million objects; every full
(generation 2) collection scans them all, which stops every thread of the process for tens
to hundreds of milliseconds at moments nobody chooses. In the real-time loop that is a
missed control tick, or several. Here the module is imported, ``gc.freeze()`` moves every
object alive then into the permanent generation (never scanned; freed objects are not
reclaimed cyclically, which for start-up state is the point), and the module's
``main(argv)`` runs with collection otherwise as usual. At exit one line reports the
collections and the longest pause, so the effect is measured, not assumed.

No rclpy here; the node module brings its own.
"""
from __future__ import annotations

import gc
import importlib
import sys
import time


class GcPauses:
    """Counts collections and their durations (``gc.callbacks``)."""

    def __init__(self) -> None:
        self.count = 0
        self.longest_s = 0.0
        self.total_s = 0.0
        self._t0 = 0.0

    def __call__(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._t0 = time.perf_counter()
            return
        dt = time.perf_counter() - self._t0
        self.count += 1
        self.total_s += dt
        self.longest_s = max(self.longest_s, dt)

    def summary(self) -> str:
        return (f"{self.count} collections, {self.total_s * 1e3:.0f} ms in all, "
                f"longest {self.longest_s * 1e3:.1f} ms")


def main(argv: list[str] | None = None) -> int:
    """``argv[1]`` names the module (after an optional ``--measure-only``: no freeze, pauses
    counted only); ``[module, *rest]`` goes to its ``main``."""
    argv = list(sys.argv if argv is None else argv)
    freeze = True
    if len(argv) > 1 and argv[1] == "--measure-only":  # the comparison: pauses without the freeze
        freeze = False
        del argv[1]
    if len(argv) < 2 or argv[1].startswith("-"):
        print("usage: python -m quad_hw_bridge.frozen_gc [--measure-only] MODULE [ARGS...]", file=sys.stderr)
        return 2
    module = importlib.import_module(argv[1])
    if not callable(getattr(module, "main", None)):
        print(f"[ERROR] {argv[1]} has no main()", file=sys.stderr)
        return 2
    if freeze:
        gc.collect()
        gc.freeze()
    frozen = gc.get_freeze_count()
    pauses = GcPauses()
    gc.callbacks.append(pauses)
    try:
        status = module.main([argv[1], *argv[2:]])
    finally:
        gc.callbacks.remove(pauses)
        print(f"[frozen_gc] {argv[1]}: {frozen} objects frozen at start; gc {pauses.summary()}", file=sys.stderr)
    return int(status or 0)


if __name__ == "__main__":
    sys.exit(main())
