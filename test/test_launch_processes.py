"""The launcher's process steps as plain functions (no process started: the unit tier)."""

import os

import pytest

from snake_energy.launch import plan, processes


class FakeAutogroup:
    """/proc/self/autogroup that refuses ``busy`` writes with EAGAIN first, as the kernel does to an
    unprivileged change within 100 ms of another."""

    def __init__(self, busy: int = 0, error: type[OSError] | None = None) -> None:
        self.busy, self.error, self.written = busy, error, []

    def write_text(self, text: str) -> int:
        if self.error is not None:
            raise self.error("no autogroups here")
        if self.busy:
            self.busy -= 1
            raise BlockingIOError(11, "Resource temporarily unavailable")
        self.written.append(text)
        return len(text)


@pytest.fixture
def niceness(monkeypatch):
    """This process's nice value, faked: raising the real one could not be undone."""
    state = {"nice": 3}

    def nice(increment: int) -> int:
        state["nice"] += increment
        return state["nice"]

    monkeypatch.setattr(os, "nice", nice)
    monkeypatch.setattr(os, "getpriority", lambda which, who: state["nice"])
    monkeypatch.setattr(processes, "AUTOGROUP_RETRY", 0.0)
    return state


def test_lower_priority_raises_the_nice_value_and_the_session_groups_to_match(niceness):
    group = FakeAutogroup()
    processes.lower_priority(10, group)
    assert niceness["nice"] == 13 and group.written == ["13"]


def test_lower_priority_waits_out_the_kernels_rate_limit(niceness):
    group = FakeAutogroup(busy=3)
    processes.lower_priority(10, group)
    assert group.written == ["13"] and group.busy == 0
    stubborn = FakeAutogroup(busy=100)
    processes.lower_priority(1, stubborn, attempts=4)  # gives up without an error: the nice value holds
    assert stubborn.written == [] and stubborn.busy == 96 and niceness["nice"] == 14


@pytest.mark.parametrize("error", [FileNotFoundError, PermissionError])
def test_lower_priority_without_autogroups_keeps_the_nice_value_alone(niceness, error):
    processes.lower_priority(5, FakeAutogroup(error=error))
    assert niceness["nice"] == 8


def test_lower_priority_zero_changes_nothing(niceness):
    group = FakeAutogroup()
    processes.lower_priority(0, group)
    assert niceness["nice"] == 3 and group.written == []


def test_only_the_watchers_yield():
    assert set(plan.BACKGROUND_NODES) == {"recorder", "energy_monitor"}
    assert not set(plan.BACKGROUND_NODES) & set(plan.LOOP_NODES)


def test_each_child_gets_its_placement_its_priority_and_its_nice_value():
    pinned = plan.Scheduling(realtime_priority=10, simulator_cpus=frozenset({1}), other_cpus=frozenset({0}))
    assert pinned.cpus_for("simulator") == pinned.cpus_for("composed") == {1}
    assert all(pinned.cpus_for(n) == {0} for n in ("controller", "energy_monitor", "recorder", "guidance"))
    assert pinned.priority_for("controller") == 10 and pinned.priority_for("recorder") is None
    loop = plan.Scheduling(loop_cpus=frozenset({0}), background_nice=7)
    assert loop.cpus_for("controller") == {0} and loop.cpus_for("recorder") is None
    assert loop.nice_for("recorder") == loop.nice_for("energy_monitor") == 7 and loop.nice_for("simulator") == 0


def test_the_recorder_keeps_its_last_line_for_the_error_report(tmp_path):
    children = processes.Children(plan.Scheduling(), tmp_path / "logs")
    log = (tmp_path / "logs" / "recorder.log").open("w+")
    log.write("recording\n\nrecorder: disk full\n")
    children.logs["recorder"] = log
    assert children.last_line("recorder") == "recorder: disk full"
    assert children.last_line("simulator") == "(the simulator said nothing)"


def test_a_programs_own_arguments_are_split_from_its_ros_arguments():
    from snake_sim.ros.interface import split_ros_args

    own, ros = split_ros_args(["play", "BAG", "--remap", "/a:=/b", "--ros-args", "-p", "x:=1", "--", "-l"])
    assert own == ["play", "BAG", "--remap", "/a:=/b", "-l"] and ros == ["play", "--ros-args", "-p", "x:=1"]


def test_a_childs_end_is_described_by_its_code_or_its_signal():
    assert processes.exit_description(2) == "exited with code 2"
    assert processes.exit_description(-9) == "was killed by SIGKILL"
    assert processes.exit_description(-15) == "was killed by SIGTERM"


def test_a_gated_node_joins_the_domain_the_launcher_names_or_leaves_quietly(monkeypatch):
    from snake_sim.ros.launch_gate import GATE_ENV, wait_for_launcher

    def gate(text: str | None) -> None:
        read_end, write_end = os.pipe()
        if text is not None:
            os.write(write_end, text.encode())
        os.close(write_end)
        monkeypatch.setenv(GATE_ENV, str(read_end))

    monkeypatch.delenv(GATE_ENV, raising=False)
    monkeypatch.setenv("ROS_DOMAIN_ID", "9")
    wait_for_launcher()  # no gate (ros2 run, a script): straight on
    assert os.environ["ROS_DOMAIN_ID"] == "9"
    gate("42\n")
    wait_for_launcher()
    assert os.environ["ROS_DOMAIN_ID"] == "42" and GATE_ENV not in os.environ  # its own children have none
    gate(None)  # closed without a domain: the swim did not start
    with pytest.raises(SystemExit) as left:
        wait_for_launcher()
    assert left.value.code == 0
    gate("the moon\n")
    with pytest.raises(SystemExit) as refused:
        wait_for_launcher()
    assert refused.value.code == 2
    monkeypatch.setenv(GATE_ENV, "not a descriptor")
    with pytest.raises(SystemExit) as refused:
        wait_for_launcher()
    assert refused.value.code == 2
