"""The NI-DAQmx backend without NI hardware or drivers.

The backend is given task and watchdog factories that record every call. Each recorded
call is checked against the real ``nidaqmx`` API: the method must exist on the library's
class (Task, the channel collections, Timing, InStream, WatchdogTask), its arguments must
bind to the library's own signature, and attribute writes must hit a settable property.
So a misspelt method, a wrong keyword or a property that is not there fails here, as it
would on the DAQ computer.
"""
from __future__ import annotations

import inspect
import subprocess
import sys
from typing import Any

import nidaqmx
import nidaqmx.constants as c
import nidaqmx.system
import numpy as np
import pytest
from nidaqmx.task import InStream, Task, Timing
from nidaqmx.task.collections import AIChannelCollection, AOChannelCollection, CIChannelCollection

from g2p_common.names import JOINT_NAMES, TENDON_NAMES
from quad_hw_bridge import daq_config
from quad_hw_bridge.daq_backend import DaqBackendError
from quad_hw_bridge.nidaqmx_backend import NidaqmxBackend
from quad_hw_bridge.protocol import AnalogKind

_CHILDREN = {"ci_channels": CIChannelCollection, "ao_channels": AOChannelCollection,
             "ai_channels": AIChannelCollection, "timing": Timing, "in_stream": InStream}


class Recorder:
    """Stands in for one object of the library; records and checks every use of it."""

    def __init__(self, spec: type, path: str, log: list, returns: dict[str, Any]) -> None:
        object.__setattr__(self, "_spec", spec)
        object.__setattr__(self, "_path", path)
        object.__setattr__(self, "_log", log)
        object.__setattr__(self, "_returns", returns)
        object.__setattr__(self, "_children", {})

    def __getattr__(self, name: str) -> Any:
        spec = self._spec
        attr = inspect.getattr_static(spec, name, None)
        if attr is None:
            raise AttributeError(f"{spec.__name__} has no attribute {name!r} in nidaqmx {nidaqmx.__version__}")
        if name in _CHILDREN:
            kids = self._children
            if name not in kids:
                kids[name] = Recorder(_CHILDREN[name], f"{self._path}.{name}", self._log, self._returns)
            return kids[name]
        if not callable(attr):
            raise AttributeError(f"reading {spec.__name__}.{name} is not expected here")
        sig = inspect.signature(getattr(spec, name))

        def call(*args: Any, **kwargs: Any) -> Any:
            sig.bind(None, *args, **kwargs)  # TypeError if the library would refuse these arguments
            self._log.append((f"{self._path}.{name}", args, kwargs))
            ret = self._returns.get(f"{self._path}.{name}")
            return ret(*args, **kwargs) if callable(ret) else ret

        return call

    def __setattr__(self, name: str, value: Any) -> None:
        prop = inspect.getattr_static(self._spec, name, None)
        if not isinstance(prop, property) or prop.fset is None:
            raise AttributeError(f"{self._spec.__name__}.{name} is not a settable property")
        self._log.append((f"{self._path}.{name}=", (value,), {}))


class FakeDaq:
    """Factories for the backend and what they recorded."""

    def __init__(self, fail_on: str | None = None) -> None:
        self.log: list[tuple[str, tuple, dict]] = []
        self.tasks: dict[str, Recorder] = {}
        self.returns: dict[str, Any] = {}
        self.fail_on = fail_on

    def task(self, new_task_name: str = "") -> Recorder:
        sig = inspect.signature(Task.__init__)
        sig.bind(None, new_task_name)
        if self.fail_on and self.fail_on in new_task_name:
            raise nidaqmx.errors.DaqError(f"Device cannot be found: {new_task_name}", -200220)
        rec = Recorder(Task, new_task_name, self.log, self.returns)
        self.tasks[new_task_name] = rec
        self.log.append(("Task", (new_task_name,), {}))
        return rec

    def watchdog(self, **kwargs: Any) -> Recorder:
        inspect.signature(nidaqmx.system.WatchdogTask.__init__).bind(None, **kwargs)
        name = kwargs["task_name"]
        self.log.append(("WatchdogTask", (), kwargs))
        return Recorder(nidaqmx.system.WatchdogTask, name, self.log, self.returns)

    def calls(self, suffix: str) -> list[tuple[str, tuple, dict]]:
        return [entry for entry in self.log if entry[0].endswith(suffix)]


def _cfg(**kw) -> daq_config.DaqServerConfig:
    return daq_config.build({"backend": "nidaqmx", **kw})


def test_channel_setup_uses_the_library_api_as_configured():
    daq = FakeDaq()
    cfg = _cfg(max_voltage=8.0, ni_encoder_decoding="X4", ni_ai_terminal="RSE")
    be = NidaqmxBackend(cfg, task_factory=daq.task, watchdog_factory=daq.watchdog)
    enc = daq.calls(".ci_channels.add_ci_ang_encoder_chan")
    assert [e[2]["counter"] for e in enc] == list(cfg.ni_encoder_counters)
    assert [e[2]["name_to_assign_to_channel"] for e in enc] == list(JOINT_NAMES)
    for e in enc:
        assert e[2]["decoding_type"] == c.EncoderType.X_4 and e[2]["units"] == c.AngleUnits.TICKS
        assert e[2]["pulses_per_rev"] == 2048
    assert len(daq.calls(".start")) >= 8 + 1 + 1  # every encoder task, the AO task, the AI task

    ao = daq.calls(".ao_channels.add_ao_voltage_chan")
    assert [e[2]["physical_channel"] for e in ao] == list(cfg.ni_ao_channels)
    assert [e[2]["name_to_assign_to_channel"] for e in ao] == list(TENDON_NAMES)
    assert all(e[2]["min_val"] == -8.0 and e[2]["max_val"] == 8.0 for e in ao)
    first_write = daq.calls(".write")[0]
    assert first_write[1][0] == [0.0] * 12  # zeros before anything else is written

    ai = daq.calls(".ai_channels.add_ai_voltage_chan")
    assert [e[2]["physical_channel"] for e in ai] == list(cfg.ni_ai_channels)
    assert all(e[2]["terminal_config"] == c.TerminalConfiguration.RSE for e in ai)
    (clk,) = daq.calls(".timing.cfg_samp_clk_timing")
    assert clk[2]["rate"] == 1000.0 and clk[2]["sample_mode"] == c.AcquisitionType.CONTINUOUS
    assert daq.calls(".in_stream.overwrite=")[0][1][0] == c.OverwriteMode.OVERWRITE_UNREAD_SAMPLES

    (wd,) = daq.calls("WatchdogTask")
    assert wd[2]["device_name"] == "Dev2" and wd[2]["timeout"] == pytest.approx(0.2)
    (states,) = daq.calls(".cfg_watchdog_ao_expir_states")
    assert [s.physical_channel for s in states[1][0]] == list(cfg.ni_ao_channels)
    assert all(s.expiration_state == 0.0 and s.output_type == c.WatchdogAOExpirState.VOLTAGE for s in states[1][0])
    be.close()


def test_tasks_are_grouped_per_device():
    daq = FakeDaq()
    ao = [f"Dev{5 + i // 4}/ao{i % 4}" for i in range(12)]
    NidaqmxBackend(_cfg(ni_ao_channels=ao, analog_kind="none", ni_hw_watchdog_timeout=0.0),
                   task_factory=daq.task, watchdog_factory=daq.watchdog).close()
    assert [n for n in daq.tasks if "amplifiers" in n] == ["g2p_amplifiers_Dev5", "g2p_amplifiers_Dev6",
                                                          "g2p_amplifiers_Dev7"]
    assert not daq.calls(".ai_channels.add_ai_voltage_chan") and not daq.calls("WatchdogTask")


def test_read_scales_counts_and_averages_sensor_samples_write_and_close_zero():
    daq = FakeDaq()
    counts = iter(range(100, 10_000))
    cfg = _cfg(ni_ai_gain=(2.0,) * 12, ni_ai_offset_v=(0.5,) * 12)
    for j in JOINT_NAMES:
        daq.returns[f"g2p_encoder_{j}.read"] = lambda **kw: float(next(counts))
    daq.returns["g2p_sensors_Dev3.read"] = lambda **kw: [[1.0, 2.0, 3.0]] * 12  # 3 samples per channel
    be = NidaqmxBackend(cfg, task_factory=daq.task, watchdog_factory=daq.watchdog)
    assert be.analog_kind == AnalogKind.TENSION_N and not be.is_sim
    got_counts, analog = be.read(0.0)
    assert list(got_counts) == list(range(100, 108))
    np.testing.assert_allclose(analog, 2.0 * (2.0 - 0.5))
    (ai_read,) = daq.calls("g2p_sensors_Dev3.read")
    assert ai_read[2]["number_of_samples_per_channel"] == c.READ_ALL_AVAILABLE
    daq.returns["g2p_sensors_Dev3.read"] = lambda **kw: [[]] * 12  # nothing new: hold the last reading
    np.testing.assert_allclose(be.read(0.01)[1], 3.0)
    be.write(np.arange(12.0), 0.02)
    assert daq.calls(".write")[-1][1][0] == list(np.arange(12.0))
    be.tick(0.02)
    assert daq.calls(".reset_timer")
    be.close()
    assert daq.calls(".write")[-1][1][0] == [0.0] * 12
    assert len(daq.calls(".close")) == 8 + 1 + 1 + 1  # every task and the watchdog
    be.close()  # twice is fine


def test_a_failing_read_is_a_backend_error():
    daq = FakeDaq()

    def broken(**kw):
        raise nidaqmx.errors.DaqReadError("Counter overflow", -200141, 0)

    daq.returns["g2p_encoder_fl_hip.read"] = broken
    be = NidaqmxBackend(_cfg(analog_kind="none"), task_factory=daq.task, watchdog_factory=daq.watchdog)
    with pytest.raises(DaqBackendError, match=r"read failed.*Counter overflow"):
        be.read(0.0)
    be.close()


def test_setup_failure_names_the_cause_and_leaves_outputs_zero():
    daq = FakeDaq(fail_on="sensors")
    with pytest.raises(DaqBackendError, match=r"set-up failed.*Device cannot be found"):
        NidaqmxBackend(_cfg(), task_factory=daq.task, watchdog_factory=daq.watchdog)
    assert daq.calls(".write")[-1][1][0] == [0.0] * 12  # zeroed on the way out
    assert daq.calls(".close")


def test_real_library_without_ni_drivers_fails_cleanly():
    """With no NI-DAQmx installed, building the backend says so instead of crashing."""
    code = ("from quad_hw_bridge import daq_config\n"
            "from quad_hw_bridge.nidaqmx_backend import NidaqmxBackend\n"
            "try:\n"
            "    NidaqmxBackend(daq_config.build({'backend': 'nidaqmx'}))\n"
            "except Exception as e:\n"
            "    print(type(e).__name__, e)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert "DaqBackendError" in r.stdout and "NI-DAQmx" in r.stdout, r.stdout + r.stderr
