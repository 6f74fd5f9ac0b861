"""Quickstart: a short babble and two refinement trials against a running graph, then the table.

Start the graph first (in simulation, each in its own shell after ``source scripts/env.sh``)::

    ros2 run quad_sim_driver sim_driver --ros-args --params-file config/sim_driver.yaml
    ros2 run quad_hw_bridge tension_controller --ros-args \
        --params-file config/tension_controller.yaml -p use_sim_time:=true
    ros2 run trajectory_gen trajectory_generator --ros-args \
        --params-file config/trajectory_generator.yaml -p use_sim_time:=true
    ros2 run g2p_learner learner --ros-args --params-file config/learner.yaml -p use_sim_time:=true

then::

    python examples/quickstart.py [--babble-s 40] [--trials 2] [--trial-s 5] [--seed 1]

Ctrl-C while a job runs cancels it; the learner keeps what it learned.
"""
from __future__ import annotations

import argparse
import sys

from g2p_commander import Commander, CommanderError, Feedback


def show(feedback: Feedback) -> None:
    """One progress line, rewritten in place."""
    what = f"trial {feedback.trial}/{feedback.trials}" if feedback.trials else feedback.phase
    eta = f", ~{feedback.wall_s_left:.0f} s wall left" if feedback.wall_s_left is not None else ""
    print(f"\r  {what}: {feedback.robot_s_done:.1f} s robot done, {feedback.robot_s_left:.1f} s left{eta}   ",
          end="", flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="A short babble and two trials, then the table.")
    parser.add_argument("--babble-s", type=float, default=40.0, help="robot seconds of babbling")
    parser.add_argument("--trials", type=int, default=2)
    parser.add_argument("--trial-s", type=float, default=5.0, help="robot seconds per trial")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--ready-timeout", type=float, default=60.0, help="wall seconds to find the learner")
    args = parser.parse_args(argv)

    with Commander() as cmd:
        try:
            cmd.wait_ready(args.ready_timeout)
            print(f"babbling for {args.babble_s:g} s of robot time, then training")
            babble = cmd.babble(args.babble_s, seed=args.seed, on_feedback=show)
            print(f"\n  {babble.samples} pairs, training loss {babble.train_loss:.5f}")
            print(f"refining: {args.trials} trial(s) of {args.trial_s:g} s")
            result = cmd.refine(args.trials, trial_duration_s=args.trial_s, on_feedback=show)
        except CommanderError as exc:
            print(f"\nquickstart: {exc}", file=sys.stderr)
            return 1
    print()
    print(result.table())
    print(f"data set {result.dataset_size} pairs; retraining {result.train_seconds:.2f} s in all")
    return 0


if __name__ == "__main__":
    sys.exit(main())
