"""Fault injection on live nodes (loopback, private domains, bounded in count and time): what a hostile
or unlucky user can do must end in a logged rejection or a clean stop with an ERROR diagnostic,
never a dead, hung or orphaned process."""

import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray
from support.ros import DEEP, PARAMS, env_for, fresh_domain, listener, nodes, simulator_status, spin_until

from snake_sim import topics
from snake_sim.bag.ros.recorder_node import DRAIN_LIMIT
from snake_sim.ros.interface import QOS_LATCHED, joint_names, to_stamp

pytestmark = pytest.mark.slow  # every test here starts processes

N = 10


def simulator_level(diags) -> int | None:
    for m in reversed(diags):
        for st in m.status:
            if st.name == topics.SIMULATOR_STATUS:
                return st.level
    return None


def test_a_dead_controller_turns_lockstep_diagnostics_to_warn_then_error_and_a_new_one_clears_them():
    domain = fresh_domain()
    diags = []
    with listener(domain) as (node, ex):
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags.append, 100)
        with nodes(domain, {"simulator": ["command_timeout:=0.5", "stall_error_after:=2.5"]}):
            with nodes(domain, {"controller": []}) as (controller,):
                assert spin_until(ex, lambda: int(simulator_status(diags).get("steps", 0)) > 200, timeout=60)
                os.killpg(controller.pid, signal.SIGKILL)
                controller.wait(timeout=10)
            assert spin_until(ex, lambda: simulator_level(diags) == DiagnosticStatus.WARN, timeout=10)
            assert spin_until(ex, lambda: simulator_level(diags) == DiagnosticStatus.ERROR, timeout=10)
            message = next(st.message for st in diags[-1].status if st.name == topics.SIMULATOR_STATUS)
            assert message.startswith("stalled: no joint command")
            with nodes(domain, {"controller": []}):
                steps = int(simulator_status(diags)["steps"])
                assert spin_until(ex, lambda: int(simulator_status(diags).get("steps", 0)) > steps + 100
                                  and simulator_level(diags) == DiagnosticStatus.OK, timeout=30)


def test_an_extreme_command_and_impossible_gains_under_rk4_do_not_kill_or_hang_the_simulator():
    domain = fresh_domain()
    diags, states = [], []
    with listener(domain) as (node, ex):
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags.append, 100)
        node.create_subscription(JointState, topics.JOINT_STATES, states.append, DEEP)
        gains = node.create_publisher(Float64MultiArray, topics.GAINS, QOS_LATCHED)
        commands = node.create_publisher(JointState, topics.JOINT_COMMAND, DEEP)
        with nodes(domain, {"simulator": ["integrator:=rk4"]}) as (sim,):
            assert spin_until(ex, lambda: bool(states) and commands.get_subscription_count() > 0
                              and gains.get_subscription_count() > 0, timeout=60)
            spin_until(ex, lambda: False, timeout=0.5)
            gains.publish(Float64MultiArray(data=[200.0] * (N - 1) + [1e9] * (N - 1)))  # 2.5e9 RK4 substeps
            assert spin_until(ex, lambda: simulator_status(diags).get("rejected_commands") == "1", timeout=10)
            big = JointState(name=joint_names(N), effort=[1e6] * (N - 1), position=[0.0] * (N - 1),
                             velocity=[0.0] * (N - 1))
            big.header.stamp = to_stamp(0)
            commands.publish(big)
            assert spin_until(ex, lambda: simulator_level(diags) == DiagnosticStatus.ERROR, timeout=20)
            assert sim.poll() is None  # alive, stopped, still answering
            status = simulator_status(diags)
            assert status["numerical_health"] == "diverged"
            t0 = time.monotonic()
            os.killpg(sim.pid, signal.SIGINT)
            sim.wait(timeout=10)
            assert time.monotonic() - t0 < 5.0  # honours the signal
    assert all(np.all(np.isfinite(m.position)) for m in states)


def _children_of(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(entry.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie has exited; only its parent (now init) has not reaped it yet


def test_killing_the_launcher_takes_its_nodes_with_it_and_leaves_a_finished_bag(tmp_path):
    domain = fresh_domain()
    bag = tmp_path / "killed"
    launcher = subprocess.Popen([sys.executable, "-m", "snake_energy.launch", "--distance", "50", "--bag", str(bag),
                                 "--domain-id", str(domain), "--json"], env=env_for(domain),
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and sum((f.stat().st_size for f in bag.glob("*.mcap")), 0) < 200_000:
            time.sleep(0.2)  # swimming and recording
        children = _children_of(launcher.pid)
        assert len(children) == 4, children  # recorder, simulator, controller, energy monitor
        launcher.send_signal(signal.SIGKILL)
        launcher.wait(timeout=10)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and any(_alive(p) for p in children):
            time.sleep(0.2)
        left = {p: Path(f"/proc/{p}/cmdline").read_bytes().replace(b"\0", b" ")[:90] for p in children if _alive(p)}
        assert not left, f"orphans left running: {left}"
    finally:
        for p in _children_of(launcher.pid) + ([] if launcher.poll() is not None else [launcher.pid]):
            os.kill(p, signal.SIGKILL)
    assert (bag / "metadata.yaml").is_file()  # the recorder finished the bag on its SIGTERM


def test_a_second_ctrl_c_while_the_swim_stops_says_so_and_the_bag_is_finished(tmp_path):
    domain = fresh_domain()
    bag = tmp_path / "twice"
    launcher = subprocess.Popen([sys.executable, "-m", "snake_energy.launch", "--distance", "50", "--bag", str(bag),
                                 "--domain-id", str(domain)], env=env_for(domain), stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and sum((f.stat().st_size for f in bag.glob("*.mcap")), 0) < 200_000:
            time.sleep(0.2)  # swimming and recording
        launcher.send_signal(signal.SIGINT)
        time.sleep(0.3)  # the recorder takes longer than this to finish
        launcher.send_signal(signal.SIGINT)
        # The loop stops first: the recorder does not chase a simulator that goes on until its drain limit.
        _, err = launcher.communicate(timeout=DRAIN_LIMIT / 2)
    finally:
        if launcher.poll() is None:
            os.killpg(launcher.pid, signal.SIGKILL)
    assert launcher.returncode == 130 and "Traceback" not in err, err
    assert "swim: already stopping the nodes" in err
    assert (bag / "metadata.yaml").is_file()


@pytest.mark.parametrize("domain_id", ["-5", "300"])
def test_a_domain_id_out_of_range_is_refused_in_one_line(domain_id):
    r = subprocess.run([sys.executable, "-m", "snake_energy.launch", "--no-bag", "--domain-id", domain_id,
                        "--params-file", str(PARAMS)], env=env_for(fresh_domain()), capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and "--domain-id" in r.stderr and "Traceback" not in r.stderr


def test_a_bag_path_under_a_file_is_refused_in_one_line(tmp_path):
    (tmp_path / "X").write_text("a file")
    r = subprocess.run([sys.executable, "-m", "snake_energy.launch", "--bag", str(tmp_path / "X" / "bag")],
                       env=env_for(fresh_domain()), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "is a file, not a directory" in r.stderr and "Traceback" not in r.stderr


def test_a_second_swim_on_a_busy_domain_is_refused_and_the_first_is_undisturbed(tmp_path):
    domain = fresh_domain()
    # Far enough to be still swimming through the second swim's start and domain check however fast the
    # machine runs (a 4 m swim ended during it once); stopped with Ctrl-C after.
    first = subprocess.Popen([sys.executable, "-m", "snake_energy.launch", "--distance", "50", "--no-bag",
                              "--domain-id", str(domain)], env=env_for(domain), stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        from snake_energy.launch.ros.domain import foreign_nodes

        time.sleep(4.0)  # past the first swim's own domain check
        deadline = time.monotonic() + 60
        while "/simulator" not in foreign_nodes(domain, listen=0.5) and time.monotonic() < deadline:
            pass  # its nodes are starting (slowly on a loaded machine)
        second = subprocess.run([sys.executable, "-m", "snake_energy.launch", "--distance", "0.3", "--no-bag",
                                 "--domain-id", str(domain)], env=env_for(domain), capture_output=True, text=True,
                                timeout=60)
        assert second.returncode == 2 and f"ROS domain {domain} already has a loop" in second.stderr
        assert "Traceback" not in second.stderr
        assert first.poll() is None  # still swimming
        first.send_signal(signal.SIGINT)
        _, err = first.communicate(timeout=60)
    finally:
        if first.poll() is None:
            os.killpg(first.pid, signal.SIGKILL)
    # Undisturbed: it never saw the second swim's nodes (no ERROR), and stopped cleanly when told.
    assert first.returncode == 130 and "[ERROR]" not in err and "two swims" not in err, err


def test_two_simulators_on_one_domain_both_report_an_error():
    domain = fresh_domain()
    diags = []
    with listener(domain) as (node, ex):
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags.append, 100)
        with nodes(domain, {"simulator": ["start_paused:=true"]}), nodes(domain, {"simulator": ["start_paused:=true"]}):
            def errors():
                return [st.message for m in diags for st in m.status
                        if st.name == topics.SIMULATOR_STATUS and st.level == DiagnosticStatus.ERROR]

            assert spin_until(ex, lambda: len(errors()) >= 2, timeout=60)
    assert f"several nodes publish {topics.JOINT_STATES} (simulator, simulator)" in errors()[0]


def test_a_stray_publisher_of_applied_work_is_refused_and_reported_by_the_monitor_and_the_simulator():
    """The issue's case: one /snake/applied_work from another node, stamped t = 1e5 s, mid-swim."""
    domain = fresh_domain()
    diags: list = []
    energies: list[float] = []
    with listener(domain) as (node, ex):
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags.append, 100)
        node.create_subscription(Float64, topics.energy("energy"), lambda m: energies.append(m.data), DEEP)
        with nodes(domain, {"simulator": [], "controller": [], "energy_monitor": []}):
            assert spin_until(ex, lambda: len(energies) > 20, timeout=60)
            stray = node.create_publisher(JointState, topics.APPLIED_WORK, DEEP)
            assert spin_until(ex, lambda: stray.get_subscription_count() > 0, timeout=30)
            msg = JointState(name=[topics.APPLIED_WORK_NAME], position=[-1000.0], velocity=[0.0])
            msg.header.stamp = to_stamp(100_000 * 10**9)
            stray.publish(msg)

            def errors(name: str) -> list[str]:
                return [st.message for m in diags for st in m.status
                        if st.name == name and st.level == DiagnosticStatus.ERROR]

            assert spin_until(ex, lambda: errors(topics.MONITOR_STATUS) and errors(topics.SIMULATOR_STATUS), 30)
            spin_until(ex, lambda: False, timeout=0.5)
    intruder = f"a second publisher of {topics.APPLIED_WORK} (node 'test_listener', besides 'simulator')"
    assert intruder in errors(topics.MONITOR_STATUS)[0]
    assert f"several nodes publish {topics.APPLIED_WORK}" in errors(topics.SIMULATOR_STATUS)[0]
    assert min(energies) >= 0.0 and energies == sorted(energies)  # the stray work never reached the sums


def test_a_monitor_that_joins_a_running_swim_says_so():
    domain = fresh_domain()
    diags = []
    with listener(domain) as (node, ex):
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags.append, 100)
        with nodes(domain, {"simulator": [], "controller": []}):
            assert spin_until(ex, lambda: float(simulator_status(diags).get("sim_time", 0)) > 0.5, timeout=60)
            with nodes(domain, {"energy_monitor": []}):
                def late():  # monitor statuses once it has counted a joint state
                    return [st for m in diags for st in m.status if st.name == topics.MONITOR_STATUS
                            and any(kv.key == "first_stamp_s" and kv.value != "nan" for kv in st.values)]

                assert spin_until(ex, lambda: bool(late()), timeout=30)
    status = late()[-1]
    assert status.level == DiagnosticStatus.WARN and status.message.startswith("joined late: energy")
    first = float(next(kv.value for kv in status.values if kv.key == "first_stamp_s"))
    assert first > 0.5


@pytest.mark.parametrize("processes", [[], ["--composed"]], ids=["recorder", "composed_records"])
def test_a_full_disk_stops_the_swim_with_one_line_and_recover_refuses_cleanly(tiny_disk, processes):
    domain = fresh_domain()
    bag = tiny_disk / "bag"
    r = subprocess.run([sys.executable, "-m", "snake_energy.launch", "--distance", "3", "--bag", str(bag),
                        "--domain-id", str(domain), *processes], env=env_for(domain), capture_output=True, text=True,
                       timeout=180)
    assert r.returncode == 1, r.stderr
    line = next(line for line in r.stderr.splitlines() if line.startswith("swim: recorder: "))
    assert "cannot write" in line and "No space left on device" in line and "bytes free" in line
    assert "Traceback" not in r.stderr
    fixed = subprocess.run([sys.executable, "-m", "snake_sim.bag.recover", str(bag)], capture_output=True, text=True,
                           timeout=60)
    assert fixed.returncode == 2 and "cannot write the recovered bag" in fixed.stderr
    assert "Traceback" not in fixed.stderr and not (tiny_disk / "bag.recovering").exists()
    assert list(bag.glob("*.mcap")) and not list(bag.glob("*.unfinished*"))  # the original, untouched


def test_a_recorder_that_cannot_start_stops_the_swim_in_one_line_without_tracebacks(tiny_disk):
    """The nodes are still importing when the recorder fails at once: stopping them must not print a
    KeyboardInterrupt traceback (it did, with SIGINT), and nothing may be left that blocks a retry."""
    (tiny_disk / "fill").write_bytes(b"\0" * (512 * 1024 - 4096))
    with open(tiny_disk / "fill", "ab") as f:  # the last pages, whatever tmpfs keeps for itself
        with contextlib.suppress(OSError):
            f.write(b"\0" * 65536)
    domain = fresh_domain()
    r = subprocess.run([sys.executable, "-m", "snake_energy.launch", "--no-plots", "--distance", "1", "--bag",
                        str(tiny_disk / "bag"), "--domain-id", str(domain)], env=env_for(domain),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "swim: recorder: cannot write" in r.stderr and "0 bytes free" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and "KeyboardInterrupt" not in r.stderr, r.stderr
    assert not (tiny_disk / "bag").exists()


def test_swim_runs_realtime_for_a_duration_and_reports_its_timing():
    domain = fresh_domain()
    r = subprocess.run([sys.executable, "-m", "snake_energy.launch", "--no-plots",
                        "--mode", "realtime", "--duration", "2",
                        "--no-bag", "--json", "--domain-id", str(domain)], env=env_for(domain), capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["mode"] == "realtime" and summary["sim_time"] >= 2.0 and not summary["reached"]
    timing = summary["timing"]
    assert set(timing) == {"late_ticks", "dropped_periods", "lateness_p50_s", "lateness_p99_s", "max_lateness_s",
                           "physics_us_per_step"}
    assert timing["physics_us_per_step"] > 0 and timing["lateness_p50_s"] <= timing["lateness_p99_s"]


@pytest.mark.parametrize(("option", "message"), [(["--realtime-priority", "200"], "--realtime-priority must be 1-98"),
                                                 (["--cpus", "99"], "may use CPUs"),
                                                 (["--cpus", "a,b"], "is not a CPU list"),
                                                 (["--simulator-cpus", "99"], "may use CPUs"),
                                                 (["--simulator-cpus", "0-511"], "may use CPUs"),
                                                 (["--simulator-cpus", "x"], "is not a CPU list"),
                                                 (["--simulator-cpus", "0", "--cpus", "0"], "give one"),
                                                 (["--background-nice", "20"], "must be 0-19"),
                                                 (["--background-nice", "-5"], "must be 0-19")])
def test_impossible_scheduling_options_are_refused_in_one_line(option, message):
    r = subprocess.run([sys.executable, "-m", "snake_energy.launch", "--no-bag", *option], capture_output=True,
                       text=True, timeout=60, env=env_for(fresh_domain()))
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr, r.stderr


def probe_children(swim: subprocess.Popen, names: tuple[str, ...], probe) -> dict:
    """``probe(pid)`` of each named child process of a running swim (module name in its command line), read
    while the swim runs; waits for the swim to end cleanly."""
    found: dict = {}
    try:
        deadline = time.monotonic() + 60
        while len(found) < len(names) and time.monotonic() < deadline and swim.poll() is None:
            for entry in Path("/proc").iterdir():
                try:
                    parent = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
                    if parent != swim.pid:
                        continue
                    cmdline = (entry / "cmdline").read_bytes().decode()
                    name = next(n for n in names if n in cmdline)
                    found[name] = probe(int(entry.name))
                except (OSError, ValueError, IndexError, StopIteration):
                    continue
            time.sleep(0.2)
        _, err = swim.communicate(timeout=120)  # a swim's stderr is a few progress lines
        assert swim.returncode == 0, err
    finally:
        if swim.poll() is None:
            swim.kill()
    return found


def test_realtime_priority_and_cpus_apply_to_the_loop_nodes_only():
    from snake_energy.launch.plan import LaunchError
    from snake_energy.launch.processes import check_scheduling

    try:
        check_scheduling(10, {0})
    except LaunchError as exc:
        pytest.skip(str(exc))
    domain = fresh_domain()
    swim = subprocess.Popen([sys.executable, "-m", "snake_energy.launch", "--no-plots",
                             "--mode", "realtime", "--duration", "4",
                             "--no-bag", "--realtime-priority", "10", "--cpus", "0", "--domain-id", str(domain)],
                            env=env_for(domain), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    policies = probe_children(swim, ("simulator_node", "controller_node", "monitor_node"),
                              lambda pid: (os.sched_getscheduler(pid), os.sched_getaffinity(pid)))
    assert policies["simulator_node"] == (os.SCHED_FIFO, {0}) and policies["controller_node"] == (os.SCHED_FIFO, {0})
    assert policies["monitor_node"][0] == os.SCHED_OTHER


def test_simulator_cpus_put_the_simulator_alone_and_everything_else_on_the_rest():
    allowed = os.sched_getaffinity(0)
    if len(allowed) < 2:
        pytest.skip("needs two CPUs")
    mine = max(allowed)
    r = subprocess.run([sys.executable, "-m", "snake_energy.launch", "--no-bag", "--simulator-cpus",
                        ",".join(str(c) for c in sorted(allowed))], capture_output=True, text=True, timeout=60,
                       env=env_for(fresh_domain()))
    assert r.returncode == 2 and "leaves no CPU for the other nodes" in r.stderr, r.stderr
    domain = fresh_domain()
    bag = Path(tempfile.mkdtemp()) / "bag"
    swim = subprocess.Popen([sys.executable, "-m", "snake_energy.launch", "--no-plots",
                             "--mode", "realtime", "--duration", "4",
                             "--bag", str(bag), "--simulator-cpus", str(mine), "--domain-id", str(domain)],
                            env=env_for(domain), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    found = probe_children(swim, ("simulator_node", "controller_node", "monitor_node", "recorder_node"),
                           os.sched_getaffinity)
    rest = allowed - {mine}
    assert found["simulator_node"] == {mine}
    assert all(found[n] == rest for n in ("controller_node", "monitor_node", "recorder_node")), found


def autogroup_nice(pid: int) -> int | None:
    try:
        return int(Path(f"/proc/{pid}/autogroup").read_text().split()[-1])
    except (OSError, ValueError, IndexError):
        return None


def test_the_recorder_and_the_monitor_yield_to_the_loop_and_background_nice_0_leaves_them(tmp_path):
    # With autogroups each node in its own session competes as one group, whatever its threads' nice
    # value says: the group's nice must rise too (docs/ros.md).
    names = ("simulator_node", "controller_node", "monitor_node", "recorder_node")
    base = os.getpriority(os.PRIO_PROCESS, 0)

    def probe(pid: int) -> tuple[int, int | None]:
        return os.getpriority(os.PRIO_PROCESS, pid), autogroup_nice(pid)

    grouped = autogroup_nice(os.getpid()) is not None
    from snake_energy.launch.plan import BACKGROUND_NICE

    for option, raised in (([], BACKGROUND_NICE), (["--background-nice", "0"], 0)):
        domain = fresh_domain()
        swim = subprocess.Popen([sys.executable, "-m", "snake_energy.launch", "--no-plots",
                                 "--mode", "realtime", "--duration",
                                 "3", "--bag", str(tmp_path / f"bag{raised}"), "--domain-id", str(domain), *option],
                                env=env_for(domain), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        found = probe_children(swim, names, probe)
        expected = min(19, base + raised)
        for name in ("monitor_node", "recorder_node"):
            assert found[name][0] == expected, (option, found)
            if grouped:
                assert found[name][1] == (expected if raised else 0), (option, found)
        for name in ("simulator_node", "controller_node"):
            assert found[name][0] == base, (option, found)
            if grouped:
                assert found[name][1] == 0, (option, found)


def test_a_paused_simulator_reports_which_subscriptions_it_has_matched():
    # What the launcher waits for before the release: a subscriber this process sees is not yet one the
    # simulator will send t = 0 to (a monitor that missed it counted its energy from the second pose).
    from snake_energy.launch.progress import unmatched_by_simulator

    domain = fresh_domain()
    diags = []
    with listener(domain) as (node, ex):
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags.append, 100)
        with nodes(domain, {"simulator": ["start_paused:=true"]}):
            assert spin_until(ex, lambda: simulator_status(diags).get("subscribers /snake/applied_work") == "0", 60)
            node.create_subscription(JointState, topics.APPLIED_WORK, lambda m: None, DEEP)
            assert spin_until(ex, lambda: simulator_status(diags).get("subscribers /snake/applied_work") == "1", 30)
            assert not unmatched_by_simulator({topics.APPLIED_WORK: 1, topics.JOINT_STATES: 0}, simulator_status(diags))
    assert unmatched_by_simulator({topics.APPLIED_WORK: 2}, simulator_status(diags)) == [topics.APPLIED_WORK]
    assert unmatched_by_simulator({topics.ODOM: 0}, {}) == [topics.ODOM]  # no report yet: wait for one
    assert unmatched_by_simulator({topics.ODOM: 1}, {"subscribers /snake/odom": "?"}) == [topics.ODOM]
