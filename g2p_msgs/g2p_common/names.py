"""Names and orders of the robot's legs, joints and tendons, as docs/interfaces.md fixes them.

Every array on every topic follows these orders; code indexes through the helpers here
instead of writing magic indices.
"""
from __future__ import annotations

LEGS: tuple[str, ...] = ("fl", "fr", "hl", "hr")
"""Legs: fore/hind, left/right."""

TROT_PAIRS: tuple[tuple[str, str], ...] = (("fl", "hr"), ("fr", "hl"))
"""Diagonal pairs that move in step in a trot; the two pairs are half a cycle apart."""

JOINTS_PER_LEG: tuple[str, ...] = ("hip", "knee")
TENDONS_PER_LEG: tuple[str, ...] = ("m0", "m1", "m2")

JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{j}" for leg in LEGS for j in JOINTS_PER_LEG)
TENDON_NAMES: tuple[str, ...] = tuple(f"{leg}_{m}" for leg in LEGS for m in TENDONS_PER_LEG)

N_JOINTS = len(JOINT_NAMES)  # 8
N_TENDONS = len(TENDON_NAMES)  # 12


def leg_joint_indices(leg: str) -> tuple[int, int]:
    """Indices of a leg's (hip, knee) in the 8-joint order.

    Raises:
        KeyError: for a leg name not in LEGS.
    """
    i = _leg_index(leg)
    return (2 * i, 2 * i + 1)


def leg_tendon_indices(leg: str) -> tuple[int, int, int]:
    """Indices of a leg's (m0, m1, m2) in the 12-tendon order.

    Raises:
        KeyError: for a leg name not in LEGS.
    """
    i = _leg_index(leg)
    return (3 * i, 3 * i + 1, 3 * i + 2)


def _leg_index(leg: str) -> int:
    try:
        return LEGS.index(leg)
    except ValueError:
        raise KeyError(f"unknown leg {leg!r}; legs are {', '.join(LEGS)}") from None
