"""A baseline G2P does not have: activations from the simulator's own inverse dynamics.

For scale only. At each tick the desired (q, q', q'') go through MuJoCo's inverse dynamics of
the legs (joint torques with gravity, inertia and viscous damping at the plant's current
settings; Coulomb friction left out, as it is a constraint), and each leg's two torques are
turned into three non-negative tendon tensions through the tendon moment arms at the desired
pose:

    R_l^T f_l = tau_l,   f_l >= f_min,   minimal |f_l|

With three tendons on two joints R_l^T has a one-dimensional null space (co-contraction);
the tensions are a particular solution plus the multiple of the null vector that keeps every
tension at or above f_min (the tension controller's pretension) with the least norm. The
tensions become activations through the tension controller's setpoint law and are sent open
loop: no feedback from the measured angles.
"""
from __future__ import annotations

import numpy as np

from g2p_common.names import LEGS, N_TENDONS, leg_joint_indices, leg_tendon_indices


def leg_tensions(R_leg: np.ndarray, tau_leg: np.ndarray, f_min_n: float) -> np.ndarray:
    """Three tensions (N) >= f_min with least norm that give a leg's two joint torques.

    Args:
        R_leg: (3, 2) moment arms (m): torque on joint j per newton in tendon i.
        tau_leg: (2,) joint torques (N m).
        f_min_n: smallest allowed tension (N).

    Returns:
        (3,) tensions; if no non-negative solution exists (a torque the routing cannot make at
        this pose), the least-squares tensions clipped to f_min.
    """
    A = R_leg.T  # (2, 3): tau = A f
    f_p = np.linalg.lstsq(A, tau_leg, rcond=None)[0]
    _, _, vt = np.linalg.svd(A)
    n = vt[-1]
    if n.sum() < 0:
        n = -n
    # f = f_p + s n; each bound f_i >= f_min gives an interval for s.
    lo, hi = -np.inf, np.inf
    for fi, ni in zip(f_p, n, strict=True):
        if abs(ni) < 1e-12:
            if fi < f_min_n - 1e-12:
                return np.maximum(f_p, f_min_n)
            continue
        bound = (f_min_n - fi) / ni
        if ni > 0:
            lo = max(lo, bound)
        else:
            hi = min(hi, bound)
    if lo > hi:
        return np.maximum(f_p, f_min_n)
    s_best = -float(f_p @ n) / float(n @ n)
    return f_p + np.clip(s_best, lo, hi) * n


class InverseDynamicsOracle:
    """Open-loop activations from the plant's inverse dynamics and moment arms.

    Args:
        plant: a ``quad_sim_driver.plant.QuadPlant`` (its model, at its current settings).
        sample: t_s -> (q, q', q'') of the task.
        pretension_n: tension at activation 0 (the tension controller's).
        max_tension_n: tension at activation 1.
        lead_s: how far ahead the desired kinematics are taken (the learner's lag).
    """

    def __init__(self, plant, sample, pretension_n: float, max_tension_n: float, lead_s: float = 0.0) -> None:
        self.plant = plant
        self.sample = sample
        self.pretension_n = pretension_n
        self.max_tension_n = max_tension_n
        self.lead_s = lead_s

    def activation(self, t_s: float) -> np.ndarray:
        """12 activations (0..1) for trial time ``t_s``."""
        q, qd, qdd = self.sample(t_s + self.lead_s)
        tau = self.plant.inverse_dynamics(q, qd, qdd)
        R = self.plant.moment_arms(q)  # (12, 8)
        f = np.empty(N_TENDONS)
        for leg in LEGS:
            j = list(leg_joint_indices(leg))
            m = list(leg_tendon_indices(leg))
            f[m] = leg_tensions(R[np.ix_(m, j)], tau[j], self.pretension_n)
        a = (f - self.pretension_n) / (self.max_tension_n - self.pretension_n)
        return np.clip(a, 0.0, 1.0)
