"""One cell of a sweep: a babble + refine curriculum in-process (no ROS), as one result row.

The same function runs in the calling process (``--workers 0``) and as a Ray task, so both
give the same numbers for the same settings. A cell that raises (a diverging simulation, a
setting its plant or task refuses) returns a failed row with the error instead.
"""
from __future__ import annotations

import os
import socket
import time
import traceback
from collections.abc import Mapping
from datetime import UTC, datetime
from typing import Any

import numpy as np

from g2p_learner.sweep_spec import learner_config, plant_config, task_kwargs

LOG_TAIL_LINES = 40


def _utc() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _curriculum(settings: Mapping[str, Any], log) -> dict[str, Any]:
    """Babble, then run the trials; the per-trial numbers (degrees) and training times."""
    import torch

    from g2p_common.names import LEGS
    from g2p_learner.pipeline import InProcessRig
    from trajectory_gen.tasks import make_task

    torch.set_num_threads(1)  # one core per cell, in-process or on a Ray worker alike
    seed = settings["seed"]
    cur = settings["curriculum"]
    learner = learner_config(seed, settings["learner"])
    plant = plant_config(seed, settings["plant"])
    kind, kwargs = task_kwargs(settings["task"])
    task = make_task(kind, **kwargs)
    rig = InProcessRig(learner, plant, task, log=log)
    rig.idle(cur["idle_before_s"])
    b = rig.babble(cur["babble_s"], seed)
    session = rig.session
    rmse, joints, stuck, train_s, loss = [], [], [], [], []
    for _ in range(cur["trials"]):
        phase = session.begin_trial(cur["trial_s"], task.sample, rig.kind, getattr(task, "period_s", None))
        while not phase.done.is_set():
            rig.tick()
        o = session.finish_trial(phase)
        if not np.isfinite(o.rmse_mean):
            raise FloatingPointError(f"trial {o.trial}: RMSE is not finite (the simulation diverged)")
        legs = phase.controller.leg_recoveries if phase.controller is not None else np.zeros(len(LEGS))
        rmse.append(round(float(np.degrees(o.rmse_mean)), 6))
        joints.append([round(float(np.degrees(v)), 6) for v in o.rmse])
        stuck.append([leg for leg, n in zip(LEGS, legs, strict=True) if n > 0])
        train_s.append(round(o.train_seconds, 3))
        loss.append(o.train_loss)
        log(f"trial {o.trial}: rmse {rmse[-1]:.3f} deg, stuck legs {stuck[-1] or 'none'}")
    session.release_hold()
    return {"rmse_deg": rmse, "joint_rmse_deg": joints, "stuck_legs": stuck, "train_s": train_s,
            "train_loss": loss, "babble_loss": b.train_loss, "babble_train_s": round(b.train_seconds, 3),
            "sim_s": round(rig.plant.time_s, 3)}


def run_cell(key: str, settings: Mapping[str, Any]) -> dict[str, Any]:
    """Run one cell.

    Args:
        key: the cell's key (hash of its settings).
        settings: the cell's settings (``seed``, ``curriculum``, ``plant``, ``task``, ``learner``).

    Returns:
        The row: ``key``, ``status`` (``ok`` or ``failed``), ``error``, the per-trial results,
        ``wall_s``, ``host``, ``pid``, start and end times (UTC), and ``log`` (the last lines
        the learner printed).
    """
    lines: list[str] = []

    def log(line: str) -> None:
        lines.append(line)
        del lines[:-LOG_TAIL_LINES]

    started = _utc()
    t0 = time.perf_counter()
    row: dict[str, Any] = {"key": key, "status": "ok", "error": ""}
    try:
        row.update(_curriculum(settings, log))
    except (Exception, SystemExit) as exc:  # recorded with the cell; the sweep goes on
        row["status"] = "failed"
        row["error"] = f"{type(exc).__name__}: {exc}"
        log("".join(traceback.format_exception(exc)).rstrip())
    row.update(wall_s=round(time.perf_counter() - t0, 3), host=socket.gethostname(), pid=os.getpid(),
               started_utc=started, finished_utc=_utc(), log="\n".join(lines))
    return row
