"""The swim's plan from arguments and params files, without starting anything (the unit tier)."""

import json
import math
from pathlib import Path

import pytest
import yaml

from snake_energy.launch.params_file import derived_overrides, node_parameters
from snake_energy.launch.plan import CLOSED_LOOP, LaunchError, build_parser, make_plan, parse_cpus
from snake_energy.launch.ros.domain import choose_domain
from snake_sim import defaults

ROOT = Path(__file__).resolve().parent.parent
PARAMS = ROOT / "config" / "swim.yaml"
CPUS = {0, 1}


def plan_for(*argv: str, cpus=CPUS):
    return make_plan(build_parser().parse_args(list(argv)), cpus)


def overrides_of(spec, node: str) -> dict[str, str]:
    argv = list(spec.argv)
    return dict(argv[i + 1].split(":", 1)[1].split(":=", 1) for i, a in enumerate(argv)
                if a == "-p" and argv[i + 1].startswith(f"{node}:"))


def test_separate_processes_start_the_recorder_first_then_the_loop(tmp_path):
    plan = plan_for("--bag", str(tmp_path / "bag"))
    assert [n.name for n in plan.nodes] == ["recorder", *CLOSED_LOOP]
    assert plan.mode == "lockstep" and plan.energy_source == "applied_work" and plan.recording
    sim = overrides_of(plan.node("simulator"), "simulator")
    assert sim["start_paused"] == "true" and float(sim["stop_distance"]) == defaults.DISTANCE
    phi0 = yaml.safe_load(sim["initial_joint_positions"])
    assert len(phi0) == defaults.N_LINKS - 1 and any(phi0)  # the gait's phi*(0), not a rest pose
    monitor = overrides_of(plan.node("energy_monitor"), "energy_monitor")
    assert float(monitor["gait_period"]) == pytest.approx(defaults.GAIT_PERIOD, rel=1e-15)
    assert monitor["command_wait"] == "-1"  # lockstep: exact
    assert plan.custom_data["gait_period"] == monitor["gait_period"] and plan.custom_data["n"] == "10"


def test_composed_and_realtime_change_the_processes_and_the_monitors_wait():
    plan = plan_for("--composed", "--no-bag", "--mode", "realtime")
    assert [n.name for n in plan.nodes] == ["composed"] and not plan.recording and plan.custom_data == {}
    composed = plan.node("composed")
    assert overrides_of(composed, "simulator")["mode"] == "realtime"
    assert int(overrides_of(composed, "energy_monitor")["command_wait"]) >= 0


def test_composed_records_in_its_own_process_in_lockstep_and_beside_a_recorder_in_realtime(tmp_path):
    bag = tmp_path / "bag"
    plan = plan_for("--composed", "--bag", str(bag))
    assert [n.name for n in plan.nodes] == ["composed"] and plan.recorder == "composed" and plan.recording
    argv = list(plan.node("composed").argv)
    assert argv[argv.index("-o") + 1] == str(bag) and "--all" in argv
    assert argv.index("-o") < argv.index("--ros-args")  # the recorder's options are the program's, not ROS's
    plan = plan_for("--composed", "--bag", str(tmp_path / "rt"), "--mode", "realtime", "--duration", "1")
    assert [n.name for n in plan.nodes] == ["recorder", "composed"] and plan.recorder == "recorder"
    assert "-o" not in plan.node("composed").argv
    assert plan_for("--composed", "--no-bag").recorder is None


def test_a_path_swim_adds_the_guidance_and_synchronises_the_controller(tmp_path):
    path = tmp_path / "path.yaml"
    path.write_text(yaml.safe_dump({"waypoints": [[0, 0], [2, 0], [2, 2]]}))
    plan = plan_for("--no-bag", "--path", str(path), "--initial-pose", "0", "1", "90")
    assert [n.name for n in plan.nodes] == [*CLOSED_LOOP, "guidance"]
    sim = overrides_of(plan.node("simulator"), "simulator")
    assert float(sim["stop_distance"]) == 0.0
    assert yaml.safe_load(sim["initial_pose"]) == pytest.approx([0.0, 1.0, math.pi / 2])
    assert float(overrides_of(plan.node("controller"), "controller")["joint_offset_sync_period"]) == \
        pytest.approx(defaults.TOPIC_DECIMATION * defaults.CONTROL_PERIOD)
    assert overrides_of(plan.node("guidance"), "guidance")["pause_on_complete"] == "true"


@pytest.mark.parametrize("argv, message", [
    (["--distance", "0"], "--distance must be > 0"),
    (["--distance", "nan"], "--distance must be > 0"),
    (["--time-limit", "-1"], "--time-limit must be > 0"),
    (["--duration", "inf"], "--duration must be > 0"),
    (["--domain-id", "233"], "--domain-id must be 0-232"),
    (["--initial-pose", "0", "nan", "0"], "--initial-pose must be three finite numbers"),
    (["--background-nice", "20"], "--background-nice must be 0-19"),
    (["--realtime-priority", "99"], "--realtime-priority must be 1-98"),
    (["--cpus", "0-3000000000"], "is not a CPU list"),
    (["--cpus", "x"], "is not a CPU list"),
    (["--cpus", "7"], "this process may use CPUs [0, 1]"),
    (["--simulator-cpus", "0,1"], "leaves no CPU for the other nodes"),
    (["--cpus", "0", "--simulator-cpus", "1"], "give one"),
    (["--params-file", "/nonexistent.yaml"], "params file not found"),
])
def test_impossible_arguments_are_one_line_errors(argv, message):
    with pytest.raises(LaunchError, match=message.replace("[", r"\[").replace("]", r"\]")) as info:
        plan_for("--no-bag", *argv)
    assert "\n" not in str(info.value)


def test_bad_files_are_one_line_errors(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(LaunchError, match="is a file, not a directory"):
        plan_for("--bag", str(tmp_path / "file" / "bag"))
    for log_dir in (tmp_path / "file", tmp_path / "file" / "logs"):
        with pytest.raises(LaunchError, match="cannot write logs to .* is a file, not a directory"):
            plan_for("--no-bag", "--log-dir", str(log_dir))
    (tmp_path / "exists").mkdir()
    with pytest.raises(LaunchError, match="bag directory exists"):
        plan_for("--bag", str(tmp_path / "exists"))
    binary = tmp_path / "path.yaml"
    binary.write_bytes(bytes(range(256)))
    with pytest.raises(LaunchError, match="--path"):
        plan_for("--no-bag", "--path", str(binary))
    for text in ("simulator: [1, 2]\n", "[1, 2]\n", "simulator: {ros__parameters: [1, 2]}\n"):
        params = tmp_path / "params.yaml"
        params.write_text(text)
        with pytest.raises(LaunchError, match="expected a mapping"):
            node_parameters(params, "simulator")


def test_cpu_lists():
    assert parse_cpus("0-1", CPUS) == {0, 1} and parse_cpus(" 1 ", CPUS) == {1} and parse_cpus("0,1", CPUS) == {0, 1}
    for bad in ("", "1-0", "-1", "0,,1"):
        with pytest.raises(LaunchError):
            parse_cpus(bad, CPUS)


def test_the_simulator_pinned_alone_leaves_the_rest_to_everyone_else():
    plan = plan_for("--no-bag", "--simulator-cpus", "1")
    assert plan.scheduling.cpus_for("simulator") == {1} and plan.scheduling.cpus_for("recorder") == {0}


def test_realtime_pins_the_simulator_by_default_and_lockstep_does_not():
    realtime = plan_for("--no-bag", "--mode", "realtime").scheduling
    assert realtime.cpus_for("simulator") == {1} and realtime.cpus_for("controller") == {0}
    assert plan_for("--no-bag", "--mode", "realtime", "--no-pin").scheduling.cpus_for("simulator") is None
    assert plan_for("--no-bag").scheduling.cpus_for("simulator") is None
    assert plan_for("--no-bag", "--mode", "realtime", cpus={0}).scheduling.cpus_for("simulator") is None
    assert plan_for("--no-bag", "--mode", "realtime", "--cpus", "0").scheduling.cpus_for("simulator") == {0}
    with pytest.raises(LaunchError, match="contradict"):
        plan_for("--no-bag", "--mode", "realtime", "--no-pin", "--simulator-cpus", "1")


def test_the_derived_overrides_follow_the_params_files_gait(tmp_path):
    params = tmp_path / "swim.yaml"
    data = yaml.safe_load(PARAMS.read_text())
    data["controller"]["ros__parameters"]["omega"] = 2.0
    params.write_text(yaml.safe_dump(data))
    monitor = dict(o.split(":=") for o in derived_overrides(params, 1.0)["energy_monitor"])
    assert float(monitor["gait_period"]) == pytest.approx(math.pi)


def test_a_domain_chosen_by_the_user_is_joined_unless_it_has_a_loop_and_one_chosen_here_is_free():
    graphs = {5: (["/recorder", "/rviz"], []), 7: (["/recorder", "/simulator"], ["/simulator"])}
    graph = lambda d: graphs.get(d, ([], []))  # noqa: E731
    assert choose_domain(5, None, graph=graph) == (5, ["/recorder", "/rviz"])
    assert choose_domain(None, "5", graph=graph)[0] == 5
    with pytest.raises(LaunchError, match="ROS domain 7 already has a loop: /simulator publishes"):
        choose_domain(7, None, graph=graph)
    for bad in ("x", "999"):
        with pytest.raises(LaunchError, match="ROS_DOMAIN_ID"):
            choose_domain(None, bad, graph=graph)
    asked: list[int] = []
    free, observers = choose_domain(None, None, graph=lambda d: asked.append(d) or (
        (["/other"], []) if len(asked) < 3 else ([], [])))
    assert free == asked[-1] and len(asked) == 3 and 1 <= free <= 100 and observers == []
    with pytest.raises(LaunchError, match="no free ROS domain"):
        choose_domain(None, None, attempts=2, graph=lambda d: (["/other"], []))


def test_a_realtime_duration_sets_the_time_limit_or_a_too_short_one_is_refused():
    assert plan_for("--no-bag").time_limit == 600.0
    assert plan_for("--no-bag", "--mode", "realtime", "--duration", "1200").time_limit >= 1200 * 1.1
    assert plan_for("--no-bag", "--duration", "1200").time_limit == 600.0  # lockstep runs faster than real time
    with pytest.raises(LaunchError, match="cannot hold a realtime --duration of 1200 s"):
        plan_for("--no-bag", "--mode", "realtime", "--duration", "1200", "--time-limit", "600")


def test_a_misspelled_parameter_is_a_warning_naming_the_close_match(tmp_path):
    params = tmp_path / "swim.yaml"
    data = yaml.safe_load(PARAMS.read_text())
    data["simulator"]["ros__parameters"]["contol_period"] = 0.001
    data["controller"]["ros__parameters"]["use_sim_time"] = False
    params.write_text(yaml.safe_dump(data))
    plan = plan_for("--no-bag", "--params-file", str(params))
    assert len(plan.warnings) == 1
    assert "simulator: unknown parameter 'contol_period' (did you mean 'control_period'?)" in plan.warnings[0]
    assert plan_for("--no-bag").warnings == ()


def test_a_long_path_goes_to_the_recorder_in_a_file_not_on_its_command_line(tmp_path):
    path = tmp_path / "long.yaml"
    path.write_text(yaml.safe_dump({"waypoints": [[0.5 * k, (k % 2) * 0.5] for k in range(7000)]}))
    plan = plan_for("--bag", str(tmp_path / "bag"), "--path", str(path))
    recorder = plan.node("recorder").argv
    assert sum(len(a) for a in recorder) < 2000 and "--custom-data-file" in recorder
    assert len(json.loads(plan.custom_data["path_waypoints"])) == 7000


def test_a_params_file_is_read_as_rcl_reads_it(tmp_path):
    params = tmp_path / "p.yaml"
    params.write_text("controller:\n  ros__parameters:\n    kd: 1.0e9\n    kp: 1e3\n    alpha: 0.3\n"
                      "    gait: eel_like\n")
    got = node_parameters(params, "controller")
    assert got == {"kd": 1e9, "kp": 1e3, "alpha": 0.3, "gait": "eel_like"} and isinstance(got["kd"], float)


def test_no_plots_analyses_the_bag_without_drawing():
    assert plan_for("--no-plots").plots is False and plan_for().plots is True


def test_a_topic_based_simulator_swims_without_the_suites_controller(tmp_path):
    params = yaml.safe_load(PARAMS.read_text())
    params["simulator"]["ros__parameters"].update(hardware_interface="topic_based",
                                                  joint_commands_topic="/arm/commands")
    file = tmp_path / "topic_based.yaml"
    file.write_text(yaml.safe_dump(params))
    plan = plan_for("--params-file", str(file), "--no-bag")
    assert [n.name for n in plan.nodes] == ["simulator", "energy_monitor"]
    assert plan.external_controller == ("/arm/commands", "/robot_joint_states")
    assert plan_for("--no-bag").external_controller is None
    with pytest.raises(LaunchError, match="drop --composed"):
        plan_for("--params-file", str(file), "--composed")
