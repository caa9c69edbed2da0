"""Node parameters as data: ranges, the help text, and every node's --help (which starts no node)."""

import math
import subprocess
import sys

import pytest

from snake_control.controller_config import ControllerConfig
from snake_control.guidance_config import GuidanceConfig
from snake_energy.monitor_config import MonitorConfig
from snake_sim.engine.imperfections import Imperfections
from snake_sim.engine.rules import SessionRules
from snake_sim.engine.simulator_config import SimulatorConfig
from snake_sim.node_params import ParamInfo, check_ranges, help_text, parameters, runtime_names

CONFIGS = (SimulatorConfig, ControllerConfig, MonitorConfig, GuidanceConfig, SessionRules, Imperfections)


@pytest.mark.parametrize("config", CONFIGS)
def test_every_parameter_has_a_description_and_its_default_is_in_range(config):
    fields = list(parameters(config))
    assert fields and all(info.description for _, info in fields)
    check_ranges(config())  # the defaults are valid


def test_ranges_name_the_parameter_its_bound_and_its_unit():
    info = ParamInfo("gain", "N m/rad", low=0, low_open=True)
    assert info.constraint() == "> 0"
    with pytest.raises(ValueError, match=r"kp must be > 0 N m/rad; got \[1.0, -2.0\]"):
        info.check("kp", [1.0, -2.0])
    with pytest.raises(ValueError, match="must be 0 to 10"):
        ParamInfo("x", low=0, high=10).check("x", float("nan"))
    with pytest.raises(ValueError, match="mode must be one of: a, b; got 'c'"):
        ParamInfo("m", choices=("a", "b")).check("mode", "c")
    ParamInfo("n", low=2, high=100).check("n", 100)
    with pytest.raises(ValueError, match="substeps must be 0 to 1000"):
        check_ranges(SimulatorConfig(substeps=10**9))


def test_what_may_change_at_runtime():
    assert set(runtime_names(SimulatorConfig)) == {"stop_distance", "command_timeout", "stall_error_after",
                                                   "publish_decimation", "clock_decimation", "marker_decimation",
                                                   "allow_reset"}
    assert {"kp", "kd", "omega", "gait"} <= set(runtime_names(ControllerConfig))
    assert "n" not in runtime_names(ControllerConfig) and not runtime_names(MonitorConfig)


def test_the_help_text_lists_every_parameter_with_its_facts():
    text = help_text("controller", "The controller.", ControllerConfig)
    for f, _ in parameters(ControllerConfig):
        assert f"\n  {f.name}  (default " in text
    assert "kp  (default 200.0; N m/rad; > 0; runtime)" in text
    assert "n  (default 10; 2 to 100; read-only)" in text


@pytest.mark.slow
@pytest.mark.parametrize("module", ["snake_sim.ros.simulator_node", "snake_control.ros.controller_node",
                                    "snake_energy.ros.monitor_node", "snake_control.ros.guidance_node"])
def test_every_node_answers_help_without_starting(module):
    r = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.startswith("usage: ") and "parameters" in r.stdout
    assert r.stderr == ""  # no node was created: nothing logged


def _accepted(info: ParamInfo, value: float) -> bool:
    try:
        info.check("x", value)
    except ValueError:
        return False
    return True


@pytest.mark.parametrize("config", CONFIGS)
def test_the_rcl_range_of_every_number_parameter_refuses_what_its_declaration_refuses(config):
    """rcl's FloatingPointRange and IntegerRange are closed: each bound, nudged, still says the same."""
    for f, info in parameters(config):
        kind = type(f.default)
        if kind not in (int, float) or (info.low is None and info.high is None):
            continue
        low, high = info.bounds(kind)
        for bound in (b for b in (info.low, info.high) if b is not None):
            steps = (-1, 0, 1) if kind is int else (-1e-9, 0.0, 1e-9)
            for value in (kind(bound) + s for s in steps):
                assert (low <= value <= high) == _accepted(info, value), (config.__name__, f.name, value)
        if kind is float:
            assert not low <= math.inf <= high and not low <= math.nan <= high


def test_an_open_bound_becomes_the_next_value_above_it():
    assert ParamInfo("g", low=0, low_open=True).bounds(float) == (math.nextafter(0.0, 1.0), sys.float_info.max)
    assert ParamInfo("k", low=0, low_open=True).bounds(int) == (1, 2**63 - 1)
    assert ParamInfo("n", low=2, high=100).bounds(int) == (2, 100)
    assert ParamInfo("any").bounds(float) is None


@pytest.mark.slow
def test_rcl_refuses_an_out_of_range_set_by_itself_and_a_start_up_value_gets_the_declared_rule():
    import rclpy
    from rclpy.parameter import Parameter
    from support.ros import fresh_domain

    from snake_sim.ros.interface import declare_fields

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=fresh_domain())
    try:
        node = rclpy.create_node("ranges", context=context)  # no parameter callback: only rcl decides
        declare_fields(node, ControllerConfig)
        simulator = rclpy.create_node("ranges_sim", context=context)
        declare_fields(simulator, SimulatorConfig)
        for target, name, value in ((node, "omega", 0.0), (node, "omega", math.inf), (node, "kp", -1.0),
                                    (simulator, "publish_decimation", 0), (simulator, "stop_distance", -0.5)):
            result = target.set_parameters([Parameter(name, value=value)])[0]
            assert not result.successful and "out of range" in result.reason, (name, value, result.reason)
        assert node.set_parameters([Parameter("omega", value=1.0)])[0].successful
        late = rclpy.create_node("late", context=context, parameter_overrides=[Parameter("omega", value=-1.0)])
        with pytest.raises(ValueError, match=r"omega must be > 0, <= 100 rad/s; got -1.0"):
            declare_fields(late, ControllerConfig)
    finally:
        rclpy.shutdown(context=context)
