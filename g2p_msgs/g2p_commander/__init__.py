"""Drive a running G2P graph from Python: babble, refine, cancel, change the plant and the task.

    from g2p_commander import Commander

    with Commander() as cmd:
        cmd.wait_ready(timeout_s=60)
        cmd.babble(60.0, seed=1)
        print(cmd.refine(2, trial_duration_s=10.0).table())

See docs/commander.md. Depends only on rclpy and the message packages.
"""
from g2p_commander.commander import PLANT_PARAMETERS, TASK_PARAMETERS, Commander
from g2p_commander.errors import CommanderError, CommanderTimeoutError, RefusedError
from g2p_commander.results import BabbleResult, Feedback, RefineResult, Trial, trials_table

__all__ = [
    "PLANT_PARAMETERS", "TASK_PARAMETERS", "BabbleResult", "Commander", "CommanderError", "CommanderTimeoutError",
    "Feedback", "RefineResult", "RefusedError", "Trial", "trials_table",
]
