"""Realtime mode, services, runtime parameter changes and the ros2_control effort interface."""

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger
from support.ros import DEEP, fresh_domain, listener, nodes, simulator_status, spin_until

from snake_control.gait import Gait
from snake_sim import topics
from snake_sim.ros.cdr import JointStateEncoder, decode_joint_state
from snake_sim.ros.interface import joint_names, to_stamp
from snake_sim.stamps import stamp_ns

pytestmark = pytest.mark.slow  # every test here starts processes

N = 10


def call(node, ex, srv_type, name, request, timeout=30.0):
    client = node.create_client(srv_type, name)
    assert client.wait_for_service(timeout_sec=timeout), f"{name} not offered"
    future = client.call_async(request)
    assert spin_until(ex, future.done, timeout), f"{name} did not answer"
    return future.result()


def test_realtime_mode_with_the_controller_keeps_up_and_stays_stable():
    domain = fresh_domain()
    diags, largest = [], []  # (stamp s, largest |phi_i|) of each state
    with listener(domain) as (node, ex):
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags.append, 100)
        node.create_subscription(JointState, topics.JOINT_STATES, lambda m: largest.append(
            (m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, float(np.max(np.abs(m.position))))), DEEP)
        with nodes(domain, {"simulator": ["mode:=realtime"], "controller": []}):
            ok = spin_until(ex, lambda: float(simulator_status(diags).get("sim_time", 0)) > 4.0, timeout=60)
    assert ok, simulator_status(diags)
    status = simulator_status(diags)
    assert status["mode"] == "realtime" and status["numerical_health"] == "ok"
    # Keeps up: the step rate over the last second is real time (some slack for a loaded CI box).
    assert float(status["real_time_factor"]) > 0.8, status
    assert float(status["sim_time"]) <= float(status["wall_seconds"]) + 0.01
    assert int(status["stale_commands"]) == 0
    alpha = math.radians(20.0)
    # Tracking the gait, neither frozen nor diverging (a diverging loop leaves any bound by far). Over the
    # last two seconds the bound leaves room for the overshoot of commands a loaded machine delivers late;
    # over the whole run also for the start, where a busy core delays the controller's first commands
    # (2.7 alpha measured beside a busy core).
    t_end = max(t for t, _ in largest)
    assert 0.5 * alpha < max(a for t, a in largest if t > t_end - 2.0) < 2.5 * alpha
    assert max(a for _, a in largest) < 4.0 * alpha


def test_pause_and_reset_services():
    domain = fresh_domain()
    stamps: list[int] = []
    states: list[JointState] = []

    def on_state(m):
        stamps.append(stamp_ns(m.header.stamp))
        states.append(m)

    phi0 = Gait.from_degrees(N, 20, 70, 20).reference(0.0)[0]
    with listener(domain) as (node, ex):
        node.create_subscription(JointState, topics.JOINT_STATES, on_state, DEEP)
        with nodes(domain, {"simulator": [], "controller": []}):
            assert spin_until(ex, lambda: max(stamps, default=0) > 300_000_000, timeout=60)
            assert call(node, ex, SetBool, topics.SIMULATOR_PAUSE, SetBool.Request(data=True)).success
            spin_until(ex, lambda: False, timeout=0.3)
            held = max(stamps)
            spin_until(ex, lambda: False, timeout=0.7)
            assert max(stamps) == held  # nothing advances while paused
            assert call(node, ex, SetBool, topics.SIMULATOR_PAUSE, SetBool.Request(data=False)).success
            assert spin_until(ex, lambda: max(stamps) > held + 50_000_000, timeout=30)
            before = len(states)
            answer = call(node, ex, Trigger, topics.SIMULATOR_RESET, Trigger.Request())
            assert answer.success and "reset" in answer.message
            # Lockstep keeps running while the request travels: wait for the reset state itself.
            assert spin_until(ex, lambda: any(np.allclose(m.position, phi0, atol=1e-12) for m in states[before:]),
                              timeout=30)
    after = states[before:]
    first = next(m for m in after if np.allclose(m.position, phi0, atol=1e-12))  # back at the start pose
    assert stamp_ns(first.header.stamp) >= held  # while sim time keeps running
    assert all(b >= a for a, b in zip(stamps, stamps[1:], strict=False))  # resends at most, never backwards


def _double(name, value):
    return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value))


def test_controller_refuses_impossible_parameters_and_changes_omega_phase_continuously():
    domain = fresh_domain()
    refs: dict[int, list] = {}
    with listener(domain) as (node, ex):
        node.create_subscription(JointState, topics.REFERENCE,
                                 lambda m: refs.setdefault(stamp_ns(m.header.stamp), []).append(list(m.position)),
                                 DEEP)
        pub = node.create_publisher(JointState, topics.JOINT_STATES, DEEP)
        with nodes(domain, {"controller": ["reference_decimation:=1"]}):
            assert spin_until(ex, lambda: pub.get_subscription_count() > 0, timeout=60)
            spin_until(ex, lambda: False, timeout=0.3)

            def state(t_ns):
                m = JointState(name=joint_names(N), position=[0.0] * (N - 1), velocity=[0.0] * (N - 1))
                m.header.stamp = to_stamp(t_ns)
                pub.publish(m)

            state(1_000_000_000)
            assert spin_until(ex, lambda: 1_000_000_000 in refs, timeout=10)
            bad = call(node, ex, SetParameters, "/controller/set_parameters",
                       SetParameters.Request(parameters=[_double("omega", -1.0)])).results[0]
            assert not bad.successful and "omega" in bad.reason
            good = call(node, ex, SetParameters, "/controller/set_parameters",
                        SetParameters.Request(parameters=[_double("omega", math.radians(100.0))])).results[0]
            assert good.successful
            state(1_000_000_000)
            state(1_001_000_000)
            assert spin_until(ex, lambda: len(refs.get(1_000_000_000, [])) == 2 and 1_001_000_000 in refs, timeout=10)
    before, after = np.array(refs[1_000_000_000][0]), np.array(refs[1_000_000_000][1])
    assert np.max(np.abs(after - before)) < 1e-12  # no jump where omega changed
    step = np.max(np.abs(np.array(refs[1_001_000_000][0]) - after))
    assert 0 < step < math.radians(20) * math.radians(100) * 1e-3 * 1.01  # |dphi*/dt| <= alpha omega


def test_effort_controller_commands_drive_the_joints_in_realtime():
    domain = fresh_domain()
    states, diags = [], []
    with listener(domain) as (node, ex):
        node.create_subscription(JointState, topics.JOINT_STATES, states.append, DEEP)
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags.append, 100)
        pub = node.create_publisher(Float64MultiArray, topics.EFFORT_COMMANDS, 10)
        with nodes(domain, {"simulator": ["mode:=realtime"]}):
            assert spin_until(ex, lambda: bool(states) and pub.get_subscription_count() > 0, timeout=60)
            torque = [0.01 * (i + 1) for i in range(N - 1)]
            pub.publish(Float64MultiArray(data=[1.0, 2.0]))  # wrong length: rejected, counted
            pub.publish(Float64MultiArray(data=torque))
            assert spin_until(ex, lambda: np.allclose(states[-1].effort, torque), timeout=10)
            assert spin_until(ex, lambda: simulator_status(diags).get("rejected_commands") == "1", timeout=5)
            pub.publish(Float64MultiArray(data=[math.nan] * (N - 1)))
            assert spin_until(ex, lambda: simulator_status(diags).get("rejected_commands") == "2", timeout=5)
    assert np.allclose(states[-1].effort, torque)  # the last valid command stays in force


def test_a_diverging_simulation_stops_with_an_error_instead_of_publishing_garbage():
    # Effort mode holds the eq. (20) torque over 1 ms: unstable with the paper's gains (docs/ros.md).
    domain = fresh_domain()
    diags, states = [], []
    with listener(domain) as (node, ex):
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags.append, 100)
        node.create_subscription(JointState, topics.JOINT_STATES, states.append, DEEP)
        with nodes(domain, {"simulator": ["command_mode:=effort"], "controller": []}):
            def stopped():
                return any(st.name == topics.SIMULATOR_STATUS and st.level == DiagnosticStatus.ERROR
                           for m in diags for st in m.status)

            assert spin_until(ex, stopped, timeout=60), simulator_status(diags)
            count = len(states)
            spin_until(ex, lambda: False, timeout=1.0)
    status = simulator_status(diags)
    assert status["numerical_health"] == "diverged"
    assert all(np.all(np.isfinite(m.position)) and np.all(np.abs(m.velocity) <= 100.0) for m in states)
    assert len(states) <= count + 5  # nothing new after the stop (a resend at most)


def test_simulator_refuses_parameters_that_cannot_change_at_runtime_and_applies_the_rest():
    from rcl_interfaces.srv import GetParameters

    domain = fresh_domain()
    with listener(domain) as (node, ex):
        with nodes(domain, {"simulator": ["start_paused:=true"]}):
            assert spin_until(ex, lambda: node.count_publishers(topics.JOINT_STATES) > 0, timeout=60)
            refused = call(node, ex, SetParameters, "/simulator/set_parameters",
                           SetParameters.Request(parameters=[_double("control_period", -0.001)])).results[0]
            assert not refused.successful and "read-only parameter: control_period" in refused.reason
            applied = call(node, ex, SetParameters, "/simulator/set_parameters",
                           SetParameters.Request(parameters=[_double("stop_distance", 2.5)])).results[0]
            assert applied.successful
            values = call(node, ex, GetParameters, "/simulator/get_parameters",
                          GetParameters.Request(names=["control_period", "stop_distance"])).values
    assert [v.double_value for v in values] == [0.001, 2.5]


def test_the_controller_rejects_bytes_that_are_no_joint_state_and_answers_the_next_good_one():
    domain = fresh_domain()
    answers, raw_answers = [], []
    names = joint_names(N)
    with listener(domain) as (node, ex):
        node.create_subscription(JointState, topics.JOINT_COMMAND, answers.append, DEEP)
        node.create_subscription(JointState, topics.JOINT_COMMAND, raw_answers.append, DEEP, raw=True)
        states = node.create_publisher(JointState, topics.JOINT_STATES, DEEP)
        with nodes(domain, {"controller": []}) as (controller,):
            assert spin_until(ex, lambda: states.get_subscription_count() > 0, timeout=60)
            spin_until(ex, lambda: False, timeout=0.5)
            good = JointState(name=names, position=[0.1] * (N - 1), velocity=[0.0] * (N - 1))
            good.header.stamp = to_stamp(3_000_000)
            for garbage in (b"\x00\x01\x00\x00" + b"\xff" * 64, b"\x01", JointStateEncoder(
                    names, N - 1, N - 1, 0).encode(1_000_000, [0.1] * (N - 1), [0.0] * (N - 1))[:-8]):
                states.publish(garbage)
            states.publish(good)
            assert spin_until(ex, lambda: len(answers) >= 1 and len(raw_answers) >= 1, timeout=10)
            spin_until(ex, lambda: False, timeout=0.3)
            assert controller.poll() is None
        assert [stamp_ns(m.header.stamp) for m in answers] == [3_000_000]  # only the good state was answered
        command = answers[0]
        # The controller's own bytes are what a typed publisher of the same message sends.
        expected = JointState(name=names, position=command.position, velocity=command.velocity, effort=command.effort)
        expected.header.stamp = command.header.stamp
        echo = []
        node.create_subscription(JointState, "/cdr_check", echo.append, DEEP, raw=True)
        check = node.create_publisher(JointState, "/cdr_check", DEEP)
        assert spin_until(ex, lambda: check.get_subscription_count() > 0, timeout=10)
        check.publish(expected)
        assert spin_until(ex, lambda: bool(echo), timeout=10)
        assert echo[0] == raw_answers[0]
        assert decode_joint_state(raw_answers[0]).name == tuple(names)


def test_the_topic_based_hardware_interface_steps_on_ros2_control_commands_by_joint_name():
    """The simulator as a ros2_control robot (hardware_interface topic_based, lockstep), driven by the
    stand-in for the controller manager with TopicBasedSystem and a forward position controller."""
    from std_msgs.msg import String

    from snake_control.ros.topic_based_stand_in import COMMANDS_QOS, TopicBasedStandIn
    from snake_sim.ros.interface import QOS_LATCHED

    gait = Gait.from_degrees(N, 20.0, 70.0, 20.0, 0.0)
    domain = fresh_domain()
    states: list = []
    description: list[str] = []
    with listener(domain) as (node, ex):
        node.create_subscription(String, topics.ROBOT_DESCRIPTION, lambda m: description.append(m.data), QOS_LATCHED)
        node.create_subscription(JointState, "/robot_joint_states", states.append, DEEP)
        stray = node.create_publisher(JointState, "/robot_joint_commands", COMMANDS_QOS)
        with nodes(domain, {"simulator": ["hardware_interface:=topic_based"]}) as (sim,):
            assert spin_until(ex, lambda: bool(states) and stray.get_subscription_count() > 0, timeout=60)
            assert node.count_subscribers(topics.JOINT_COMMAND) == 0  # one command source only
            # Unknown names are ignored (and said once); a subset leaves the other joints' targets alone.
            # Each stray command steps one period: wait for its new state (a resent one, on a loaded
            # machine, is not it), and give the stand-in the newest state, as its first cycle reads.
            newest = lambda: max(stamp_ns(m.header.stamp) for m in states)  # noqa: E731
            for _ in range(2):
                stray.publish(JointState(name=["joint_2", "tail_fin"], position=[0.0, 1.0]))
                assert spin_until(ex, lambda before=newest(): newest() > before, timeout=10)
            stand_in = TopicBasedStandIn(node, gait)
            stand_in.on_state(max(states, key=lambda m: stamp_ns(m.header.stamp)))
            assert spin_until(ex, lambda: len(states) > 3000, timeout=120)
        err = sim.stderr.read()
    assert err.count("tail_fin") == 1, err
    # A state the simulator resent while it waited (RESEND_AFTER, on a loaded machine) counts once.
    states = list({stamp_ns(m.header.stamp): m for m in reversed(states)}.values())[::-1]
    stamps = [stamp_ns(m.header.stamp) for m in states]
    assert stamps == list(range(0, 1_000_000 * len(states), 1_000_000))  # one period per command
    assert all(list(m.name) == joint_names(N) and len(m.effort) == N - 1 for m in states)
    late = states[1000:]  # past the first second: the position servo tracks phi*(t)
    error = [np.abs(np.array(m.position) - gait.reference(stamp_ns(m.header.stamp) * 1e-9)[0]).max() for m in late]
    assert max(error) < math.radians(3.0)
    # The same commands on the ROS-free session give the same states: the node only converts messages.
    import yaml
    from support.ros import PARAMS

    from snake_energy.launch.params_file import derived_overrides
    from snake_sim.engine.simulator_config import SimulatorConfig
    from snake_sim.ros.topic_commands import TopicCommands

    values = yaml.safe_load(PARAMS.read_text())["simulator"]["ros__parameters"]
    overrides = (o.split(":=") for o in derived_overrides(PARAMS, 0.0)["simulator"])
    values.update({k: yaml.safe_load(v) for k, v in overrides})
    session = SimulatorConfig(**values, hardware_interface="topic_based").session()
    commands = TopicCommands(joint_names(N))
    for k, msg in enumerate(states[:-1]):
        if k < 2:
            commands.update(["joint_2", "tail_fin"], [0.0, 1.0], [], [])
        else:
            commands.update(joint_names(N), gait.reference(stamp_ns(msg.header.stamp) * 1e-9)[0], [], [])
        setpoint = commands.setpoint(session.kp, session.kd, np.full(N - 1, session.kd[0]))
        session.offer(setpoint.at(*session.joints()), session.stamp_ns)
        assert np.array(states[k + 1].position) == pytest.approx(session.joints()[0], abs=1e-12), k
    assert "<plugin>topic_based_ros2_control/TopicBasedSystem</plugin>" in description[-1]
    assert '<param name="joint_commands_topic">/robot_joint_commands</param>' in description[-1]


def test_a_state_resent_to_a_late_controller_adds_no_work_or_odometry_between_their_stamps():
    """Lockstep resends a state no command has answered (every RESEND_AFTER); between two odometry
    stamps that resend must not publish work or odometry at its own stamp, or a loop paused there (the
    guidance's pause at a path's end) would end the monitor's totals past the reported end."""
    from nav_msgs.msg import Odometry

    domain = fresh_domain()
    states, work, odometry = [], [], []
    with listener(domain) as (node, ex):
        node.create_subscription(JointState, topics.JOINT_STATES, states.append, DEEP)
        node.create_subscription(JointState, topics.APPLIED_WORK, work.append, DEEP)
        node.create_subscription(Odometry, topics.ODOM, odometry.append, DEEP)
        commands = node.create_publisher(JointState, topics.JOINT_COMMAND, DEEP)
        with nodes(domain, {"simulator": []}):
            assert spin_until(ex, lambda: bool(states) and bool(work) and commands.get_subscription_count() > 0,
                              timeout=60)
            spin_until(ex, lambda: False, timeout=0.5)
            answer = JointState(name=joint_names(N), position=list(states[0].position),
                                velocity=[0.0] * (N - 1), effort=[0.0] * (N - 1))
            answer.header.stamp = states[0].header.stamp  # the state at t = 0 answered, then silence
            commands.publish(answer)
            assert spin_until(ex, lambda: sum(stamp_ns(m.header.stamp) == 1_000_000 for m in states) >= 3,
                              timeout=10)  # the state at 1 ms, resent to the silent controller
    assert {stamp_ns(m.header.stamp) for m in states} == {0, 1_000_000}
    assert {stamp_ns(m.header.stamp) for m in work} == {stamp_ns(m.header.stamp) for m in odometry} == {0}
