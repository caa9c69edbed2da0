"""Real time at 1 kHz with the recorder on every topic, 20 s (loopback, a private domain): the bag loses
nothing, and the monitor's energy is the work the simulator applied, whatever the timing."""

import json
import subprocess
import sys

import numpy as np
import pytest
from support.bags import ns, read_all
from support.ros import env_for, fresh_domain

from snake_sim import topics

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def realtime_bag(tmp_path_factory):
    bag = tmp_path_factory.mktemp("realtime") / "bag"
    domain = fresh_domain()
    r = subprocess.run([sys.executable, "-m", "snake_energy.launch", "--no-plots",
                        "--mode", "realtime", "--duration", "20",
                        "--distance", "1000", "--bag", str(bag), "--json", "--domain-id", str(domain)],
                       env=env_for(domain), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return bag, json.loads(r.stdout.strip().splitlines()[-1]), read_all(bag)


def test_the_recorder_keeps_up_with_every_topic_at_1_khz_for_20_s(realtime_bag):
    _bag, summary, recorded = realtime_bag
    assert summary["mode"] == "realtime" and summary["sim_time"] >= 20.0
    for topic in (topics.JOINT_STATES, topics.JOINT_COMMAND):
        stamps = {ns(m) for _, m in recorded[topic]}
        expected = set(range(0, max(stamps) + 1, 1_000_000))
        if topic == topics.JOINT_COMMAND:  # a real-time controller may skip a state it was late for
            assert len(stamps) >= 0.999 * len(expected), topic
        else:
            assert stamps == expected, (topic, len(expected - stamps))  # every period, none lost
    # /clock is best effort (as every ROS simulator publishes it): on a loaded machine a few may be lost,
    # but it is every 10th period (clock_decimation) and never goes backwards.
    clock = [m.clock.sec * 1_000_000_000 + m.clock.nanosec for _, m in recorded[topics.CLOCK]]
    assert clock == sorted(clock) and all(c % 10_000_000 == 0 for c in clock)
    assert len(set(clock)) >= 0.98 * (max(clock) // 10_000_000 + 1)
    work = [ns(m) for _, m in recorded[topics.APPLIED_WORK]]
    assert work == sorted(work) and set(range(0, max(work) + 1, 20_000_000)) <= set(work)


def test_realtime_energy_is_the_work_the_simulator_applied(realtime_bag):
    _bag, summary, recorded = realtime_bag
    samples = [(ns(m) * 1e-9, m.position[0], m.velocity[0]) for _, m in recorded[topics.APPLIED_WORK]]
    t, work, _power = (np.array(v) for v in zip(*dict((s[0], s) for s in samples).values(), strict=True))
    period = 2 * np.pi / np.radians(70.0)
    cycles = int((t[-1] - t[0]) // period)
    assert cycles >= 3
    boundaries = t[0] + period * np.array([cycles - 1, cycles])
    e0, e1 = np.interp(boundaries, t, work)  # the simulator's own integral, read independently
    p_monitor = recorded[topics.energy("p_avg")][-1][1].data
    assert p_monitor == pytest.approx((e1 - e0) / period, rel=1e-3)
    # ...and that integral is the joint power the states show (eq. 22, trapezoid over 1 ms samples). The
    # states carry the torque just before each stamp, so the trapezoid misses half of each period's torque
    # jump; in real time a loaded machine delays commands and the jumps grow (1.2 % measured beside a busy
    # core), while a wrong integral is off by its whole size.
    states = recorded[topics.JOINT_STATES]
    ts = np.array([ns(m) * 1e-9 for _, m in states])
    power = np.array([float(np.dot(m.effort, m.velocity)) for _, m in states])
    inside = (ts >= boundaries[0]) & (ts <= boundaries[1])
    from_states = np.trapezoid(power[inside], ts[inside]) / period
    assert from_states == pytest.approx(p_monitor, rel=3e-2)
    assert summary["timing"]["physics_us_per_step"] > 0
