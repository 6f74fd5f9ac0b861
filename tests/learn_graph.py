"""The learning graph for the learner's job tests: sim_driver in lockstep, trajectory_generator,
tension_controller and learner as processes, and an action client on a test node."""
from __future__ import annotations

import re
import sys
import time
from typing import Any

from conftest import REPO, wait_for
from rclpy.action import ActionClient
from rosnode import TestNode

PY = sys.executable
DRIVER = [PY, "-m", "quad_sim_driver.sim_driver_node", "--ros-args", "--params-file",
          str(REPO / "config" / "sim_driver.yaml")]
TRAJ = [PY, "-m", "trajectory_gen.trajectory_node", "--ros-args", "--params-file",
        str(REPO / "config" / "trajectory_generator.yaml"), "-p", "use_sim_time:=true"]
TENSION = [PY, "-m", "quad_hw_bridge.tension_controller_node", "--ros-args", "--params-file",
           str(REPO / "config" / "tension_controller.yaml"), "-p", "use_sim_time:=true"]
LEARNER = [PY, "-m", "g2p_learner.learner_node", "--ros-args", "--params-file",
           str(REPO / "config" / "learner.yaml"), "-p", "use_sim_time:=true"]

# What a clean stop never prints.
UNCLEAN = ("Traceback", "Aborted", "FATAL", "Failed to publish log message", "never retrieved", "terminate called")


def start_graph(procs, tmp_path, *, seed: int, driver_args=(), learner_args=(), ck: str = "ck"):
    """Start the four processes; return the learner's."""
    procs.start([*DRIVER, "-p", f"seed:={seed}", *driver_args], name="sim_driver")
    procs.start(TRAJ, name="trajectory_generator")
    procs.start(TENSION, name="tension_controller")
    return start_learner(procs, tmp_path, seed=seed, learner_args=learner_args, ck=ck)


# Small maps and short trainings: these tests are about the jobs, not how well the maps learn.
LIGHT = ("-p", "maps.ensemble:=1", "-p", "maps.hidden:=16", "-p", "training.epochs_babble:=5",
         "-p", "training.min_steps_babble:=200", "-p", "training.epochs_refine:=2",
         "-p", "training.min_steps_refine:=50", "-p", "training.max_steps_refine:=100")


def start_learner(procs, tmp_path, *, seed: int, learner_args=(), ck: str = "ck", name: str = "learner"):
    return procs.start([*LEARNER, *LIGHT, "-p", f"seed:={seed}", "-p", f"checkpoint_dir:={tmp_path / ck}",
                        *learner_args], name=name)


def wait_ready(procs, learner, timeout_s: float = 90) -> None:
    """Until the learner has its task (it then serves its jobs too)."""
    wait_for(lambda: "task 'trot'" in procs.output(learner), timeout_s, "the learner to get the task")


def data_set_size(message: str) -> int:
    """The data-set size a babble message reports."""
    return int(re.search(r"data set (\d+)", message).group(1))


def wait_future(future, timeout_s: float, what: str) -> Any:
    deadline = time.monotonic() + timeout_s
    while not future.done() and time.monotonic() < deadline:
        time.sleep(0.01)
    if not future.done():
        raise TimeoutError(f"{what}: no answer within {timeout_s} s")
    return future.result()


class ActionProbe:
    """An action client on a test node, keeping every feedback message it gets."""

    def __init__(self, tn: TestNode, action_type: Any, name: str) -> None:
        self.name = name
        self.client = ActionClient(tn.node, action_type, name)
        self.feedback: list = []

    def send(self, goal: Any, timeout_s: float = 60, resend_s: float | None = None):
        """Send a goal; return its handle (``.accepted`` says whether it was).

        ``resend_s``: for a goal the server refuses (so that a second copy does no harm), send it
        again when this long passes without an answer. A client's first request can go
        unanswered for good when the server has not matched the client's reply reader yet (a
        client just made, on a loaded machine: Fast DDS, ros2/ros2#502).
        """
        if not self.client.wait_for_server(timeout_sec=timeout_s):
            raise TimeoutError(f"action {self.name} did not appear within {timeout_s} s")
        deadline = time.monotonic() + timeout_s
        while True:
            future = self.client.send_goal_async(goal, feedback_callback=lambda m: self.feedback.append(m.feedback))
            left = deadline - time.monotonic()
            try:
                return wait_future(future, left if resend_s is None else min(resend_s, left), f"goal of {self.name}")
            except TimeoutError:
                if resend_s is None or time.monotonic() >= deadline:
                    raise

    def result(self, handle, timeout_s: float = 300):
        """(status, result) of an accepted goal."""
        r = wait_future(handle.get_result_async(), timeout_s, f"result of {self.name}")
        return r.status, r.result

    def cancel(self, handle, timeout_s: float = 30):
        return wait_future(handle.cancel_goal_async(), timeout_s, f"cancel of {self.name}")
