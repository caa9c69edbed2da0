"""Node parameters as data: ranges, the help text, and every node's --help (which starts no node)."""

import subprocess
import sys

import pytest

from snake_control.controller_config import ControllerConfig
from snake_control.guidance_config import GuidanceConfig
from snake_energy.monitor_config import MonitorConfig
from snake_sim.engine.simulator_config import SimulatorConfig
from snake_sim.node_params import ParamInfo, check_ranges, help_text, parameters, runtime_names

CONFIGS = (SimulatorConfig, ControllerConfig, MonitorConfig, GuidanceConfig)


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
