"""Golden regression test of the learning loop: a short seeded curriculum, in-process.

Runs the in-process rig (MuJoCo plant, tension PI, learner session with the default settings)
through 20 s of babbling and two 5 s trials, and compares a fingerprint of what it did with
the one stored in ``tests/golden/learner.json``:

- every activation the learner sent, babbling and trials, tick by tick;
- the final weights of every network;
- the babbling loss and each trial's per-joint RMSE.

Three settings are run: ``default`` (the default preset), ``paper`` (the paper's G2P and nothing
else) and ``all_from_trial_1`` (the default preset with the integral feedback, the task memory
and the condition library's mid-trial look acting from the first trial, so that every addition
that acts on a tick runs in the two short trials).

The fingerprint changes when anything the learner computes changes, to the last bit. A change
that is meant to change behaviour updates the stored file in its own commit, which says why:

    python tests/test_golden_learner.py --update

The stored values are those of the pinned torch, MuJoCo and numpy on this machine kind.
"""
from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

GOLDEN = Path(__file__).resolve().parent / "golden" / "learner.json"
BABBLE_S = 20.0
TRIALS = 2
TRIAL_S = 5.0
SEED = 1


# The learner's settings of each case (beside seed); the stored fingerprints are per case.
CASES = {
    "default": {},
    "paper": {"preset": "paper"},
    "all_from_trial_1": {"ki_after": 0, "task_memory_after": 0, "contexts": True, "context_check_s": 2.0},
}


def learner_config(case: str):
    from g2p_learner.session import LearnerConfig

    settings = dict(CASES[case])
    return LearnerConfig.for_preset(settings.pop("preset", "default"), seed=SEED, **settings)


def run_curriculum(case: str = "default") -> dict:
    """Run the short curriculum under one case's settings; return its fingerprint and the numbers behind it."""
    from g2p_learner.pipeline import InProcessRig
    from quad_sim_driver.plant import PlantConfig

    rig = InProcessRig(learner_config(case), PlantConfig(seed=SEED), log=lambda _line: None)
    digest = hashlib.sha256()
    real_tick = rig.tick

    def tick():
        act, mode = real_tick()
        digest.update(np.asarray(act, dtype=np.float64).tobytes())
        return act, mode

    rig.tick = tick
    babble = rig.babble(BABBLE_S, SEED)
    trials = rig.refine(TRIALS, TRIAL_S)
    maps = rig.session.maps
    for name in sorted(maps.params):
        digest.update(maps.params[name].detach().numpy().tobytes())
    digest.update(repr(babble.train_loss).encode())
    for o in trials:
        digest.update(np.asarray(o.rmse, dtype=np.float64).tobytes())
    return {
        "fingerprint": digest.hexdigest()[:16],
        "ticks": rig.ticks,
        "babble_loss": float(babble.train_loss),
        "rmse_deg": [[float(np.degrees(v)) for v in o.rmse] for o in trials],
    }


# The default case is always in scripts/test.sh --quick (marker golden); the other two, 20 s
# together, in the full suite.
@pytest.mark.parametrize("case", [pytest.param("default", marks=pytest.mark.golden),
                                  pytest.param("paper", marks=pytest.mark.slow),
                                  pytest.param("all_from_trial_1", marks=pytest.mark.slow)])
def test_short_curriculum_matches_golden(case):
    stored = json.loads(GOLDEN.read_text())[case]
    got = run_curriculum(case)
    assert got["ticks"] == stored["ticks"], "the curriculum ran a different number of ticks"
    assert got == stored, (
        f"the learning loop's behaviour changed ({case}); if that is intended, run "
        "`python tests/test_golden_learner.py --update` and commit the new file on its own, saying why.\n"
        f"stored: {json.dumps(stored)}\nnow:    {json.dumps(got)}")


if __name__ == "__main__":
    results = {case: run_curriculum(case) for case in CASES}
    print(json.dumps(results, indent=1))
    if "--update" in sys.argv[1:]:
        GOLDEN.write_text(json.dumps(results, indent=1) + "\n")
        print(f"written {GOLDEN}")
