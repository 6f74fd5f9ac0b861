"""Checks for numeric arrays arriving from messages, files or users."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class BadArrayError(ValueError):
    """An array of the wrong length or with non-finite values."""


def finite_array(values: Sequence[float] | np.ndarray, n: int | None, what: str) -> np.ndarray:
    """Return ``values`` as a float64 array after checking its length and finiteness.

    Args:
        values: the numbers, e.g. a message field.
        n: the required length, or None to accept any length.
        what: a name for the error message, e.g. "motor command voltage".

    Returns:
        A new float64 numpy array.

    Raises:
        BadArrayError: if the length differs from ``n`` or any value is NaN or infinite.
    """
    arr = np.array(values, dtype=np.float64).reshape(-1)
    if n is not None and arr.size != n:
        raise BadArrayError(f"{what}: expected {n} values, got {arr.size}")
    if not np.isfinite(arr).all():
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise BadArrayError(f"{what}: {bad} value(s) are NaN or infinite")
    return arr
