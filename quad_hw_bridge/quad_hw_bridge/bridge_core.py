"""What the hardware bridge computes from STATE frames, without rclpy.

- :class:`DaqClockMap`: DAQ sample times to the learning computer's clock. The offset is the
  smallest (receive time - sample time) seen, allowed to creep up by ``drift_ppm`` per
  elapsed second so that a slowly drifting DAQ clock is followed; stamps stay strictly
  increasing. Each DAQ session starts a new map.
- :class:`StateDecoder`: counts to radians (calibration), velocity and acceleration by the
  shared :class:`~g2p_common.kinematics.CausalDifferentiator` (samples missing because
  frames were lost are filled by linear interpolation, so the derivative spans the right
  time), analog readings to tensions, all into a :class:`~g2p_common.robot.RobotState`.
"""
from __future__ import annotations

import numpy as np

from g2p_common.kinematics import CausalDifferentiator
from g2p_common.names import N_JOINTS, N_TENDONS
from g2p_common.robot import RobotState
from quad_hw_bridge.calibration import EncoderCalibration
from quad_hw_bridge.protocol import AnalogKind, StateFrame


class DaqClockMap:
    """Map DAQ-clock ns to local-clock ns for one DAQ session.

    Args:
        drift_ppm: how fast the offset may grow (the two clocks' rate difference bound).
    """

    def __init__(self, drift_ppm: float = 200.0) -> None:
        self._drift = drift_ppm * 1e-6
        self.reset()

    def reset(self) -> None:
        self.offset_ns: int | None = None
        self._last_daq_ns = 0
        self._last_out_ns = 0

    def map(self, daq_ns: int, local_recv_ns: int) -> int:
        """Local time of the DAQ instant ``daq_ns`` (whose frame arrived at ``local_recv_ns``)."""
        observed = local_recv_ns - daq_ns
        if self.offset_ns is None:
            self.offset_ns = observed
        else:
            creep = int(self._drift * max(0, daq_ns - self._last_daq_ns))
            self.offset_ns = min(self.offset_ns + creep, observed)
        self._last_daq_ns = daq_ns
        out = max(daq_ns + self.offset_ns, self._last_out_ns + 1)
        self._last_out_ns = out
        return out


class StateDecoder:
    """STATE frames to robot states (angles, estimated velocity, tensions).

    Args:
        calib: the encoder calibration.
        period_s: the DAQ's sample period (s).
        velocity_cutoff_hz: low-pass corner of the velocity estimate (as in the simulation).
        tension_n_per_a: tension per ampere of motor current, for current sensing (N/A).
    """

    def __init__(self, calib: EncoderCalibration, period_s: float, velocity_cutoff_hz: float,
                 tension_n_per_a: float) -> None:
        self.calib = calib
        self.period_s = period_s
        self.velocity_cutoff_hz = velocity_cutoff_hz
        self.tension_n_per_a = tension_n_per_a
        self._diff = CausalDifferentiator(N_JOINTS, period_s, velocity_cutoff_hz)
        self._last_q: np.ndarray | None = None

    def reset(self, period_s: float | None = None) -> None:
        """Forget the history (a new DAQ session, a reset); optionally a new period."""
        if period_s is not None and period_s != self.period_s:
            self.period_s = period_s
            self._diff = CausalDifferentiator(N_JOINTS, period_s, self.velocity_cutoff_hz)
        self._diff.reset()
        self._last_q = None

    def decode(self, frame: StateFrame, skipped: int, time_s: float) -> RobotState:
        """The robot state of ``frame``; ``skipped`` frames were lost just before it."""
        q = self.calib.to_rad(frame.counts)
        if skipped and self._last_q is not None:
            for k in range(1, min(skipped, 100) + 1):
                self._diff.update(self._last_q + (q - self._last_q) * (k / (skipped + 1)))
        q, v, _ = self._diff.update(q)
        self._last_q = q
        if frame.analog_kind == AnalogKind.TENSION_N:
            tension = frame.analog.copy()
        elif frame.analog_kind == AnalogKind.CURRENT_A:
            tension = np.maximum(frame.analog, 0.0) * self.tension_n_per_a
        else:
            tension = np.full(N_TENDONS, np.nan)
        return RobotState(time_s=time_s, position=q, velocity=v, effort=np.full(N_JOINTS, np.nan),
                          tension=tension, command=frame.applied_v.copy())
