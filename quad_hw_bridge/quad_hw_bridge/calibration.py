"""Encoder calibration: raw counts <-> joint angles.

    angle_rad = direction * (counts - zero_offset_counts) * 2 pi / counts_per_rev

``counts_per_rev`` is the decoded resolution (2048 pulses/rev with x4 decoding = 8192),
``zero_offset_counts`` the count at the joint's zero (leg hanging straight down) and
``direction`` +1 or -1 so that positive is flexion on every joint (the sign
convention of every joint angle in the graph). The DAQ side (for its joint-range trip) and the bridge (for the angles it
publishes) must use the same calibration; both compute :meth:`EncoderCalibration.fingerprint`
and the bridge reports a mismatch.
"""
from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from g2p_common.names import N_JOINTS


@dataclass(frozen=True)
class EncoderCalibration:
    """Counts-to-radians calibration of the 8 joint encoders (joint order of docs/interfaces.md).

    Raises:
        ValueError: on a non-positive resolution, a direction other than +1/-1, or
            arrays that are not 8 long.
    """

    counts_per_rev: int = 8192
    zero_offset_counts: tuple[int, ...] = (0,) * N_JOINTS
    direction: tuple[int, ...] = (1,) * N_JOINTS

    def __post_init__(self) -> None:
        if int(self.counts_per_rev) <= 0:
            raise ValueError(f"counts_per_rev must be > 0 (e.g. 8192 = 2048 pulses x4), got {self.counts_per_rev}")
        if len(self.zero_offset_counts) != N_JOINTS:
            raise ValueError(f"zero_offset_counts needs {N_JOINTS} values, got {len(self.zero_offset_counts)}")
        if len(self.direction) != N_JOINTS or any(int(d) not in (1, -1) for d in self.direction):
            raise ValueError(f"direction needs {N_JOINTS} values, each +1 or -1, got {list(self.direction)}")

    @property
    def rad_per_count(self) -> float:
        return 2.0 * math.pi / int(self.counts_per_rev)

    def to_rad(self, counts: Sequence[int] | np.ndarray) -> np.ndarray:
        """Joint angles (rad) from 8 raw counts."""
        c = np.asarray(counts, dtype=np.float64)
        return np.asarray(self.direction, dtype=np.float64) * (c - np.asarray(self.zero_offset_counts)) \
            * self.rad_per_count

    def to_counts(self, angle_rad: Sequence[float] | np.ndarray) -> np.ndarray:
        """Raw counts (int64, rounded) that the encoders show at these 8 angles."""
        a = np.asarray(angle_rad, dtype=np.float64)
        c = np.rint(a / self.rad_per_count * np.asarray(self.direction, dtype=np.float64))
        return c.astype(np.int64) + np.asarray(self.zero_offset_counts, dtype=np.int64)

    def fingerprint(self) -> int:
        """A CRC-32 of the calibration, sent by the DAQ side in every STATE frame."""
        packed = struct.pack(f"<i{N_JOINTS}i{N_JOINTS}b", int(self.counts_per_rev),
                             *(int(z) for z in self.zero_offset_counts), *(int(d) for d in self.direction))
        return zlib.crc32(packed) & 0xFFFFFFFF
