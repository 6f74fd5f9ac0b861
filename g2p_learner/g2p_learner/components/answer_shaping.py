"""Answer shaping: what the controller does with a maps' answer that cannot be right.

Two parts, each on its own setting (group ``shaping``):

- :class:`MonotoneHold` (``monotone_steps`` > 1, with feedback): where the data thin out, a
  fitted map's answer can turn back as the feedback's demand grows (asked for a harder
  extension, it pulls less on the extensor), and the feedback then drives the leg away from its
  reference into a stop. For a leg whose demand at either joint exceeds ``monotone_above``
  (rad/s^2), the maps are evaluated at ``monotone_steps`` steps from the demand without feedback
  to the whole demand, and the answer that lies farthest in the direction of the first step is
  taken: the answer is held where it stops growing.
- :class:`Cocontract` (``cocontract``; with and without feedback): an answer asking for a negative
  tension, which a tendon cannot give (clipped to zero, the leg loses the torque that tension
  was to remove), is replaced by the non-negative answer whose joint accelerations, as the maps
  themselves see them, come closest to the answer's own (:func:`nearest_nonnegative`).

Measured (docs/results.md, "Answers that turn back, and tensions below zero" and "The nearest
non-negative answer where co-contraction is mixed"): fewer stuck legs in the first trials after
short babbling runs. In the reduced ablation (one seed) off gave 0.69 deg in trial 6 against the
default's 0.77, with more recoveries in trials 1-3: to be judged over seeds.
"""
from __future__ import annotations

import itertools

import numpy as np

from g2p_common.arrays import clip
from g2p_learner.tick import JOINT_IDX, Tick, TickComponent

# nearest_nonnegative's ridge unless told otherwise: the default of ``shaping.cocontract_ridge``.
COCONTRACT_RIDGE = 1e-4


class MonotoneHold(TickComponent):
    """Hold each leg's answer where it stops growing along its feedback demand."""

    name = "monotone_hold"

    def __init__(self, steps: int, above: float) -> None:
        self.above = float(above)
        self._path = np.linspace(0.0, 1.0, int(steps) + 1)[None, :, None]
        self.held = 0  # leg-ticks whose answer was held short of the whole demand

    def answer(self, ctl, tick: Tick) -> None:
        """In place on ``tick.per_leg``; ``tick.x`` becomes the inputs each leg's answer was taken at."""
        demand = tick.a_fb[JOINT_IDX]  # (4, 2)
        big = np.abs(demand).max(axis=1) > self.above
        if not big.any():
            return
        x = tick.x
        d = np.zeros_like(x)
        d[:, 4:] = demand
        path = (x - d)[:, None, :] + self._path * d[:, None, :]  # (4, steps + 1, 6)
        u = ctl.maps.predict_batch(path, clip=False, clip_inputs=True)
        first = u[:, 1] - u[:, 0]
        along = np.einsum("lko,lo->lk", u - u[:, :1], first)
        last = along.shape[1] - 1
        best = last - np.argmax(along[:, ::-1], axis=1)  # the farthest point of the largest value
        held = np.nonzero(big & (best < last))[0]
        if not held.size:
            return
        x = x.copy()
        for leg in held:
            tick.per_leg[leg] = clip(u[leg, best[leg]], 0.0, 1.0)
            x[leg] = path[leg, best[leg]]
            self.held += 1
        tick.x = x


class Cocontract(TickComponent):
    """Replace answers that ask for a negative tension by the maps' nearest non-negative one."""

    name = "cocontract"

    def __init__(self, ridge: float) -> None:
        self.ridge = float(ridge)
        self.lifted = 0  # leg-ticks whose negative tensions were replaced

    def answer(self, ctl, tick: Tick) -> None:
        per_leg = tick.per_leg
        if not (per_leg <= 0.0).any():
            return
        raw, slopes = ctl.maps.predict_slopes(tick.x)
        for leg in np.nonzero((raw < 0.0).any(axis=1))[0]:
            per_leg[leg] = clip(nearest_nonnegative(raw[leg], slopes[leg][:, 4:6], self.ridge), 0.0, 1.0)
            self.lifted += 1


# The sets of tensions left free when the others are held at zero (at least one held).
_FREE_SETS = [free for n in (0, 1, 2) for free in itertools.combinations(range(3), n)]


def nearest_nonnegative(answer: np.ndarray, slopes: np.ndarray, ridge: float = COCONTRACT_RIDGE) -> np.ndarray:
    """The non-negative tensions closest to ``answer`` in the joint accelerations they give.

    Args:
        answer: (3,) one leg's tensions; returned as they are if none is below zero.
        slopes: (3, 2) d tension / d acceleration of the leg's maps at the point asked; their
            pseudo-inverse F is the maps' view of how tensions move the two joints.
        ridge: weight of the change in tensions themselves, relative to F's size (||F||^2), so
            that among equally good answers the one nearest ``answer`` is taken.

    Returns:
        (3,) tensions >= 0 minimising d' H d with d = a - answer and H = F'F + ridge ||F||^2 I.
        With three unknowns the optimum is found by trying each set of tensions held at zero
        and solving for the others in closed form; a set whose free tensions come out negative
        is not feasible. Plain floats: this runs on the control tick.
    """
    if (answer >= 0.0).all():
        return answer.copy()
    (s00, s01), (s10, s11), (s20, s21) = slopes.tolist()
    g00 = s00 * s00 + s10 * s10 + s20 * s20
    g01 = s00 * s01 + s10 * s11 + s20 * s21
    g11 = s01 * s01 + s11 * s11 + s21 * s21
    det = g00 * g11 - g01 * g01
    if not det > 1e-12 * g00 * g11:  # the slopes in line, zero or NaN: no view of the accelerations
        return np.maximum(answer, 0.0)
    # F = (S'S)^-1 S', row by row, and H = F'F.
    f0 = [(g11 * u - g01 * v) / det for u, v in ((s00, s01), (s10, s11), (s20, s21))]
    f1 = [(g00 * v - g01 * u) / det for u, v in ((s00, s01), (s10, s11), (s20, s21))]
    h = [[f0[i] * f0[j] + f1[i] * f1[j] for j in range(3)] for i in range(3)]
    w = ridge * (h[0][0] + h[1][1] + h[2][2])
    for i in range(3):
        h[i][i] += w
    r = answer.tolist()
    best, best_cost = [0.0, 0.0, 0.0], None
    for free in _FREE_SETS:
        d = [-v for v in r]  # held at zero: the change is minus the answer
        if len(free) == 1:
            (i,) = free
            d[i] = -sum(h[i][j] * d[j] for j in range(3) if j != i) / h[i][i]
        elif len(free) == 2:
            i, k = free
            (j,) = [m for m in range(3) if m not in free]
            bi, bk = -h[i][j] * d[j], -h[k][j] * d[j]
            dd = h[i][i] * h[k][k] - h[i][k] * h[k][i]
            d[i] = (h[k][k] * bi - h[i][k] * bk) / dd
            d[k] = (h[i][i] * bk - h[k][i] * bi) / dd
        if any(r[m] + d[m] < 0.0 for m in free):
            continue
        cost = sum(d[i] * h[i][j] * d[j] for i in range(3) for j in range(3))
        if best_cost is None or cost < best_cost:
            best, best_cost = [r[m] + d[m] if m in free else 0.0 for m in range(3)], cost
    return np.array(best)
