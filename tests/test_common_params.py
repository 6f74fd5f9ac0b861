"""ParamBinder: parameters declared from a dataclass, type checks, refusals and updates."""
import dataclasses

import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter

from g2p_common.params import ParamBinder


@dataclasses.dataclass(frozen=True)
class Settings:
    period: float = dataclasses.field(default=3.6, metadata={"dynamic": True, "doc": "s"})
    amplitude: tuple = dataclasses.field(default=(0.5, 0.5), metadata={"dynamic": True})
    count: int = 3
    task: str = "trot"


def _validate(cfg: Settings) -> None:
    if cfg.period <= 0:
        raise ValueError(f"period must be > 0 s, got {cfg.period}")


@pytest.fixture
def make_node(ros_domain):
    made = []

    def make(overrides=()):
        ctx = Context()
        rclpy.init(context=ctx)
        node = Node("params_probe", context=ctx, parameter_overrides=list(overrides))
        made.append((node, ctx))
        return node

    yield make
    for node, ctx in made:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


@pytest.mark.ros
def test_defaults_and_start_overrides_with_whole_numbers(make_node):
    node = make_node([Parameter("period", value=4), Parameter("amplitude", value=[1, 2])])
    binder = ParamBinder(node, Settings(), _validate)
    assert binder.config == Settings(period=4.0, amplitude=(1.0, 2.0))
    assert isinstance(binder.config.period, float)


@pytest.mark.ros
def test_bad_start_value_raises_value_error(make_node):
    node = make_node([Parameter("period", value=-1.0)])
    with pytest.raises(ValueError, match="period must be > 0"):
        ParamBinder(node, Settings(), _validate)
    node2 = make_node([Parameter("period", value="fast")])
    with pytest.raises(ValueError, match="expected float"):
        ParamBinder(node2, Settings(), _validate)


@pytest.mark.ros
def test_runtime_change_validated_and_reported(make_node):
    node = make_node()
    seen = []
    binder = ParamBinder(node, Settings(), _validate, on_change=seen.append)
    ok = node.set_parameters([Parameter("period", value=2.5)])[0]
    assert ok.successful and binder.config.period == 2.5 and seen[-1].period == 2.5
    bad = node.set_parameters([Parameter("period", value=0.0)])[0]
    assert not bad.successful and "period must be > 0" in bad.reason
    assert binder.config.period == 2.5 and len(seen) == 1
    wrong_type = node.set_parameters([Parameter("amplitude", value="x")])[0]
    assert not wrong_type.successful and "amplitude" in wrong_type.reason
    read_only = node.set_parameters([Parameter("count", value=5)])[0]
    assert not read_only.successful and binder.config.count == 3


@dataclasses.dataclass(frozen=True)
class Preset:
    preset: str = "fast"
    period: float = 2.0
    count: int = 3

    def with_preset(self, name):
        if name not in ("fast", "slow"):
            raise ValueError(f"preset must be fast or slow, got {name!r}")
        return dataclasses.replace(self, preset=name, **({"period": 8.0, "count": 1} if name == "slow" else {}))


@pytest.mark.ros
def test_a_preset_gives_the_defaults_and_explicit_values_override_it(make_node):
    plain = ParamBinder(make_node(), Preset())
    assert plain.config == Preset()
    slow = ParamBinder(make_node([Parameter("preset", value="slow")]), Preset())
    assert slow.config == Preset(preset="slow", period=8.0, count=1)
    node = make_node([Parameter("count", value=5), Parameter("preset", value="slow")])
    mixed = ParamBinder(node, Preset())
    assert mixed.config == Preset(preset="slow", period=8.0, count=5)
    assert node.get_parameter("period").value == 8.0  # the declared default is the preset's
    with pytest.raises(ValueError, match="fast or slow"):
        ParamBinder(make_node([Parameter("preset", value="medium")]), Preset())


@dataclasses.dataclass(frozen=True)
class Grouped:
    kp: float = dataclasses.field(default=400.0, metadata={"dynamic": True})
    seed: int = 0

    @staticmethod
    def param_name(name):
        return {"kp": "feedback.kp"}.get(name, name)


@pytest.mark.ros
def test_parameters_take_the_names_the_settings_give(make_node):
    node = make_node([Parameter("feedback.kp", value=300)])
    binder = ParamBinder(node, Grouped())
    assert binder.config == Grouped(kp=300.0)
    assert not node.has_parameter("kp") and binder.param_name("kp") == "feedback.kp"
    assert node.set_parameters([Parameter("feedback.kp", value=250.0)])[0].successful
    assert binder.config.kp == 250.0
