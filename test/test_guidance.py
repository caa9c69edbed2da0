"""Path following: the guidance laws on their own, then swims that converge, compensate a current
(ILOS, not LOS), complete a path with turns, and never jump the joint references."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from snake_control.controller import GaitController
from snake_control.gait import Gait
from snake_control.guidance import GuidanceError, PathFollower, PathSpec, wrap
from snake_control.pd import JointPD
from snake_sim import topics

STRAIGHT = ((0.0, 0.0), (15.0, 0.0))


def follower(**kw) -> PathFollower:
    return PathFollower(PathSpec(waypoints=kw.pop("waypoints", STRAIGHT), **kw))


def test_cross_track_is_positive_left_and_los_steers_back():
    f = follower(guidance="los", lookahead=2.0)
    s = f.update(0.0, (3.0, 1.0), 0.0)
    assert s.cross_track == pytest.approx(1.0) and s.along_track == pytest.approx(3.0)
    assert s.heading_reference == pytest.approx(-math.atan(0.5))  # towards the line
    diagonal = follower(waypoints=((0.0, 0.0), (10.0, 10.0)), guidance="los")
    assert diagonal.update(0.0, (0.0, 1.0), 0.0).cross_track == pytest.approx(1 / math.sqrt(2))


def test_the_offset_starts_at_zero_is_slew_limited_and_saturated():
    f = follower(guidance="los", heading_gain=2.0, max_offset=math.radians(10), max_rate=math.radians(20))
    offsets = [f.update(0.02 * k, (1.0, -2.0), 0.0).offset for k in range(100)]
    steps = np.abs(np.diff([0.0, *offsets]))
    assert offsets[0] == 0.0 and steps.max() <= math.radians(20) * 0.02 + 1e-12
    assert offsets[-1] == pytest.approx(-math.radians(10))  # below the line, heading 0: turn left, saturated
    assert wrap(3 * math.pi) == pytest.approx(math.pi)


def test_ilos_integrates_with_anti_windup():
    f = follower(guidance="ilos", lookahead=2.0, sigma=0.5)
    for k in range(500):
        s = f.update(0.02 * k, (1.0, 0.5), 0.0)
    # dy_int/dt = Delta y / ((y + sigma y_int)^2 + Delta^2): bounded by Delta / (2 sigma y_int)-ish, never y
    assert 0 < s.integral < 0.5 * 10.0
    assert s.heading_reference < -math.atan(0.5 / 2.0)  # the integral pushes harder than LOS


def test_waypoints_switch_inside_the_radius_or_when_passed():
    f = follower(waypoints=((0.0, 0.0), (5.0, 0.0), (5.0, 5.0)), acceptance_radius=0.5)
    assert f.update(0.0, (4.6, 0.1), 0.0).segment == 1 and f.state.waypoints_reached == 1
    assert f.update(0.1, (3.0, 6.0), 0.0).complete  # past the last waypoint along the last segment
    assert f.state.waypoints_reached == 2


def test_path_files_are_checked():
    spec = PathSpec.from_mapping({"waypoints": [[0, 0], [3, 4]], "guidance": "los", "max_offset": 15})
    assert spec.length == pytest.approx(5.0) and spec.max_offset == pytest.approx(math.radians(15))
    for bad, match in (({"waypoints": [[0, 0]]}, "at least two"), ({"waypoints": [[0, 0], [0, 0]]}, "same point"),
                       ({"waypoints": [[0, 0], [1, 0]], "guidance": "pid"}, "guidance"),
                       ({"waypoints": [[0, 0], [1, 0]], "lookahead": -1}, "lookahead"),
                       ({"waypoints": [[0, 0], [1, 0]], "speed": 1}, "unknown path keys"),
                       ({"waypoints": "north"}, "pairs")):
        with pytest.raises(GuidanceError, match=match):
            PathSpec.from_mapping(bad)


def gait_controller(shape: str) -> GaitController:
    alpha = 20.0 if shape == "lateral_undulation" else 40.0
    return GaitController(Gait.from_degrees(10, alpha, 70, 20, shape=shape), JointPD.create(9))


def swim(shape="lateral_undulation", waypoints=STRAIGHT, current=(0.0, 0.0), **kw):
    from snake_energy.experiments.path_swim import path_swim

    pose = kw.pop("initial_pose", (0.0, 1.0, 0.0))
    t_max = kw.pop("t_max", 300.0)
    return path_swim(gait_controller(shape), PathSpec(waypoints=waypoints, **kw), current=current,
                     initial_pose=pose, t_max=t_max)


@pytest.mark.slow
@pytest.mark.parametrize("shape", ["lateral_undulation", "eel_like"])
def test_a_straight_path_from_a_metre_off_converges(shape):
    r = swim(shape, guidance="los")
    assert r.reached and r.ended == "path complete" and r.waypoints_reached == 1
    assert abs(r.cross_track_final) < 0.1 and r.cross_track_rms < 0.1 and r.settled_at < 0.75 * r.time
    assert r.energy > 0 and r.energy_per_meter == pytest.approx(r.energy / 15.0)
    # the joint offset never jumps: at most max_rate x the guidance period between updates
    assert np.abs(np.diff(r.offset)).max() <= math.radians(40.0) * 0.02 + 1e-9


@pytest.mark.slow
def test_ilos_compensates_a_current_that_los_leaves_as_an_offset():
    """The T-RO 2017 result: a constant current across the path; LOS settles off the path, ILOS on it."""
    waypoints = ((0.0, 0.0), (30.0, 0.0))
    los = swim(waypoints=waypoints, current=(0.0, 0.03), guidance="los")
    ilos = swim(waypoints=waypoints, current=(0.0, 0.03), guidance="ilos")
    assert los.reached and ilos.reached
    late = lambda r: np.abs(r.cross_track[r.t > 0.7 * r.time]).mean()  # noqa: E731
    assert late(los) > 0.3 and late(ilos) < 0.1 and abs(ilos.cross_track_final) < 0.1


@pytest.mark.slow
def test_a_path_with_turns_is_completed():
    waypoints = ((0.0, 0.0), (8.0, 0.0), (8.0, 6.0), (0.0, 6.0))
    r = swim(waypoints=waypoints, initial_pose=(0.0, 0.0, 0.0), guidance="los", acceptance_radius=1.0,
             t_max=400.0)
    assert r.reached and r.waypoints_reached == 3 and set(r.segment) == {0, 1, 2}
    assert np.hypot(*(r.position[-1] - np.array([0.0, 6.0]))) < 1.5 or r.position[-1][0] < 0.5
    assert r.path_length == pytest.approx(22.0)


@pytest.mark.slow
def test_snake_swim_follows_a_path_file(tmp_path, capsys):
    from snake_energy.experiments.swim_cli import main

    path = tmp_path / "line.yaml"
    path.write_text("waypoints: [[0, 0], [6, 0]]\nguidance: ilos\nlookahead: 3.0\n")
    assert main(["--path", str(path), "--initial-pose", "0", "0.5", "0", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.splitlines()[-1])
    for key in ("cross_track_final", "cross_track_rms", "waypoints_reached", "path_length", "energy_per_meter"):
        assert key in out
    assert out["ended"] == "path complete" and out["path_length"] == pytest.approx(6.0)
    (tmp_path / "bad.yaml").write_text("waypoints: [[0, 0]]\n")
    with pytest.raises(SystemExit):
        main(["--path", str(tmp_path / "bad.yaml")])
    assert "at least two waypoints" in capsys.readouterr().err


@pytest.mark.slow
def test_the_same_path_through_the_nodes_gives_the_ros_free_result(tmp_path):
    import subprocess
    import sys

    from support.ros import cpu_load, env_for, fresh_domain

    from snake_energy.experiments.path_swim import path_swim

    path = tmp_path / "line.yaml"
    path.write_text("waypoints: [[0, 0], [3, 0]]\nguidance: ilos\nlookahead: 1.5\n")
    domain = fresh_domain()
    bag = tmp_path / "bag"
    with cpu_load(processes=2, seconds=150.0):  # delivery timing must not matter: both cores busy
        r = subprocess.run([sys.executable, "-m", "snake_energy.launch", "--path", str(path), "--initial-pose",
                            "0", "0.5", "0", "--bag", str(bag), "--json", "--domain-id", str(domain)],
                           env=env_for(domain), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "no stamped joint offset" not in r.stderr  # the controller never gave up waiting
    nodes = json.loads(r.stdout.splitlines()[-1])
    ros_free = path_swim(gait_controller("lateral_undulation"), PathSpec(waypoints=((0, 0), (3, 0)), guidance="ilos",
                                                                         lookahead=1.5), initial_pose=(0.0, 0.5, 0.0))
    assert nodes["ended"] == "path complete" and ros_free.reached and nodes["waypoints_reached"] == 1
    # In lockstep the controller waits for the offset answering each odometry and applies it from the next
    # state, as path_swim does: the same swim, to rounding (measured 7e-16 in energy).
    assert nodes["path_time"] == pytest.approx(ros_free.time, rel=1e-9)
    assert nodes["energy"] == pytest.approx(ros_free.energy, rel=1e-9)
    assert nodes["energy_per_meter"] == pytest.approx(ros_free.energy_per_meter, rel=1e-9)
    assert nodes["cross_track_final"] == pytest.approx(ros_free.cross_track_final, abs=1e-6)
    analysis = nodes["analysis"]  # the bag analysis reads the same from /snake/guidance and custom_data
    for key in ("energy", "cot", "distance"):  # the live monitor under load equals the bag's analysis
        assert analysis[key] == pytest.approx(analysis[f"monitor_{key}"], rel=1e-9), key
    assert analysis["waypoints_reached"] == 1 and analysis["path_complete"]
    assert analysis["cross_track_final"] == pytest.approx(nodes["cross_track_final"], abs=1e-6)
    assert analysis["path_length"] == pytest.approx(3.0)
    assert analysis["energy_per_meter"] == pytest.approx(analysis["energy"] / 3.0)
    assert (bag / "analysis" / "path_following.png").stat().st_size > 10_000
    from support.bags import read_all

    recorded = read_all(bag)  # the live monitor's path figures, as it published them
    assert recorded[topics.energy("energy_per_meter")][-1][1].data == pytest.approx(analysis["energy_per_meter"],
                                                                                    rel=1e-3)
    assert recorded[topics.energy("cross_track_rms")][-1][1].data == pytest.approx(analysis["cross_track_rms"],
                                                                                   rel=1e-2)


def test_a_custom_study_sweeps_gaits_along_a_path_with_a_current(tmp_path):
    from snake_energy.experiments.study.grid import GridError, custom_cases
    from snake_energy.experiments.study.runner import run_case

    (tmp_path / "line.yaml").write_text("waypoints: [[0, 0], [3, 0]]\nguidance: ilos\n")
    (tmp_path / "grid.yaml").write_text("n: 5\nalpha: [20, 30]\ncurrent_y: 0.02\npath: line.yaml\nstart_y: 0.3\n")
    cases = custom_cases(tmp_path / "grid.yaml")
    assert len(cases) == 2 and all(c.path == str(tmp_path / "line.yaml") and c.current_y == 0.02 for c in cases)
    row = run_case(cases[0], t_max=120.0)
    assert row["ended"] == "path complete" and row["engine"] == "fixed_step" and not row["error"]
    assert row["path_length"] == pytest.approx(3.0) and row["energy_per_meter"] > 0
    (tmp_path / "bad.yaml").write_text("path: nowhere.yaml\n")
    with pytest.raises(GridError, match="nowhere.yaml"):
        custom_cases(tmp_path / "bad.yaml")


@pytest.mark.slow
def test_a_lockstep_controller_waits_for_the_offset_of_the_last_odometry_and_gives_up_loudly():
    import math
    import time

    from sensor_msgs.msg import JointState
    from support.ros import DEEP, fresh_domain, listener, nodes, spin_until

    from snake_sim.ros import interface as ros

    domain = fresh_domain()
    names = ros.joint_names(10)
    sync = ["joint_offset_sync_period:=0.02", "joint_offset_wait:=1.0", "joint_offset_rate:=100.0"]
    with nodes(domain, {"controller": sync}) as procs, listener(domain) as (node, ex):
        commands = []
        node.create_subscription(JointState, topics.JOINT_COMMAND, lambda m: commands.append(m), DEEP)
        states = node.create_publisher(JointState, topics.JOINT_STATES, ros.QOS_STREAM)
        offsets = node.create_publisher(JointState, topics.JOINT_OFFSET_STAMPED, ros.QOS_DEEP)
        assert spin_until(ex, lambda: states.get_subscription_count() and offsets.get_subscription_count(), 20)

        def state(t):
            msg = JointState(name=names, position=[0.0] * 9, velocity=[0.0] * 9)
            msg.header.stamp = ros.to_stamp(round(t * 1e9))
            states.publish(msg)

        def offset(t, value):
            msg = JointState(name=[topics.JOINT_OFFSET_NAME], position=[value])
            msg.header.stamp = ros.to_stamp(round(t * 1e9))
            offsets.publish(msg)

        state(0.0)  # no odometry before t = 0: answered at once, no offset
        assert spin_until(ex, lambda: len(commands) == 1, 10)
        state(0.001)  # needs the answer to the odometry at 0
        assert not spin_until(ex, lambda: len(commands) == 2, 0.4)
        offset(0.0, 0.05)
        assert spin_until(ex, lambda: len(commands) == 2, 10)
        reference_0 = np.array(commands[0].position)
        shift = np.array(commands[1].position) - reference_0  # offset 0.05 in force (slew 100 rad/s x 1 ms > 0.05)
        gait_change = np.array(commands[1].position) - reference_0 - 0.05
        assert np.all(np.abs(gait_change) < 0.01) and shift.mean() == pytest.approx(0.05, abs=0.01)
        offset(0.02, 0.35)  # answers the odometry at 0.02: acts from the state after it, not at it
        state(0.02)
        assert spin_until(ex, lambda: len(commands) == 3, 10)
        step = lambda a, b: float(np.mean(np.array(commands[b].position) - np.array(commands[a].position)))  # noqa: E731
        assert abs(step(1, 2)) < 0.05  # the gait alone (0.35 when the offset acted)
        start = time.monotonic()
        state(0.041)  # the odometry at 0.04 is never answered: held for joint_offset_wait, then answered
        assert spin_until(ex, lambda: len(commands) == 4, 10)
        assert 0.9 <= time.monotonic() - start < 5.0
        assert step(2, 3) == pytest.approx(0.3, abs=0.05) and math.isfinite(commands[3].effort[0])
    err = procs[0].stderr.read()
    assert "no stamped joint offset for the state at t = 0.041 s" in err


@pytest.mark.slow
def test_a_quiet_loop_gets_the_guidance_answer_again():
    # An answer sent before the lockstep controller's subscription was matched would otherwise hold the
    # swim for joint_offset_wait and then give up the deterministic schedule.
    import rclpy
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState
    from support.ros import DEEP, fresh_domain, spin_until

    from snake_control.ros.guidance_node import RESEND_AFTER, GuidanceNode
    from snake_sim import stamps
    from snake_sim.ros import interface as ros

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=fresh_domain())
    try:
        guidance = GuidanceNode(context=ctx)
        node = rclpy.create_node("test_odometry", context=ctx)
        ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
        ex.add_node(guidance)
        ex.add_node(node)
        answers = []
        node.create_subscription(JointState, topics.JOINT_OFFSET_STAMPED, answers.append, DEEP)
        odom = node.create_publisher(Odometry, topics.ODOM, ros.QOS_DEEP)
        assert spin_until(ex, lambda: odom.get_subscription_count() > 0, 10)
        assert not spin_until(ex, lambda: answers, 3 * RESEND_AFTER)  # nothing to answer, nothing resent
        msg = Odometry()
        msg.header.stamp = ros.to_stamp(20_000_000)
        msg.pose.pose.orientation.w = 1.0
        odom.publish(msg)
        assert spin_until(ex, lambda: len(answers) >= 3, 10 * RESEND_AFTER)
        assert {stamps.stamp_ns(a.header.stamp) for a in answers} == {20_000_000}
        assert len({a.position[0] for a in answers}) == 1
    finally:
        rclpy.shutdown(context=ctx)


@pytest.mark.slow
def test_the_guidance_pauses_the_simulator_before_answering_the_odometry_that_completes_the_path():
    # A lockstep controller holds the next state until that answer, so the swim stops exactly there,
    # however late the launcher hears of it.
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState
    from std_srvs.srv import SetBool
    from support.ros import DEEP, fresh_domain, spin_until

    from snake_control.ros.guidance_node import GuidanceNode
    from snake_sim import stamps
    from snake_sim.ros import interface as ros

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=fresh_domain())
    try:
        guidance = GuidanceNode(context=ctx, parameter_overrides=[
            Parameter("waypoints", value=[0.0, 0.0, 10.0, 0.0]), Parameter("pause_on_complete", value=True)])
        node = rclpy.create_node("simulator", context=ctx)
        ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
        ex.add_node(guidance)
        ex.add_node(node)
        events = []
        node.create_service(SetBool, topics.SIMULATOR_PAUSE,
                            lambda req, res: (events.append(("pause", req.data)), res)[1])
        node.create_subscription(JointState, topics.JOINT_OFFSET_STAMPED,
                                 lambda m: events.append(("answer", stamps.stamp_ns(m.header.stamp))), DEEP)
        odom = node.create_publisher(Odometry, topics.ODOM, ros.QOS_DEEP)
        ready = lambda: odom.get_subscription_count() > 0 and guidance.pause_client.service_is_ready()  # noqa: E731
        assert spin_until(ex, ready, 10)

        def send(t_ns: int, x: float) -> None:
            msg = Odometry()
            msg.header.stamp = ros.to_stamp(t_ns)
            msg.pose.pose.position.x = x
            msg.pose.pose.orientation.w = 1.0
            odom.publish(msg)

        send(20_000_000, 1.0)
        assert spin_until(ex, lambda: ("answer", 20_000_000) in events, 10)
        assert not any(e[0] == "pause" for e in events)  # not complete yet: answered, no pause
        send(40_000_000, 10.5)  # past the last waypoint: complete
        assert spin_until(ex, lambda: ("answer", 40_000_000) in events, 10)
        assert events.index(("pause", True)) < events.index(("answer", 40_000_000))
        assert events.count(("pause", True)) == 1
    finally:
        rclpy.shutdown(context=ctx)
