"""One progress line for a running experiment: phase, trial k/N, last RMSE, speed, time left.

    python -m g2p_learner.progress --trials 15 [--babble-s 300] [--trial-s 20] [--plain]

A small node that only listens: ``/clock`` (robot time), ``/quad/activation`` (the learner's
mode and trial number at each tick) and ``/g2p/trial_result``. On a terminal it rewrites one
line in place (``\\r``) a few times a second, e.g.::

    [g2p] refine trial 3/15 12.4/20 s | last RMSE 2.41 deg (trial 2) | sim 342 s, 11.8x wall
        | left 247 s robot, ~1 min 10 s wall

The robot time left is the run's (babbling plus every trial) less what has run; the wall
time left is that divided by the speed measured so far over the whole run, from the first
babbling tick (training pauses included, since they cost wall time too), so it settles as
the run goes on. Trial numbers count on across refine calls, as the learner numbers them.

Elsewhere (``--plain``, or output to a file or pipe) it prints a full line whenever the phase
or trial changes and every ``--plain-every-s`` seconds. The per-tick topics are taken as
serialised bytes, best effort, and only the newest one is decoded on each refresh, so the
monitor costs the lockstep loop next to nothing. The node runs on wall time (it measures
the speed of sim time against it); it needs no parameters.
"""
from __future__ import annotations

import argparse
import math
import shutil
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TextIO

MODE_IDLE, MODE_BABBLE, MODE_REFINE, MODE_REPLAY = 0, 1, 2, 3
RAD2DEG = 180.0 / math.pi


@dataclass
class ProgressState:
    """What the line shows; updated from messages, rendered by :meth:`render` (pure, testable)."""

    trials_total: int = 0
    babble_s: float = 0.0
    trial_s: float = 0.0
    sim_s: float | None = None
    mode: int | None = None
    trial: int = 0
    last_trial: int = 0
    """The number of the trial under way or last run (IDLE ticks carry trial 0)."""
    phase_start_sim_s: float | None = None
    last_active_mode: int | None = None
    results: int = 0
    last_result_trial: int = 0
    last_rmse_deg: float | None = None
    speed: float | None = None
    run_start_wall_s: float | None = None
    """Wall time of the first babbling tick seen (the start of the run's robot time)."""

    def on_activation(self, mode: int, trial: int, stamp_s: float, wall_s: float | None = None) -> None:
        """Take the newest activation message (mode and trial of the learner), seen at ``wall_s``."""
        if mode != self.mode or (mode == MODE_REFINE and trial != self.trial):
            self.phase_start_sim_s = stamp_s
            if mode in (MODE_BABBLE, MODE_REFINE):
                self.last_active_mode = mode
            if mode == MODE_BABBLE and self.run_start_wall_s is None and wall_s is not None:
                self.run_start_wall_s = wall_s
        self.mode, self.trial = mode, trial
        if mode == MODE_REFINE:
            self.last_trial = trial

    def on_result(self, trial: int, rmse_mean_rad: float) -> None:
        self.results += 1
        self.last_result_trial = trial
        self.last_rmse_deg = rmse_mean_rad * RAD2DEG

    def phase(self) -> str:
        """Short name of what the learner is doing now."""
        if self.mode is None:
            return "waiting for the learner"
        if self.mode == MODE_BABBLE:
            return "babbling"
        if self.mode == MODE_REFINE:
            return "refine"
        if self.mode == MODE_REPLAY:
            return "replay"
        if self.last_active_mode == MODE_BABBLE and self.results == 0:
            return "training on babbling"
        if self.last_active_mode == MODE_REFINE and self.last_result_trial < self.last_trial:
            return f"retraining after trial {self.last_trial}"
        return "idle"

    def _elapsed_s(self) -> float:
        if self.sim_s is None or self.phase_start_sim_s is None:
            return 0.0
        return max(0.0, self.sim_s - self.phase_start_sim_s)

    def total_robot_s(self) -> float:
        """Robot time of the whole run: babbling plus every trial (0 if unknown)."""
        return self.babble_s + self.trials_total * self.trial_s

    def robot_done_s(self) -> float | None:
        """Robot time of the run done so far (babbling and trials); None before babbling."""
        if self.last_active_mode is None:
            return None
        babbled = self.babble_s
        if self.mode == MODE_BABBLE:
            babbled = min(self._elapsed_s(), self.babble_s) if self.babble_s > 0 else self._elapsed_s()
        if self.last_trial == 0 and self.mode != MODE_REFINE:
            return babbled
        if self.mode == MODE_REFINE:
            return babbled + (self.trial - 1) * self.trial_s + min(self._elapsed_s(), self.trial_s)
        return babbled + self.last_trial * self.trial_s

    def robot_left_s(self) -> float | None:
        """Robot time left in the run; None while unknown (no totals given, or not started)."""
        done = self.robot_done_s()
        if done is None or self.total_robot_s() <= 0:
            return None
        return max(0.0, self.total_robot_s() - done)

    def wall_left_s(self, wall_s: float | None) -> float | None:
        """Estimate of the wall time left: robot time left over the run's speed so far.

        None until at least one robot second and one wall second have passed.
        """
        left, done = self.robot_left_s(), self.robot_done_s()
        if left is None or done is None or wall_s is None or self.run_start_wall_s is None:
            return None
        spent = wall_s - self.run_start_wall_s
        if done < 1.0 or spent < 1.0:
            return None
        return left * spent / done

    def render(self, wall_s: float | None = None) -> str:
        """The progress line (without line ending); ``wall_s`` (monotonic) gives the wall-time estimate."""
        parts = ["[g2p]", self.phase()]
        elapsed = None
        if self.sim_s is not None and self.phase_start_sim_s is not None:
            elapsed = max(0.0, self.sim_s - self.phase_start_sim_s)
        if self.mode == MODE_BABBLE and elapsed is not None:
            parts.append(f"{elapsed:.0f}/{self.babble_s:.0f} s" if self.babble_s > 0 else f"{elapsed:.0f} s")
        if self.mode == MODE_REFINE:
            total = f"/{self.trials_total}" if self.trials_total else ""
            parts.append(f"trial {self.trial}{total}")
            if elapsed is not None:
                parts.append(f"{elapsed:.1f}/{self.trial_s:g} s" if self.trial_s > 0 else f"{elapsed:.1f} s")
        line = " ".join(parts)
        if self.last_rmse_deg is not None:
            line += f" | last RMSE {self.last_rmse_deg:.2f} deg (trial {self.last_result_trial})"
        else:
            line += " | last RMSE -"
        sim = f"sim {self.sim_s:.0f} s" if self.sim_s is not None else "no /clock yet"
        speed = f", {self.speed:.1f}x wall" if self.speed is not None else ""
        line = f"{line} | {sim}{speed}"
        left = self.robot_left_s()
        if left is not None:
            eta = self.wall_left_s(wall_s)
            line += f" | left {left:.0f} s robot" + (f", ~{format_duration(eta)} wall" if eta is not None else "")
        return line


def format_duration(seconds: float) -> str:
    """A wall-time estimate for people: ``45 s``, ``3 min 20 s``, ``1 h 05 min``."""
    s = max(0, round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


class SpeedMeter:
    """Ratio of sim time to wall time over a sliding window of wall time."""

    def __init__(self, window_s: float = 3.0) -> None:
        self.window_s = window_s
        self._samples: deque[tuple[float, float]] = deque()

    def add(self, wall_s: float, sim_s: float) -> float | None:
        """Add a sample; return the speed over the window, or None until it spans 0.5 s."""
        if self._samples and sim_s < self._samples[-1][1]:
            self._samples.clear()  # sim time went back (a reset or a new run)
        self._samples.append((wall_s, sim_s))
        while len(self._samples) > 2 and wall_s - self._samples[0][0] > self.window_s:
            self._samples.popleft()
        w0, s0 = self._samples[0]
        if wall_s - w0 < 0.5:
            return None
        return (sim_s - s0) / (wall_s - w0)


class LineWriter:
    """Writes the progress line: rewritten in place on a terminal, full lines otherwise."""

    def __init__(self, out: TextIO, in_place: bool, every_s: float, clock: Callable[[], float] = time.monotonic):
        self.out, self.in_place, self.every_s, self._clock = out, in_place, every_s, clock
        self._last_key: tuple | None = None
        self._last_time = -math.inf
        self._width = 0

    def show(self, line: str, key: tuple) -> None:
        if self.in_place:
            # A line longer than the terminal would wrap and \r would no longer rewrite it.
            columns = shutil.get_terminal_size((200, 24)).columns
            line = line[: max(20, columns - 1)]
            pad = max(0, self._width - len(line))
            self.out.write("\r" + line + " " * pad)
            self._width = len(line)
            self.out.flush()
            return
        now = self._clock()
        if key != self._last_key or now - self._last_time >= self.every_s:
            self.out.write(line + "\n")
            self.out.flush()
            self._last_key, self._last_time = key, now

    def finish(self) -> None:
        if self.in_place and self._width:
            self.out.write("\n")
            self.out.flush()


def make_node(args: argparse.Namespace):
    """The monitor node (imports rclpy only here, so the pure parts above test without it)."""
    from rclpy.node import Node
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock

    from g2p_common.qos import EVENTS
    from g2p_common.timeutil import stamp_to_s
    from g2p_msgs.msg import Activation, TrialResult

    newest_only = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)

    class ProgressNode(Node):
        def __init__(self) -> None:
            super().__init__("g2p_progress")
            self.state = ProgressState(args.trials, args.babble_s, args.trial_s)
            self.meter = SpeedMeter()
            self.writer = LineWriter(sys.stdout, in_place=not args.plain and sys.stdout.isatty(),
                                     every_s=args.plain_every_s)
            self._clock_raw: bytes | None = None
            self._activation_raw: bytes | None = None
            self.create_subscription(Clock, "/clock", self._on_clock, newest_only, raw=True)
            self.create_subscription(Activation, "/quad/activation", self._on_activation, newest_only, raw=True)
            self.create_subscription(TrialResult, "/g2p/trial_result", self._on_result, EVENTS)
            self.create_timer(args.interval_s, self._refresh)
            self._deserialize, self._clock_type, self._activation_type = deserialize_message, Clock, Activation
            self._stamp_to_s = stamp_to_s

        def _on_clock(self, raw: bytes) -> None:
            self._clock_raw = raw

        def _on_activation(self, raw: bytes) -> None:
            self._activation_raw = raw

        def _on_result(self, msg) -> None:
            self.state.on_result(int(msg.trial), float(msg.rmse_mean))
            self._refresh()

        def _refresh(self) -> None:
            s = self.state
            if self._clock_raw is not None:
                clock = self._deserialize(self._clock_raw, self._clock_type)
                s.sim_s = self._stamp_to_s(clock.clock)
                s.speed = self.meter.add(time.monotonic(), s.sim_s)
            now = time.monotonic()
            if self._activation_raw is not None:
                act = self._deserialize(self._activation_raw, self._activation_type)
                s.on_activation(int(act.mode), int(act.trial), self._stamp_to_s(act.header.stamp), now)
            self.writer.show(s.render(now), (s.phase(), s.last_trial, s.results))

        def close(self) -> None:
            self.writer.finish()

    return ProgressNode()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="progress", description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=0, help="refinement trials expected (for k/N)")
    parser.add_argument("--babble-s", type=float, default=0.0, help="babbling duration expected (s)")
    parser.add_argument("--trial-s", type=float, default=0.0, help="trial duration (s)")
    parser.add_argument("--interval-s", type=float, default=0.25, help="refresh period (wall s)")
    parser.add_argument("--plain", action="store_true", help="full lines, never rewrite in place")
    parser.add_argument("--plain-every-s", type=float, default=10.0,
                        help="with full lines, print at least this often (wall s)")
    args, ros_args = parser.parse_known_args(argv if argv is not None else sys.argv[1:])
    if args.interval_s <= 0 or args.plain_every_s <= 0:
        parser.error("--interval-s and --plain-every-s must be > 0")
    from g2p_common.node_main import run_node

    return run_node(lambda: make_node(args), args=[sys.argv[0], *ros_args])


if __name__ == "__main__":
    sys.exit(main())
