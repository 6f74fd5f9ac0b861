"""The packaged model (2 ms step) keeps the robot of the reference model (1 ms step).

Both plants replay the same recorded motor voltages: 60 s of babbling and one 20 s trot trial
of the in-process pipeline (tests/data/sim_commands.npz, recorded on the reference plant with
``python tests/test_sim_fast_model.py --record``). Open loop, a trot under fixed voltages is
chaotic: even a solver tolerance of 1e-6 instead of 1e-8 on the reference itself moves the
joints tens of degrees apart within 10 s. So both plants restart from the reference's state
every second and the joint paths are compared within each second (the horizon the learner's
feedback closes over many times).

Tolerances (joint angles, RMS over all joints and ticks):
- the trial: 0.05 deg (measured 0.022).
- babbling: 0.35 deg (measured 0.20). Babbling rests on a hard stop at most ticks, and where
  a joint hits one (about 9 % of ticks) the stop takes twice the time to stop it at the 2 ms
  step (MuJoCo keeps a stop's time constant at two steps or more): the one-tick error is
  0.24 deg RMS on those ticks, 0.03 deg on the others.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pytest

from quad_sim_driver.model import REFERENCE_MODEL_PATH, REFERENCE_PHYSICS_DT_S
from quad_sim_driver.plant import PlantConfig, QuadPlant, replace

DATA = Path(__file__).resolve().parent / "data" / "sim_commands.npz"
PERIOD_S = 0.01
HORIZON_TICKS = 100  # restart from the reference's state every 1 s
MV_PER_V = 1000.0  # voltages are stored in whole millivolts (int16)


def reference_plant(cfg: PlantConfig) -> QuadPlant:
    return QuadPlant(replace(cfg, physics_dt_s=REFERENCE_PHYSICS_DT_S), model_path=REFERENCE_MODEL_PATH)


def replay(plant: QuadPlant, start: np.ndarray, volts: np.ndarray,
           restarts: list[np.ndarray] | None = None) -> tuple[np.ndarray, list[np.ndarray]]:
    """Joint angles after each tick under ``volts``; the states at each horizon's start.

    With ``restarts``, the plant is put into restarts[k] at the start of horizon k.
    """
    plant.set_physics_state(start)
    q = np.empty((len(volts), 8))
    states = []
    for k, v in enumerate(volts):
        if k % HORIZON_TICKS == 0:
            if restarts is not None:
                plant.set_physics_state(restarts[k // HORIZON_TICKS])
            states.append(plant.physics_state())
        plant.write(v)
        plant.step(PERIOD_S)
        q[k] = plant.true_state()[0]
    return q, states


def horizon_error_deg(name: str) -> tuple[float, float]:
    """RMS and max (deg) of the packaged plant's joint angles against the reference's, 1 s horizons."""
    rec = np.load(DATA)
    volts = rec[f"{name}_mv"].astype(np.float64) / MV_PER_V
    start = rec[f"{name}_state"]
    cfg = PlantConfig(seed=1, sample_period_s=PERIOD_S)
    q_ref, states = replay(reference_plant(cfg), start, volts)
    q_new, _ = replay(QuadPlant(cfg), start, volts, restarts=states)
    err = np.degrees(q_new - q_ref)
    return float(np.sqrt(np.mean(err ** 2))), float(np.abs(err).max())


def test_recorded_commands_are_a_babbling_run_and_a_trot():
    rec = np.load(DATA)
    assert rec["babble_mv"].shape == (6001, 12) and rec["trial_mv"].shape[0] >= 2000
    for name in ("babble", "trial"):
        volts = rec[f"{name}_mv"] / MV_PER_V
        assert volts.std(axis=0).min() > 0.05, f"{name}: a motor never changes its command"


def test_trial_joint_paths_match_reference():
    rms, worst = horizon_error_deg("trial")
    assert rms <= 0.05, f"trial: {rms:.4f} deg RMS against the reference (max {worst:.3f})"


@pytest.mark.slow
def test_babbling_joint_paths_match_reference():
    rms, worst = horizon_error_deg("babble")
    assert rms <= 0.35, f"babbling: {rms:.4f} deg RMS against the reference (max {worst:.3f})"


def test_plants_differ_in_step_only():
    ref, new = reference_plant(PlantConfig()), QuadPlant()
    assert new.model.opt.timestep == pytest.approx(2 * ref.model.opt.timestep)
    for field in ("body_mass", "dof_damping", "dof_frictionloss", "dof_armature", "tendon_frictionloss",
                  "tendon_range", "jnt_range", "actuator_gainprm", "actuator_dynprm"):
        assert np.array_equal(getattr(ref.model, field), getattr(new.model, field)), field
    assert ref.physics_state().shape == new.physics_state().shape


def record(out: Path, babble_s: float = 60.0, trial: int = 3) -> None:
    """Record the voltages of a babbling run and of one trial on the reference plant."""
    from g2p_learner.pipeline import InProcessRig
    from g2p_learner.session import LearnerConfig

    rig = InProcessRig(LearnerConfig(seed=1), PlantConfig(seed=1), log=lambda line: None)
    rig.plant = reference_plant(replace(rig.plant.config))
    rig.plant.reset()
    sent: list[np.ndarray] = []
    write = rig.plant.write

    def recording_write(voltage: np.ndarray) -> None:
        sent.append(np.clip(np.asarray(voltage, dtype=np.float64), -10.0, 10.0))
        write(voltage)

    rig.plant.write = recording_write
    babble_state = rig.plant.physics_state()
    rig.babble(babble_s, 1)
    babble = np.array(sent)
    rig.refine(trial - 1)
    trial_state = rig.plant.physics_state()
    sent.clear()
    rig.refine(1)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out, babble_state=babble_state, trial_state=trial_state,
                        babble_mv=np.round(babble * MV_PER_V).astype(np.int16),
                        trial_mv=np.round(np.array(sent) * MV_PER_V).astype(np.int16))
    print(f"wrote {out}: babbling {len(babble)} ticks, trial {len(sent)} ticks")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--record", action="store_true", help=f"record {DATA} on the reference plant")
    args = parser.parse_args()
    if args.record:
        record(DATA)
    else:
        for name in ("trial", "babble"):
            rms, worst = horizon_error_deg(name)
            print(f"{name}: RMS {rms:.4f} deg, max {worst:.3f} deg")
    sys.exit(0)
