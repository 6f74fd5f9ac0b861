"""A small real learner stand-in for the action and commander tests: the learner's job endpoints.

Serves ``/g2p/babbling`` (g2p_msgs/action/Babbling) and ``/g2p/refinement``
(g2p_msgs/action/Refinement), and with ``with_services`` true also ``/g2p/babble`` and
``/g2p/refine``, with the learner's meanings but no robot: robot time runs ``speed`` times
faster than wall time, feedback comes every ``feedback_period_s`` of wall time, trial k of a
goal scores an RMSE of 0.1 / k rad on every joint and adds 100 pairs per robot second.

- As the learner does, a goal is rejected, and the reason logged as ``<action> goal rejected:
  <reason>``, when its duration is not > 0 (babbling) or it asks for no trials (refinement),
  when a refinement comes before any babbling (``no inverse maps yet: babble first``), and
  while another job runs (``busy: <job> <done>/<total> s``); a service call is then answered
  ``success=false`` with the same reason.
- Cancel stops at the next step and keeps what was done (``trained`` after 1 s of babbling,
  ``trials_completed``).
- Parameter ``seed`` (5) stands for the learner's own seed.
"""
from __future__ import annotations

import math
import sys
import threading
import time

from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node

from g2p_common.node_main import run_node
from g2p_msgs.action import Babbling, Refinement
from g2p_msgs.msg import TrialResult
from g2p_msgs.srv import Babble, Refine

PAIRS_PER_S = 100


class ActionDemoNode(Node):
    def __init__(self) -> None:
        super().__init__("learner")
        self.speed = float(self.declare_parameter("speed", 20.0).value)
        self.feedback_period_s = float(self.declare_parameter("feedback_period_s", 0.05).value)
        self.declare_parameter("seed", 5)
        with_services = bool(self.declare_parameter("with_services", True).value)
        with_actions = bool(self.declare_parameter("with_actions", True).value)
        self.lock = threading.Lock()
        self.busy = ""
        self.samples = 0
        self.trial = 0
        group = ReentrantCallbackGroup()
        if with_actions:
            ActionServer(self, Babbling, "/g2p/babbling", self.run_babbling, goal_callback=self.check_babbling,
                         cancel_callback=lambda _: CancelResponse.ACCEPT, callback_group=group)
            ActionServer(self, Refinement, "/g2p/refinement", self.run_refinement,
                         goal_callback=self.check_refinement, cancel_callback=lambda _: CancelResponse.ACCEPT,
                         callback_group=group)
        if with_services:
            self.create_service(Babble, "/g2p/babble", self.on_babble, callback_group=group)
            self.create_service(Refine, "/g2p/refine", self.on_refine, callback_group=group)

    # --- goals -----------------------------------------------------------------------------
    def _accept(self, action: str, why: str, job: str) -> GoalResponse:
        why = why or self._claim(job)
        if why:
            self.get_logger().warning(f"{action} goal rejected: {why}")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def check_babbling(self, goal: Babbling.Goal) -> GoalResponse:
        ok = math.isfinite(goal.duration) and goal.duration > 0
        return self._accept("/g2p/babbling", "" if ok else "duration must be > 0", "babbling")

    def check_refinement(self, goal: Refinement.Goal) -> GoalResponse:
        why = "trials must be >= 1" if goal.trials < 1 else self._no_maps()
        return self._accept("/g2p/refinement", why, "refinement")

    def _no_maps(self) -> str:
        return "" if self.samples else "no inverse maps yet: babble first"

    def _claim(self, job: str) -> str:
        with self.lock:
            if self.busy:
                return f"busy: {self.busy}"
            self.busy = job
            return ""

    def _run(self, robot_s: float, step, cancelled) -> float:
        """Advance robot time to ``robot_s``, calling ``step(done_s)``; return where it stopped."""
        done, last = 0.0, time.monotonic()
        while done < robot_s:
            if cancelled():
                return done
            time.sleep(self.feedback_period_s)
            now = time.monotonic()
            done = min(robot_s, done + (now - last) * self.speed)
            last = now
            with self.lock:
                self.busy = self.busy.split(" ")[0] + f" {done:.1f}/{robot_s:g} s"
            step(done)
        return done

    def _babble(self, duration_s: float, seed: int, feedback, cancelled) -> tuple[bool, str, bool]:
        def step(done: float) -> None:
            if feedback:
                feedback("babbling", done, duration_s - done, (duration_s - done) / self.speed)

        done = self._run(duration_s, step, cancelled)
        trained = done >= 1.0
        if trained:
            self.samples += round(done * PAIRS_PER_S)
        if done < duration_s:
            return False, f"cancelled after {done:.1f} s; {'trained on it' if trained else 'nothing kept'}", trained
        return True, f"{self.samples} pairs; seed {seed}; training loss 0.01000 in 0.01 s", True

    def _refine(self, trials: int, trial_s: float, feedback, cancelled) -> tuple[bool, str, list[TrialResult]]:
        trial_s = trial_s or 2.0
        results: list[TrialResult] = []
        for k in range(1, trials + 1):
            last = results[-1].rmse_mean if results else math.nan

            def step(done: float, k=k, last=last) -> None:
                if feedback:
                    total = trials * trial_s
                    robot_done = (k - 1) * trial_s + done
                    feedback("trial", k, trials, last, robot_done, total - robot_done,
                             (total - robot_done) / self.speed)

            if self._run(trial_s, step, cancelled) < trial_s:
                return False, f"cancelled after {k - 1} of {trials} trials", results
            self.trial += 1
            self.samples += round(trial_s * PAIRS_PER_S)
            r = TrialResult(trial=self.trial, kind="trot", rmse_mean=0.1 / k, dataset_size=self.samples,
                            train_loss=0.01, train_seconds=0.01 * k)
            r.rmse = [0.1 / k] * 8
            results.append(r)
        return True, f"{trials} trials", results

    # --- actions ---------------------------------------------------------------------------
    def run_babbling(self, handle) -> Babbling.Result:
        result = Babbling.Result()
        def feedback(phase, done, left, wall_left):
            handle.publish_feedback(Babbling.Feedback(phase=phase, robot_s_done=done, robot_s_left=left,
                                                      wall_s_left=wall_left))
        try:
            ok, result.message, result.trained = self._babble(handle.request.duration, handle.request.seed,
                                                              feedback, lambda: handle.is_cancel_requested)
        finally:
            self.busy = ""
        result.success = ok
        result.samples = self.samples
        result.train_loss = 0.01
        if ok:
            handle.succeed()
        elif handle.is_cancel_requested:
            handle.canceled()
        else:
            handle.abort()
        return result

    def run_refinement(self, handle) -> Refinement.Result:
        result = Refinement.Result()
        def feedback(phase, k, n, last, done, left, wall_left):
            handle.publish_feedback(Refinement.Feedback(phase=phase, trial=k, trials=n, last_rmse_mean=last,
                                                        robot_s_done=done, robot_s_left=left,
                                                        wall_s_left=wall_left))
        try:
            ok, result.message, results = self._refine(handle.request.trials, handle.request.trial_duration,
                                                       feedback, lambda: handle.is_cancel_requested)
        finally:
            self.busy = ""
        result.success = ok
        result.results = results
        result.rmse_mean = [r.rmse_mean for r in results]
        result.trials_completed = len(results)
        if ok:
            handle.succeed()
        elif handle.is_cancel_requested:
            handle.canceled()
        else:
            handle.abort()
        return result

    # --- services --------------------------------------------------------------------------
    def on_babble(self, request: Babble.Request, response: Babble.Response) -> Babble.Response:
        why = "duration must be > 0" if not request.duration > 0 else self._claim("babbling")
        if why:
            response.message = why
            return response
        try:
            response.success, response.message, _ = self._babble(request.duration, request.seed, None,
                                                                 lambda: False)
        finally:
            self.busy = ""
        response.samples, response.train_loss = self.samples, 0.01
        return response

    def on_refine(self, request: Refine.Request, response: Refine.Response) -> Refine.Response:
        why = self._no_maps() or self._claim("refinement")
        if why:
            response.message = why
            return response
        try:
            response.success, response.message, response.results = self._refine(
                request.trials, request.trial_duration, None, lambda: False)
        finally:
            self.busy = ""
        response.rmse_mean = [r.rmse_mean for r in response.results]
        return response


def main(args: list[str] | None = None) -> int:
    return run_node(ActionDemoNode, args, executor_factory=lambda: MultiThreadedExecutor(num_threads=4))


if __name__ == "__main__":
    sys.exit(main(sys.argv))
