"""Settings of the DAQ-side program, one flat frozen dataclass for both ways to run it.

With ROS, the ``daq_server`` node declares one parameter per field (``ParamBinder``) and a
params file sets them (``--ros-args --params-file config/daq_nidaqmx.yaml``). Without ROS
(the DAQ computer may have none), :func:`load_params_file` reads the same file's
``ros__parameters`` block and ``--set name=value`` options override single fields, so one
file serves both. Fields are flat (scalars and arrays) because ROS parameters are.

Per-joint arrays follow the joint order of g2p_common.names (8), per-motor arrays the tendon order (12).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from g2p_common.names import JOINT_NAMES, N_JOINTS, N_TENDONS, TENDON_NAMES
from quad_hw_bridge.calibration import EncoderCalibration
from quad_hw_bridge.realtime import RealtimeRequest
from quad_hw_bridge.safety import JointRange, VoltageLimits

BACKENDS = ("sim", "nidaqmx")
ANALOG_KINDS = ("tension", "current", "none")
DEFAULT_STATE_ENDPOINT = "tcp://127.0.0.1:5555"
DEFAULT_COMMAND_ENDPOINT = "tcp://127.0.0.1:5556"


def _doc(text: str, dynamic: bool = False) -> dict:
    return {"doc": text, "dynamic": dynamic}


@dataclass(frozen=True)
class DaqServerConfig:
    """Everything the DAQ side needs; see the package README for each field's meaning."""

    backend: str = field(default="sim", metadata=_doc("sim (MuJoCo plant, real time) or nidaqmx (hardware)"))
    state_endpoint: str = field(default=DEFAULT_STATE_ENDPOINT, metadata=_doc("ZeroMQ PUB bind address, states"))
    command_endpoint: str = field(default=DEFAULT_COMMAND_ENDPOINT,
                                  metadata=_doc("ZeroMQ PULL bind address, commands"))
    control_rate: float = field(default=100.0, metadata=_doc("state frames per second (Hz)"))
    watchdog_timeout: float = field(default=0.05, metadata=_doc("motors to zero after this long without a command (s)"))
    max_voltage: float = field(default=10.0, metadata=_doc("|amplifier input| limit (V)"))
    slew_rate: float = field(default=2000.0, metadata=_doc("largest voltage change per second of one motor (V/s)"))
    counts_per_rev: int = field(default=8192, metadata=_doc("decoded encoder counts per revolution"))
    zero_offset_counts: tuple[int, ...] = field(default=(0,) * N_JOINTS,
                                                metadata=_doc("count at each joint's zero (8)"))
    direction: tuple[int, ...] = field(default=(1,) * N_JOINTS, metadata=_doc("+1/-1 per joint so flexion is +"))
    joint_range_low: tuple[float, ...] = field(default=JointRange().low_rad,
                                               metadata=_doc("range trip, lower bound per joint (rad)"))
    joint_range_high: tuple[float, ...] = field(default=JointRange().high_rad,
                                                metadata=_doc("range trip, upper bound per joint (rad)"))
    curve_enabled: bool = field(default=False, metadata=_doc("encrypt and authenticate the link with CURVE"))
    curve_server_secret_file: str = field(default="", metadata=_doc("the server's .key_secret certificate"))
    curve_clients_dir: str = field(default="", metadata=_doc("folder of allowed clients' .key files ('': any)"))
    # --- real time (the loop thread; each refusal is logged and counted, the loop runs anyway) ---
    rt_priority: int = field(default=80, metadata=_doc("SCHED_FIFO priority 1-99 of the loop thread; 0 = off"))
    rt_cpu: int = field(default=-1, metadata=_doc("pin the loop thread to this CPU; -1 = any"))
    lock_memory: bool = field(default=False, metadata=_doc("mlockall the process (no page faults in the loop)"))
    gc_freeze: bool = field(default=True, metadata=_doc("freeze the objects made at start and collect only "
                                                        "young ones, in the loop's slack time"))
    busy_wait: float = field(default=0.0003, metadata=_doc("spin this long before each tick instead of "
                                                           "sleeping (s); 0 = sleep only"))
    # --- sim backend (hardware-in-the-loop stand-in) ---
    seed: int = field(default=0, metadata=_doc("seed of the simulated plant and of the emulated network"))
    physics_dt: float = field(default=0.001, metadata=_doc("physics step of the simulated plant (s)"))
    command_delay: float = field(default=0.0, metadata=_doc("plant's own command delay (s); the link adds its own"))
    mass_scale: float = field(default=1.0, metadata=_doc("simulated plant: mass factor"))
    damping_scale: float = field(default=1.0, metadata=_doc("simulated plant: joint damping factor"))
    friction_scale: float = field(default=1.0, metadata=_doc("simulated plant: joint friction factor"))
    motor_strength: tuple[float, ...] = field(default=(1.0,) * N_TENDONS, metadata=_doc("simulated plant (12)"))
    latency: float = field(default=0.0, metadata=_doc("emulated one-way network latency, each direction (s)"))
    jitter: float = field(default=0.0, metadata=_doc("emulated extra delay, uniform in [0, jitter] (s)"))
    loss: float = field(default=0.0, metadata=_doc("emulated probability that a frame is lost, each direction"))
    # --- nidaqmx backend ---
    ni_encoder_counters: tuple[str, ...] = field(default=tuple(f"Dev1/ctr{i}" for i in range(N_JOINTS)),
                                                 metadata=_doc("counter of each joint's encoder (8)"))
    ni_encoder_pulses_per_rev: int = field(default=2048, metadata=_doc("encoder pulses per revolution"))
    ni_encoder_decoding: str = field(default="X4", metadata=_doc("X1, X2 or X4 quadrature decoding"))
    ni_ao_channels: tuple[str, ...] = field(default=tuple(f"Dev2/ao{i}" for i in range(N_TENDONS)),
                                            metadata=_doc("analog output of each motor's amplifier (12)"))
    analog_kind: str = field(default="tension", metadata=_doc("what the analog inputs measure: tension, current, none"))
    ni_ai_channels: tuple[str, ...] = field(default=tuple(f"Dev3/ai{i}" for i in range(N_TENDONS)),
                                            metadata=_doc("analog input of each tendon's sensor (12)"))
    ni_ai_terminal: str = field(default="DIFF", metadata=_doc("RSE, NRSE, DIFF, PSEUDO_DIFF or DEFAULT"))
    ni_ai_min_v: float = field(default=-10.0, metadata=_doc("analog input range, low (V)"))
    ni_ai_max_v: float = field(default=10.0, metadata=_doc("analog input range, high (V)"))
    ni_ai_gain: tuple[float, ...] = field(default=(1.0,) * N_TENDONS,
                                          metadata=_doc("sensor scale, N (or A) per V (12)"))
    ni_ai_offset_v: tuple[float, ...] = field(default=(0.0,) * N_TENDONS,
                                              metadata=_doc("sensor output at zero tension (V) (12)"))
    ni_ai_sample_rate: float = field(default=1000.0,
                                     metadata=_doc("hardware-timed AI rate averaged per tick (Hz); 0 = on demand"))
    ni_read_timeout: float = field(default=0.005, metadata=_doc("timeout of one DAQmx read or write (s)"))
    ni_hw_watchdog_timeout: float = field(default=0.2,
                                          metadata=_doc("device watchdog: AO to 0 V if the program hangs (s); 0 off"))

    @property
    def period_s(self) -> float:
        return 1.0 / self.control_rate

    def calibration(self) -> EncoderCalibration:
        return EncoderCalibration(self.counts_per_rev, tuple(self.zero_offset_counts), tuple(self.direction))

    def realtime(self) -> RealtimeRequest:
        return RealtimeRequest(self.rt_priority, self.rt_cpu, self.lock_memory, self.gc_freeze)

    def limits(self) -> VoltageLimits:
        return VoltageLimits(self.max_voltage, self.slew_rate)

    def joint_range(self) -> JointRange:
        return JointRange(tuple(self.joint_range_low), tuple(self.joint_range_high))


def validate(cfg: DaqServerConfig) -> None:
    """Check a configuration as a whole.

    Raises:
        ValueError: naming the first bad field and what it should be.
    """
    if cfg.backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {cfg.backend!r}")
    for name in ("state_endpoint", "command_endpoint"):
        ep = getattr(cfg, name)
        if not ep.startswith(("tcp://", "ipc://", "inproc://")):
            raise ValueError(f"{name} must be a ZeroMQ address like tcp://127.0.0.1:5555 or ipc:///tmp/x, got {ep!r}")
    if cfg.state_endpoint == cfg.command_endpoint:
        raise ValueError("state_endpoint and command_endpoint must differ")
    if not (math.isfinite(cfg.control_rate) and 1.0 <= cfg.control_rate <= 5000.0):
        raise ValueError(f"control_rate must be in [1, 5000] Hz, got {cfg.control_rate}")
    if not (0.0 < cfg.watchdog_timeout <= 1.0):
        raise ValueError(f"watchdog_timeout must be in (0, 1] s, got {cfg.watchdog_timeout}")
    cfg.limits()
    cfg.realtime().validate()
    if not (math.isfinite(cfg.busy_wait) and 0.0 <= cfg.busy_wait < cfg.period_s / 2):
        raise ValueError(f"busy_wait must be in [0, control period / 2) s, got {cfg.busy_wait}")
    cfg.calibration()
    cfg.joint_range()
    if cfg.curve_enabled and not cfg.curve_server_secret_file:
        raise ValueError("curve_enabled needs curve_server_secret_file (make keys with "
                         "python -m quad_hw_bridge.curve_keys DIR)")
    for name in ("physics_dt", "latency", "jitter"):
        v = getattr(cfg, name)
        if not (math.isfinite(v) and v >= 0.0):
            raise ValueError(f"{name} must be finite and >= 0 s, got {v}")
    if not 0.0 < cfg.physics_dt <= 0.01:
        raise ValueError(f"physics_dt must be in (0, 0.01] s, got {cfg.physics_dt}")
    if not 0.0 <= cfg.loss < 1.0:
        raise ValueError(f"loss must be a probability in [0, 1), got {cfg.loss}")
    if cfg.backend == "nidaqmx" and (cfg.latency or cfg.jitter or cfg.loss):
        raise ValueError("latency, jitter and loss emulate a network for the sim backend only; "
                         "set them to 0 with backend nidaqmx")
    if len(cfg.motor_strength) != N_TENDONS:
        raise ValueError(f"motor_strength needs {N_TENDONS} values, got {len(cfg.motor_strength)}")
    if len(cfg.ni_encoder_counters) != N_JOINTS:
        raise ValueError(f"ni_encoder_counters needs {N_JOINTS} counters ({', '.join(JOINT_NAMES)}), "
                         f"got {len(cfg.ni_encoder_counters)}")
    if len(set(cfg.ni_encoder_counters)) != N_JOINTS:
        raise ValueError("ni_encoder_counters names a counter twice")
    if len(cfg.ni_ao_channels) != N_TENDONS or len(set(cfg.ni_ao_channels)) != N_TENDONS:
        raise ValueError(f"ni_ao_channels needs {N_TENDONS} distinct channels ({', '.join(TENDON_NAMES)}), "
                         f"got {len(cfg.ni_ao_channels)}")
    if cfg.analog_kind not in ANALOG_KINDS:
        raise ValueError(f"analog_kind must be one of {', '.join(ANALOG_KINDS)}, got {cfg.analog_kind!r}")
    if cfg.analog_kind != "none":
        if len(cfg.ni_ai_channels) != N_TENDONS or len(set(cfg.ni_ai_channels)) != N_TENDONS:
            raise ValueError(f"ni_ai_channels needs {N_TENDONS} distinct channels, got {len(cfg.ni_ai_channels)}")
        if len(cfg.ni_ai_gain) != N_TENDONS or len(cfg.ni_ai_offset_v) != N_TENDONS:
            raise ValueError(f"ni_ai_gain and ni_ai_offset_v need {N_TENDONS} values each")
    if cfg.ni_encoder_decoding not in ("X1", "X2", "X4"):
        raise ValueError(f"ni_encoder_decoding must be X1, X2 or X4, got {cfg.ni_encoder_decoding!r}")
    if cfg.ni_ai_terminal not in ("RSE", "NRSE", "DIFF", "PSEUDO_DIFF", "DEFAULT"):
        raise ValueError(f"ni_ai_terminal must be RSE, NRSE, DIFF, PSEUDO_DIFF or DEFAULT, got {cfg.ni_ai_terminal!r}")
    if not cfg.ni_ai_min_v < cfg.ni_ai_max_v:
        raise ValueError("ni_ai_min_v must be below ni_ai_max_v")
    if cfg.ni_ai_sample_rate and cfg.ni_ai_sample_rate < cfg.control_rate:
        raise ValueError(f"ni_ai_sample_rate must be 0 (on demand) or >= control_rate, got {cfg.ni_ai_sample_rate}")
    if not 0.0 < cfg.ni_read_timeout < 1.0:
        raise ValueError(f"ni_read_timeout must be in (0, 1) s, got {cfg.ni_read_timeout}")
    if cfg.ni_hw_watchdog_timeout < 0.0:
        raise ValueError("ni_hw_watchdog_timeout must be >= 0 s (0 = off)")
    if cfg.ni_encoder_pulses_per_rev <= 0:
        raise ValueError("ni_encoder_pulses_per_rev must be > 0")


def _coerce(name: str, value: Any, default: Any) -> Any:
    if isinstance(default, tuple):
        if not isinstance(value, list | tuple):
            raise ValueError(f"{name} must be a list, got {value!r}")
        elem = type(default[0]) if default else str
        return tuple(elem(v) for v in value)
    if isinstance(default, bool):
        if isinstance(value, str):
            if value.lower() not in ("true", "false"):
                raise ValueError(f"{name} must be true or false, got {value!r}")
            return value.lower() == "true"
        return bool(value)
    return type(default)(value)


def build(overrides: dict[str, Any], base: DaqServerConfig | None = None) -> DaqServerConfig:
    """A validated configuration from ``base`` (or the defaults) with ``overrides`` applied.

    Raises:
        ValueError: on an unknown field name, a value of the wrong type, or a failed check.
    """
    base = base or DaqServerConfig()
    fields = {f.name: getattr(base, f.name) for f in dataclasses.fields(base)}
    changes = {}
    for name, value in overrides.items():
        if name not in fields:
            raise ValueError(f"unknown daq_server setting {name!r}; known: {', '.join(sorted(fields))}")
        try:
            changes[name] = _coerce(name, value, fields[name])
        except (TypeError, ValueError) as exc:
            raise ValueError(f"bad value for {name}: {exc}") from None
    cfg = dataclasses.replace(base, **changes)
    validate(cfg)
    return cfg


def load_params_file(path: str | Path, node_name: str = "daq_server") -> dict[str, Any]:
    """Read the ``ros__parameters`` of ``node_name`` (or of ``/**``) from a ROS params file.

    Raises:
        FileNotFoundError: if the file does not exist.
        ValueError: if it is not a ROS params file with that node.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"params file {path} does not exist")
    data = yaml.safe_load(path.read_text()) or {}
    for key in (node_name, f"/{node_name}", "/**"):
        block = data.get(key) if isinstance(data, dict) else None
        if isinstance(block, dict) and isinstance(block.get("ros__parameters"), dict):
            return dict(block["ros__parameters"])
    raise ValueError(f"{path} has no '{node_name}: ros__parameters:' block")


def parse_set(items: list[str]) -> dict[str, Any]:
    """``name=value`` strings (value in YAML syntax, e.g. ``direction=[1,-1,...]``) to a dict.

    Raises:
        ValueError: on an item without ``=``.
    """
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name:
            raise ValueError(f"--set expects name=value, got {item!r}")
        out[name.strip()] = yaml.safe_load(text)
    return out
