"""The real robot's I/O through NI-DAQmx (the ``nidaqmx`` Python package).

Channel set-up, all names and scalings from :class:`~quad_hw_bridge.daq_config.DaqServerConfig`:

- one counter-input task per joint: ``ci_channels.add_ci_ang_encoder_chan`` in ticks (raw
  counts; the calibration turns them into radians), quadrature decoding X1/X2/X4, read on
  demand at each control tick. One task per counter because many devices allow only one
  software-timed counter channel per task. Incremental encoders count from 0 at task
  start: start the program with the legs hanging straight down (the joints' zero).
- one analog-output task per device: ``ao_channels.add_ao_voltage_chan`` with limits
  +-``max_voltage``, written on demand. Zeros are written at start, on every stop and at close,
  because an NI analog output keeps its last value when the program ends.
- optionally (``ni_hw_watchdog_timeout`` > 0) the device's hardware watchdog, fed every
  tick, drives every AO channel to 0 V if this program hangs or dies.
- one analog-input task per device (``analog_kind`` tension or current):
  ``ai_channels.add_ai_voltage_chan``; with ``ni_ai_sample_rate`` > 0 it samples
  continuously (``timing.cfg_samp_clk_timing``, overwrite mode) and each tick averages what
  arrived since the last one (an anti-alias box filter); else it reads one sample on demand.
  Readings are scaled as ``gain * (volts - offset_v)``.

``nidaqmx`` is imported only when the backend is built without injected factories, and it
loads the NI C library only when a task is created, so this module imports on any machine.
"""
from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import numpy as np

from g2p_common.names import JOINT_NAMES, N_JOINTS, N_TENDONS, TENDON_NAMES
from quad_hw_bridge.daq_backend import DaqBackend, DaqBackendError
from quad_hw_bridge.daq_config import DaqServerConfig
from quad_hw_bridge.protocol import AnalogKind

log = logging.getLogger("quad_hw_bridge.nidaqmx")

TaskFactory = Callable[[str], Any]
WatchdogFactory = Callable[..., Any]


def _device(channel: str) -> str:
    """'Dev2/ao3' -> 'Dev2' (a leading '/' is allowed)."""
    return channel.lstrip("/").split("/", 1)[0]


def _group_by_device(channels: tuple[str, ...]) -> list[tuple[str, list[int]]]:
    """Channel indices grouped per device, devices in order of first appearance."""
    groups: dict[str, list[int]] = {}
    for i, ch in enumerate(channels):
        groups.setdefault(_device(ch), []).append(i)
    return list(groups.items())


class NidaqmxBackend(DaqBackend):
    """Encoders, amplifier outputs and tension/current inputs on NI DAQ devices.

    Args:
        cfg: the DAQ configuration (channel names, scalings, limits).
        task_factory: builds a task from a name; default ``nidaqmx.Task``.
        watchdog_factory: builds a watchdog task (device_name=, task_name=, timeout=);
            default ``nidaqmx.system.WatchdogTask``.

    Raises:
        DaqBackendError: if a task or channel cannot be set up (the message says which and
            why; everything already created is zeroed and closed).
    """

    is_sim = False

    def __init__(self, cfg: DaqServerConfig, task_factory: TaskFactory | None = None,
                 watchdog_factory: WatchdogFactory | None = None) -> None:
        import nidaqmx.constants as c  # pure Python; needs no NI driver
        from nidaqmx.types import AOExpirationState

        if task_factory is None or watchdog_factory is None:
            import nidaqmx
            import nidaqmx.system

            task_factory = task_factory or nidaqmx.Task
            watchdog_factory = watchdog_factory or nidaqmx.system.WatchdogTask
        self._c = c
        self._cfg = cfg
        self._timeout_s = float(cfg.ni_read_timeout)
        self.analog_kind = {"tension": AnalogKind.TENSION_N, "current": AnalogKind.CURRENT_A,
                            "none": AnalogKind.NONE}[cfg.analog_kind]
        self._ci_tasks: list[Any] = []
        self._ao_tasks: list[tuple[Any, list[int]]] = []
        self._ai_tasks: list[tuple[Any, list[int]]] = []
        self._watchdogs: list[Any] = []
        self._analog = np.full(N_TENDONS, np.nan)
        self._gain = np.asarray(cfg.ni_ai_gain, dtype=np.float64)
        self._offset_v = np.asarray(cfg.ni_ai_offset_v, dtype=np.float64)
        self._closed = False
        try:
            self._setup(task_factory, watchdog_factory, AOExpirationState)
        except Exception as exc:
            self.close()
            if isinstance(exc, DaqBackendError):
                raise
            raise DaqBackendError(f"NI-DAQmx set-up failed: {type(exc).__name__}: {exc}. Check the device and "
                                  "channel names in the config (NI MAX lists them) and that NI-DAQmx is "
                                  "installed") from exc

    # --- set-up ---------------------------------------------------------------------
    def _setup(self, task_factory: TaskFactory, watchdog_factory: WatchdogFactory, expiration_state: type) -> None:
        c, cfg = self._c, self._cfg
        decoding = {"X1": c.EncoderType.X_1, "X2": c.EncoderType.X_2, "X4": c.EncoderType.X_4}[cfg.ni_encoder_decoding]
        for joint, counter in zip(JOINT_NAMES, cfg.ni_encoder_counters, strict=True):
            task = task_factory(f"g2p_encoder_{joint}")
            self._ci_tasks.append(task)
            task.ci_channels.add_ci_ang_encoder_chan(
                counter=counter, name_to_assign_to_channel=joint, decoding_type=decoding,
                zidx_enable=False, units=c.AngleUnits.TICKS,
                pulses_per_rev=int(cfg.ni_encoder_pulses_per_rev), initial_angle=0.0,
            )
            task.start()

        max_v = float(cfg.max_voltage)
        for device, idx in _group_by_device(cfg.ni_ao_channels):
            task = task_factory(f"g2p_amplifiers_{device}")
            self._ao_tasks.append((task, idx))
            for i in idx:
                task.ao_channels.add_ao_voltage_chan(
                    physical_channel=cfg.ni_ao_channels[i], name_to_assign_to_channel=TENDON_NAMES[i],
                    min_val=-max_v, max_val=max_v, units=c.VoltageUnits.VOLTS,
                )
            task.start()
        self._write_all(np.zeros(N_TENDONS))

        if cfg.ni_hw_watchdog_timeout > 0:
            for device, idx in _group_by_device(cfg.ni_ao_channels):
                wd = watchdog_factory(device_name=device, task_name=f"g2p_watchdog_{device}",
                                      timeout=float(cfg.ni_hw_watchdog_timeout))
                self._watchdogs.append(wd)
                wd.cfg_watchdog_ao_expir_states([
                    expiration_state(physical_channel=cfg.ni_ao_channels[i], expiration_state=0.0,
                                     output_type=c.WatchdogAOExpirState.VOLTAGE)
                    for i in idx
                ])
                wd.start()

        if self.analog_kind != AnalogKind.NONE:
            terminal = getattr(c.TerminalConfiguration, cfg.ni_ai_terminal)
            for device, idx in _group_by_device(cfg.ni_ai_channels):
                task = task_factory(f"g2p_sensors_{device}")
                self._ai_tasks.append((task, idx))
                for i in idx:
                    task.ai_channels.add_ai_voltage_chan(
                        physical_channel=cfg.ni_ai_channels[i], name_to_assign_to_channel=f"{TENDON_NAMES[i]}_sensor",
                        terminal_config=terminal, min_val=float(cfg.ni_ai_min_v), max_val=float(cfg.ni_ai_max_v),
                        units=c.VoltageUnits.VOLTS,
                    )
                if cfg.ni_ai_sample_rate > 0:
                    rate = float(cfg.ni_ai_sample_rate)
                    task.timing.cfg_samp_clk_timing(rate=rate, sample_mode=c.AcquisitionType.CONTINUOUS,
                                                    samps_per_chan=max(2, int(rate)))
                    task.in_stream.overwrite = c.OverwriteMode.OVERWRITE_UNREAD_SAMPLES
                task.start()

    # --- I/O --------------------------------------------------------------------------
    def _write_all(self, voltage: np.ndarray) -> None:
        for task, idx in self._ao_tasks:
            data = [float(voltage[i]) for i in idx]
            task.write(data[0] if len(data) == 1 else data, timeout=self._timeout_s)

    def read(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        try:
            counts = np.array([round(float(t.read(timeout=self._timeout_s))) for t in self._ci_tasks], dtype=np.int64)
            for task, idx in self._ai_tasks:
                if self._cfg.ni_ai_sample_rate > 0:
                    raw = task.read(number_of_samples_per_channel=self._c.READ_ALL_AVAILABLE, timeout=0.0)
                    samples = np.asarray(raw, dtype=np.float64).reshape(len(idx), -1)
                    if samples.shape[1] == 0:
                        continue  # nothing new since the last tick: hold the last reading
                    volts = samples.mean(axis=1)
                else:
                    volts = np.asarray(task.read(timeout=self._timeout_s), dtype=np.float64).reshape(-1)
                self._analog[idx] = self._gain[idx] * (volts - self._offset_v[idx])
        except Exception as exc:  # nidaqmx raises DaqError / DaqReadError; report them all alike
            raise DaqBackendError(f"NI-DAQmx read failed: {type(exc).__name__}: {exc}") from exc
        if counts.size != N_JOINTS:
            raise DaqBackendError(f"expected {N_JOINTS} encoder counts, read {counts.size}")
        return counts, self._analog.copy()

    def write(self, voltage: np.ndarray, t_s: float) -> None:
        try:
            self._write_all(voltage)
        except Exception as exc:
            raise DaqBackendError(f"NI-DAQmx write failed: {type(exc).__name__}: {exc}") from exc

    def tick(self, t_s: float) -> None:
        for wd in self._watchdogs:
            try:
                wd.reset_timer()
            except Exception as exc:
                raise DaqBackendError(f"NI-DAQmx watchdog reset failed: {type(exc).__name__}: {exc}") from exc

    def reset(self, t_s: float) -> None:
        """Motors off: the real legs then hang at rest, which is their initial state."""
        self.write(np.zeros(N_TENDONS), t_s)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._write_all(np.zeros(N_TENDONS))
        except Exception as exc:
            log.error("could not write 0 V to the amplifiers while closing: %s; switch the amplifiers off", exc)
        tasks = [t for t, _ in self._ai_tasks] + [t for t, _ in self._ao_tasks] + self._ci_tasks + self._watchdogs
        for task in tasks:
            for action in ("stop", "close"):
                try:
                    getattr(task, action)()
                except Exception as exc:
                    log.warning("NI-DAQmx %s of %s failed: %s", action, getattr(task, "name", task), exc)
