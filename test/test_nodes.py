"""The node executables on a private domain: lockstep against the ROS-free engine, composed, rehearsals, parameters."""

import math
import subprocess
import sys
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from support.ros import (
    DEEP,
    PARAMS,
    env_for,
    fresh_domain,
    listener,
    monitor_caught_up,
    nodes,
    simulator_status,
    spin_until,
    unpause,
)

from snake_control.controller import GaitController
from snake_control.gait import Gait
from snake_control.pd import JointPD
from snake_energy.experiments.swim import SwimOptions, initial_state, swim
from snake_sim import topics
from snake_sim.engine.imperfections import StateChannel
from snake_sim.engine.sampled import run_sampled
from snake_sim.physics.fixed_step import FixedStepIntegrator
from snake_sim.physics.model import SnakeModel
from snake_sim.robot.params import load_preset
from snake_sim.ros.cdr import JointStateEncoder
from snake_sim.ros.interface import joint_names, to_stamp
from snake_sim.stamps import stamp_ns, stamp_seconds

pytestmark = pytest.mark.slow  # every test here starts processes

N = 10


def paper_case():
    model = SnakeModel(load_preset("paper", n=N))
    ctrl = GaitController(Gait.from_degrees(N, 20, 70, 20), JointPD.create(N - 1))
    return model, ctrl


def test_lockstep_three_processes_equal_the_ros_free_engine():
    duration = 5.0
    domain = fresh_domain()
    states: dict[int, JointState] = {}
    with listener(domain) as (node, ex):
        node.create_subscription(JointState, topics.JOINT_STATES,
                                 lambda m: states.setdefault(stamp_ns(m.header.stamp), m), DEEP)
        with nodes(domain, {"simulator": ["start_paused:=true"], "controller": [], "energy_monitor": []}):
            unpause(node, ex)
            ok = spin_until(ex, lambda: max(states, default=0) >= int(duration * 1e9), timeout=240)
    assert ok, f"only reached {max(states, default=0) * 1e-9:.3f} s"
    model, ctrl = paper_case()
    run = run_sampled(model, ctrl, initial_state(model, ctrl), 1e-3, duration, FixedStepIntegrator(model))
    steps = int(round(duration * 1e3))
    assert set(range(0, steps * 1_000_000 + 1, 1_000_000)) <= set(states)  # nothing lost
    got_phi = np.array([states[k * 1_000_000].position for k in range(steps + 1)])
    got_phid = np.array([states[k * 1_000_000].velocity for k in range(steps + 1)])
    got_u = np.array([states[k * 1_000_000].effort for k in range(1, steps + 1)])
    assert np.max(np.abs(got_phi - run.phi)) < 1e-9
    assert np.max(np.abs(got_phid - run.phid)) < 1e-9
    assert np.max(np.abs(got_u - run.effort[1:])) < 1e-9
    assert list(states[0].name) == joint_names(N)


NOISY = {"encoder_resolution": 5e-4, "angle_noise": 2e-4, "rate_noise": 2e-3, "imperfection_seed": 7}
LATE_AND_LOSSY = {**NOISY, "state_latency": 2, "state_jitter": 1, "state_loss": 0.02, "command_latency": 1,
                  "command_jitter": 1, "command_loss": 0.02}


@pytest.mark.parametrize("imperfect", [NOISY, LATE_AND_LOSSY], ids=["noisy", "late_and_lossy"])
def test_lockstep_with_imperfect_sensors_and_bus_equals_the_ros_free_engine_from_the_same_seed(imperfect):
    """The imperfections are seeded draws in a fixed order: the nodes' run is the ROS-free run with the
    same sensors and bus, to rounding, so a rehearsal repeats exactly."""
    from snake_sim.engine.imperfections import DelayLine
    from snake_sim.engine.simulator_config import SimulatorConfig

    duration = 2.0
    domain = fresh_domain()
    states: dict[int, JointState] = {}
    energy: dict[str, list[float]] = {"energy": [], topics.ENERGY_MEASURED: []}
    with listener(domain) as (node, ex):
        node.create_subscription(JointState, topics.JOINT_STATES,
                                 lambda m: states.setdefault(stamp_ns(m.header.stamp), m), DEEP)
        energy_subscriptions = [
            node.create_subscription(Float64, topics.energy(name), lambda m, v=values: v.append(m.data), DEEP)
            for name, values in energy.items()]
        diags: list[DiagnosticArray] = []
        odometry: list[float] = [0.0]
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags.append, DEEP)
        node.create_subscription(Odometry, topics.ODOM, lambda m: odometry.append(stamp_seconds(m.header.stamp)),
                                 DEEP)
        overrides = ["start_paused:=true", *(f"{k}:={v!r}" for k, v in imperfect.items())]
        with nodes(domain, {"simulator": overrides, "controller": [], "energy_monitor": ["measured_energy:=true"]}):
            # The run lasts a second or so: the monitor's figures must reach us from its first.
            assert spin_until(ex, lambda: all(s.get_publisher_count() for s in energy_subscriptions), timeout=60)
            unpause(node, ex)
            ok = spin_until(ex, lambda: max(states, default=0) >= int(duration * 1e9), timeout=240)
            # Stop the loop, then let the monitor (niced, on a loaded machine, perhaps behind) work through
            # its queue until it is quiet: its last figures are then the run's.
            from std_srvs.srv import SetBool

            pause = node.create_client(SetBool, topics.SIMULATOR_PAUSE).call_async(SetBool.Request(data=True))
            assert spin_until(ex, pause.done, timeout=30)
            # A niced monitor beside the other worker's swim can be silent for longer than a second: first
            # its diagnostics say it has taken the loop's last odometry (as the launcher waits for).
            assert spin_until(ex, lambda: (monitor_caught_up(diags) or 0.0) >= odometry[-1] - 1e-9, timeout=60), \
                f"the monitor did not catch up with t = {odometry[-1]} s: {monitor_caught_up(diags)}"
            heard = [sum(map(len, energy.values())), time.monotonic()]

            def monitor_quiet() -> bool:
                count = sum(map(len, energy.values()))
                if count != heard[0]:
                    heard[:] = [count, time.monotonic()]
                return time.monotonic() - heard[1] > 1.0

            spin_until(ex, monitor_quiet, timeout=60)
    assert ok
    model, ctrl = paper_case()
    config = SimulatorConfig(**imperfect)
    imperfections = config.imperfections()
    state_rng, command_rng = imperfections.generators()
    bus = (DelayLine(config.command_latency, config.command_jitter, config.command_loss, command_rng)
           if config.command_latency or config.command_loss else None)
    run = run_sampled(model, ctrl, initial_state(model, ctrl), 1e-3, duration, FixedStepIntegrator(model),
                      StateChannel(imperfections, state_rng), bus)
    steps = int(round(duration * 1e3))
    settled = steps - 5  # states the bus may still hold when the ROS-free run ends
    delivered = [k for k in range(settled) if not np.isnan(run.measured_phi[k, 0])]
    assert [k for k in range(settled) if k * 1_000_000 in states] == delivered  # the same states lost
    got_phi = np.array([states[k * 1_000_000].position for k in delivered])
    got_phid = np.array([states[k * 1_000_000].velocity for k in delivered])
    assert np.max(np.abs(got_phi - run.measured_phi[delivered])) < 1e-12
    assert np.max(np.abs(got_phid - run.measured_phid[delivered])) < 1e-12
    counts = got_phi / 5e-4
    assert np.max(np.abs(counts - np.round(counts))) < 1e-6  # whole encoder counts
    # The monitor reports the work applied and, beside it, what the noisy sensors make of it.
    applied, measured = energy["energy"][-1], energy[topics.ENERGY_MEASURED][-1]
    assert applied > 0.5 and measured != applied and measured == pytest.approx(applied, rel=0.2)


def test_composed_swim_is_the_same_lockstep_in_one_process(tmp_path):
    import json

    from support.bags import ns, read_all

    domain = fresh_domain()
    bag = tmp_path / "bag"
    r = subprocess.run([sys.executable, "-m", "snake_energy.launch", "--no-plots",
                        "--composed", "--distance", "0.6", "--bag",
                        str(bag), "--json", "--domain-id", str(domain)], env=env_for(domain), capture_output=True,
                       text=True, timeout=180)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["composed"] and summary["reached"]
    recorded = read_all(bag)
    states = {ns(m): m for _, m in recorded[topics.JOINT_STATES]}
    # The controller takes each state in the process, and the topics still carry every period, as a
    # separate-process swim's bag does: every state and every command, the decimated streams on schedule
    # (a state resent while paused may be there twice, as there).
    last = max(states)
    every = lambda period_ns: list(range(0, last + 1, period_ns))  # noqa: E731
    assert sorted({ns(m) for _, m in recorded[topics.JOINT_STATES]}) == every(1_000_000)
    assert sorted({ns(m) for _, m in recorded[topics.JOINT_COMMAND]}) == every(1_000_000)
    clock = sorted({m.clock.sec * 10**9 + m.clock.nanosec for _, m in recorded[topics.CLOCK]})
    assert clock == every(10_000_000) + ([last] if last % 10_000_000 else [])  # and the stop's
    odom = sorted({ns(m) for _, m in recorded[topics.ODOM]})
    assert odom == every(20_000_000) + ([last] if last % 20_000_000 else [])
    model, ctrl = paper_case()
    duration = 2.0
    run = run_sampled(model, ctrl, initial_state(model, ctrl), 1e-3, duration, FixedStepIntegrator(model))
    steps = int(round(duration * 1e3))
    assert set(range(0, steps * 1_000_000 + 1, 1_000_000)) <= set(states)  # the recorder lost nothing
    got_phi = np.array([states[k * 1_000_000].position for k in range(steps + 1)])
    assert np.max(np.abs(got_phi - run.phi)) < 1e-9  # the same lockstep as separate processes and the engine
    analysis = summary["analysis"]
    for key in ("energy", "cot", "distance"):
        assert analysis[key] == pytest.approx(analysis[f"monitor_{key}"], rel=1e-9), key


def test_the_composed_process_can_record_in_process_too(tmp_path):
    import signal

    from support.bags import ns, read_all

    from snake_sim.bag.ros.recorder_node import DRAIN_LIMIT

    domain = fresh_domain()
    with nodes(domain, {"simulator": ["start_paused:=true"]}, distance=1000.0, composed=True,
               record_to=tmp_path / "bag") as (proc,):
        with listener(domain) as (node, ex):
            states: list = []
            node.create_subscription(JointState, topics.JOINT_STATES, states.append, DEEP)
            # The busy topics reach the recorder from the nodes in the process (topics.RECORDED_IN_PROCESS);
            # its subscription to /tf, which other nodes may publish too, is the sign that it is up.
            assert spin_until(ex, lambda: "recorder" in {i.node_name for i in node.get_subscriptions_info_by_topic(
                topics.TF)}, timeout=60)
            unpause(node, ex)
            assert spin_until(ex, lambda: len(states) > 2000, timeout=60)
        proc.send_signal(signal.SIGTERM)
        # The loop stops at the signal and the recorder drains what came: it never chases a simulator
        # that goes on stepping until the drain limit.
        _, err = proc.communicate(timeout=DRAIN_LIMIT / 2)
    assert proc.returncode == 0 and "recorder: wrote" in err, err
    stamps = sorted({ns(m) for _, m in read_all(tmp_path / "bag")[topics.JOINT_STATES]})
    assert stamps[0] == 0 and stamps == list(range(0, stamps[-1] + 1, 1_000_000)) and len(stamps) > 2000


def test_a_monitor_on_joint_states_alone_agrees_with_the_work_the_simulator_applied():
    """The hardware path (energy_source joint_states: eq. 22 from /joint_states and /joint_command) over
    the first gait cycle, against the engine's exact per-period work."""
    domain = fresh_domain()
    p_avg: list[float] = []
    sources: set[str] = set()

    def on_diagnostics(msg: DiagnosticArray) -> None:
        sources.update(kv.value for st in msg.status for kv in st.values if kv.key == "energy_source")

    with listener(domain) as (node, ex):
        node.create_subscription(Float64, topics.energy("p_avg"), lambda m: p_avg.append(m.data), DEEP)
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diagnostics, 100)
        with nodes(domain, {"simulator": ["start_paused:=true"], "controller": [],
                            "energy_monitor": ["energy_source:=joint_states"]}):
            # The monitor spinning before t = 0 (a burst of states before the first command is waited out
            # too, docs/ros.md, but the test need not depend on it alone).
            assert spin_until(ex, lambda: bool(sources), timeout=60)
            unpause(node, ex)
            assert spin_until(ex, lambda: bool(p_avg), timeout=120)
    assert sources == {"joint_states"}
    model, ctrl = paper_case()
    period = ctrl.gait.period
    run = run_sampled(model, ctrl, initial_state(model, ctrl), 1e-3, period + 0.01, FixedStepIntegrator(model))
    work = np.concatenate([[0.0], np.cumsum(run.work)])
    exact = float(np.interp(period, run.t, work)) / period
    assert p_avg[0] == pytest.approx(exact, rel=1e-4)


def test_lockstep_swim_matches_the_continuous_model():
    # Fidelity: a 4 m swim through the nodes; monitor's last-cycle P_avg and v_bar against the
    # continuous-time model over the same cycle.
    domain = fresh_domain()
    latest: dict[str, float] = {}
    with listener(domain) as (node, ex):
        for k in ("p_avg", "v_bar", "distance", "energy"):
            node.create_subscription(Float64, topics.energy(k), lambda m, k=k: latest.__setitem__(k, m.data), DEEP)
        with nodes(domain, {"simulator": ["start_paused:=true"], "controller": [], "energy_monitor": []}, distance=4.0):
            unpause(node, ex)
            ok = spin_until(ex, lambda: latest.get("distance", 0.0) >= 4.0, timeout=400)
            spin_until(ex, lambda: False, timeout=1.0)
    assert ok
    model, ctrl = paper_case()
    r = swim(model, ctrl, SwimOptions(rtol=1e-9, atol=1e-9, dense_output=True))
    T = ctrl.gait.period
    k = int(r.metrics.time_to_distance // T)
    e = lambda t: r.sol(t)[2 * N + 4]  # noqa: E731
    s = lambda t: r.sol(t)[2 * N + 5]  # noqa: E731
    p_ref = (e(k * T) - e((k - 1) * T)) / T
    v_ref = (s(k * T) - s((k - 1) * T)) / T
    assert latest["p_avg"] == pytest.approx(p_ref, rel=1e-3)
    assert latest["v_bar"] == pytest.approx(v_ref, rel=1e-3)
    assert latest["energy"] == pytest.approx(r.metrics.energy, rel=1e-3)


def test_bad_commands_are_rejected_and_the_simulation_continues():
    domain = fresh_domain()
    states, diags = [], []
    with listener(domain) as (node, ex):
        node.create_subscription(JointState, topics.JOINT_STATES, states.append, DEEP)
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags.append, 100)
        pub = node.create_publisher(JointState, topics.JOINT_COMMAND, DEEP)
        with nodes(domain, {"simulator": []}):
            assert spin_until(ex, lambda: bool(states) and pub.get_subscription_count() > 0, timeout=60)
            names = joint_names(N)

            def cmd(**kw):
                m = JointState(name=kw.get("name", names), position=kw.get("position", [0.0] * (N - 1)),
                               velocity=kw.get("velocity", [0.0] * (N - 1)), effort=kw.get("effort", [0.0] * (N - 1)))
                m.header.stamp = to_stamp(0)
                return m

            for bad in (cmd(effort=[0.0] * 3), cmd(name=[f"j{i}" for i in range(N - 1)]),
                        cmd(effort=[math.nan] + [0.0] * (N - 2)), cmd(position=[math.inf] * (N - 1))):
                pub.publish(bad)
            # Bytes that are no JointState at all: the simulator reads its commands' CDR itself.
            good = JointStateEncoder(names, N - 1, N - 1, N - 1).encode(0, *[[0.0] * (N - 1)] * 3)
            for garbage in (good[:-5], b"\x00\x01\x00\x00" + b"\xff" * 40, b"\x07" * 3):
                pub.publish(garbage)
            spin_until(ex, lambda: False, timeout=0.5)
            assert all(stamp_ns(s.header.stamp) == 0 for s in states)  # nothing advanced on bad input
            pub.publish(cmd())
            assert spin_until(ex, lambda: any(stamp_ns(s.header.stamp) == 1_000_000 for s in states), timeout=10)
            assert spin_until(ex, lambda: simulator_status(diags).get(
                "rejected_commands") == "7", timeout=5)


def test_invalid_parameters_are_refused_with_a_reason():
    domain = fresh_domain()
    for module, param, needle in (("snake_sim.ros.simulator_node", "simulator:control_period:=-0.001",
                                   "control_period"),
                                  ("snake_sim.ros.simulator_node", "preset:=nope", "unknown robot preset"),
                                  ("snake_control.ros.controller_node", "controller:omega:=-1.0", "omega must be > 0"),
                                  ("snake_control.ros.controller_node", "controller:gait:=crawl",
                                   "gait must be one of"),
                                  ("snake_sim.ros.simulator_node", "simulator:substeps:=1000000000",
                                   "substeps must be"),
                                  ("snake_sim.ros.simulator_node", "simulator:n:=2.5", "n"),
                                  ("snake_energy.ros.monitor_node", "energy_monitor:energy_source:=bogus",
                                   "energy_source must be one of"),
                                  ("snake_control.ros.controller_node", "controller:delta:=1e308", "delta must be")):
        r = subprocess.run([sys.executable, "-m", module, "--ros-args", "--params-file", str(PARAMS), "-p", param],
                           env=env_for(domain), capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, (param, r.stderr)
        assert needle in r.stderr and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_the_hil_rehearsal_repeats_from_its_seed_in_lockstep():
    import json

    from support.ros import ROOT

    def rehearse() -> dict:
        domain = fresh_domain()
        r = subprocess.run([sys.executable, "-m", "snake_energy.launch", "--params-file",
                            str(ROOT / "config" / "hil_rehearsal.yaml"), "--composed", "--distance", "0.5",
                            "--no-bag", "--json", "--domain-id", str(domain)],
                           env=env_for(domain), capture_output=True, text=True, timeout=180)
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout.strip().splitlines()[-1])

    first, second = rehearse(), rehearse()
    for key in ("energy", "energy_measured", "distance", "sim_time", "cot"):
        assert second[key] == pytest.approx(first[key], rel=1e-9, abs=1e-12), key
    assert first["energy_measured"] != first["energy"] and first["timing"]["states_lost"] is not None


def test_swim_runs_the_simulator_as_hardware_for_a_ros2_control_style_controller(tmp_path):
    """hardware_interface topic_based: swim starts no controller of its own, waits for one on the
    topic-based interface's topics (here the stand-in, in its own process, one command per state) and
    records its commands from the first."""
    import json

    import yaml
    from support.ros import ROOT

    from snake_sim.bag.reader import BagReader

    params = yaml.safe_load((ROOT / "config" / "swim.yaml").read_text())
    params["simulator"]["ros__parameters"]["hardware_interface"] = "topic_based"
    params_file = tmp_path / "topic_based.yaml"
    params_file.write_text(yaml.safe_dump(params))
    domain = fresh_domain()
    stand_in = subprocess.Popen([sys.executable, "-m", "snake_control.ros.topic_based_stand_in", "--rate", "0"],
                                env=env_for(domain), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        r = subprocess.run([sys.executable, "-m", "snake_energy.launch", "--params-file", str(params_file),
                            "--distance", "0.2", "--bag", str(tmp_path / "bag"), "--no-plots", "--json",
                            "--domain-id", str(domain), "--time-limit", "120"],
                           env=env_for(domain), capture_output=True, text=True, timeout=180)
    finally:
        stand_in.terminate()
        stand_in.wait(timeout=10)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["reached"] and summary["distance"] >= 0.2 and summary["energy"] > 0
    with BagReader(tmp_path / "bag") as bag:
        counts = {name: topic.message_count for name, topic in bag.topics.items()}
    # About one command per state from t = 0 (a state resent on a loaded machine gets one more, a
    # best-effort state the stand-in missed one fewer, as with the real plugin); no suite controller spoke.
    assert counts["/robot_joint_states"] > 100
    assert abs(counts["/robot_joint_commands"] - counts["/robot_joint_states"]) <= 5
    assert counts.get(topics.JOINT_COMMAND, 0) == 0
