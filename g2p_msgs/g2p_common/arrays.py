"""Small array operations of the control ticks."""
from __future__ import annotations

import numpy as np


def clip(x, lo, hi) -> np.ndarray:
    """``np.clip(x, lo, hi)`` for ``lo <= hi``, at about a third of its cost per call.

    ``np.clip`` goes through numpy's Python-level wrappers, which cost more than the clipping
    itself on the few numbers of a tick. The values are the same, NaN included; only an input
    of exactly -0.0 at a bound of 0.0 may come out as 0.0 where ``np.clip`` keeps -0.0.
    """
    return np.minimum(np.maximum(x, lo), hi)
