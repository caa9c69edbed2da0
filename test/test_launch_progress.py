"""What the launcher concludes from a swim's messages, ROS-free (the unit tier)."""

import math

from snake_energy.launch.progress import (
    MONITOR_CATCH_UP,
    RECORDED_BEFORE_START,
    Next,
    SwimProgress,
    format_summary,
    not_listening,
    timing,
    unmatched_by_simulator,
)
from snake_sim import topics


def monitor_reports(p: SwimProgress, caught_up_to: float) -> None:
    p.on_status(topics.MONITOR_STATUS, False, "ok", {topics.MONITOR_CAUGHT_UP: repr(caught_up_to)})


def test_a_distance_swim_ends_when_the_monitor_has_caught_up():
    p = SwimProgress(distance=1.0)
    p.on_odometry(0.48)
    p.on_energy("distance", 0.5, now=0.0)
    assert p.step(0.1) is Next.CONTINUE
    p.on_odometry(0.98)
    p.on_energy("distance", 1.0, now=1.0)
    assert p.step(1.0) is Next.CONTINUE and p.ended_at == 1.0  # the simulator stops itself: no pause
    p.on_energy("energy", 2.5, now=1.5)
    monitor_reports(p, 0.98)
    assert p.step(1.55) is Next.CONTINUE  # caught up, but its last figures may still be on the way
    assert p.step(1.7) is Next.DONE
    s = p.summary(wall=2.0)
    assert s["reached"] and s["energy"] == 2.5 and math.isnan(s["cot"])


def test_a_starved_monitor_is_waited_for_however_long_it_is_silent():
    """A niced monitor on a busy CPU may say nothing for seconds after the loop stops and still have a
    queue to work through: the end is its report of the loop's last stamp, not a quiet moment."""
    p = SwimProgress(distance=1.0)
    p.on_odometry(4.0)
    p.on_energy("distance", 1.0, now=0.0)
    p.step(0.0)
    monitor_reports(p, 3.5)
    assert all(p.step(t) is Next.CONTINUE for t in (1.0, 5.0, 20.0))
    monitor_reports(p, 4.0)
    assert p.step(20.2) is Next.DONE


def test_a_paused_loop_ends_only_after_the_simulator_answered_the_pause():
    p = SwimProgress(distance=4.0, duration=2.0)
    p.on_sim_time(2.0)
    p.on_odometry(2.0)
    assert p.step(0.0) is Next.PAUSE
    monitor_reports(p, 2.0)
    assert p.step(1.0) is Next.CONTINUE  # the loop may still be stepping: more odometry may come
    p.on_odometry(2.02)
    p.on_paused(1.1)
    assert p.step(1.3) is Next.CONTINUE  # the monitor has not reached the last stamp yet
    monitor_reports(p, 2.02)
    assert p.step(1.4) is Next.DONE


def test_a_lagging_monitor_gets_a_bounded_catch_up():
    p = SwimProgress(distance=1.0)
    p.on_odometry(1.0)
    p.on_energy("distance", 1.0, now=0.0)
    p.step(0.0)
    for k in range(1, 200):
        p.on_energy("energy", float(k), now=0.5 * k)
        if p.step(0.5 * k) is Next.DONE:
            break
    assert 0.5 * k >= MONITOR_CATCH_UP


def test_a_duration_and_a_path_end_with_a_pause_request():
    timed = SwimProgress(distance=4.0, duration=2.0)
    timed.on_sim_time(1.0)
    assert timed.step(0.0) is Next.CONTINUE
    timed.on_sim_time(2.0)
    assert timed.step(0.1) is Next.PAUSE and not timed.reached()
    path = SwimProgress(distance=4.0, follows_path=True)
    path.on_energy("distance", 9.0, now=0.0)
    assert path.step(0.0) is Next.CONTINUE  # on a path, distance does not end the swim
    path.on_guidance({"complete": "True", "waypoints_reached": "3", "cross_track_error": "0.01"}, 12.0)
    path.on_guidance({"complete": "False", "cross_track_error": "0.5"}, 12.5)  # the run-out: ignored
    assert path.step(0.1) is Next.PAUSE
    assert path.guidance["sim_time"] == "12.0" and path.guidance["cross_track_error"] == "0.01"


def test_errors_and_the_simulators_status_come_from_diagnostics():
    p = SwimProgress(distance=1.0)
    for _ in range(3):
        p.on_status(topics.SIMULATOR_STATUS, True, "stalled", {"steps": "1000", "physics_seconds": "0.05"})
    p.on_status("other", False, "fine", {"steps": "1"})
    assert p.errors == [f"{topics.SIMULATOR_STATUS}: stalled"]  # once, however often it is sent
    t = timing(p.simulator_status)
    assert t["physics_us_per_step"] == 50.0 and t["late_ticks"] is None


def test_release_waits_for_every_listener_and_every_match():
    subscribed: dict[str, set[str]] = {}
    missing = not_listening(lambda t: subscribed.get(t, set()), ["simulator", "controller"], recording=True,
                            energy_source="applied_work")
    assert f"controller {topics.JOINT_STATES}" in missing and f"recorder {topics.CLOCK}" in missing
    assert f"energy_monitor {topics.APPLIED_WORK}" in missing and not any("guidance" in m for m in missing)
    everyone = {"controller", "energy_monitor", "recorder"}
    assert not not_listening(lambda t: everyone, ["controller"], recording=True, energy_source="joint_states")
    # A composed process that records takes its nodes' busy topics from them: no subscription to wait for.
    but_handed = {t: {"energy_monitor"} if t in topics.RECORDED_IN_PROCESS else {"recorder", "energy_monitor"}
                  for t in RECORDED_BEFORE_START}
    assert not not_listening(lambda t: but_handed.get(t, set()), ["composed"], True, "applied_work")
    assert not_listening(lambda t: but_handed.get(t, set()), ["recorder", "composed"], True, "applied_work") == [
        f"recorder {t}" for t in RECORDED_BEFORE_START if t in topics.RECORDED_IN_PROCESS]
    assert set(RECORDED_BEFORE_START) - set(topics.RECORDED_IN_PROCESS) == {topics.GAINS}  # latched
    key = topics.subscribers_key
    assert unmatched_by_simulator({topics.ODOM: 2}, {key(topics.ODOM): "1"}) == [topics.ODOM]
    assert not unmatched_by_simulator({topics.ODOM: 2}, {key(topics.ODOM): "2"})
    assert unmatched_by_simulator({topics.ODOM: 0}, {}) == [topics.ODOM]  # no report yet: wait for one


def test_a_topic_based_swim_waits_for_a_controller_from_outside_and_records_its_commands():
    external = ("/robot_joint_commands", "/robot_joint_states")
    ours = ["simulator", "energy_monitor", "recorder"]
    subscribed = {t: {"energy_monitor", "recorder"} for t in (*RECORDED_BEFORE_START, *external)}
    subscribed[external[1]] = {"recorder", "_NODE_NAME_UNKNOWN_"}  # ours, and one discovery has not named yet
    missing = not_listening(lambda t: subscribed.get(t, set()), ours, True, "applied_work", external)
    assert missing == ["a controller on /robot_joint_states"]  # and the suite's controller is not awaited
    subscribed[external[1]].add("controller_manager")
    assert not not_listening(lambda t: subscribed.get(t, set()), ours, True, "applied_work", external)
    del subscribed[external[0]]  # the recorder must hear the first command too
    assert not_listening(lambda t: subscribed.get(t, set()), ours, True, "applied_work", external) == [
        f"recorder {external[0]}"]


def test_the_summary_says_what_was_reached():
    p = SwimProgress(distance=4.0)
    for name, value in {"distance": 4.0, "v_bar": 0.25, "p_avg": 0.5, "energy": 10.0, "cot": 0.04}.items():
        p.on_energy(name, value, now=0.0)
    p.on_sim_time(16.0)
    text = format_summary({**p.summary(wall=8.0), "mode": "lockstep"}, 4.0)
    assert text.startswith("swim: reached 4 m (three nodes, lockstep") and "real-time factor 2.00" in text


def test_the_swim_fails_when_its_summary_and_its_bag_disagree():
    from snake_energy.launch.cli import disagreements

    live = {"energy": 4.598, "cot": 0.02, "p_avg": float("nan"), "v_bar": 0.2, "distance": 2.0}
    assert disagreements(live, dict(live)) == ""
    assert disagreements(live, {**live, "energy": 5.471}) == "energy 4.598 against 5.471"
    assert disagreements(live, {"error": "not a bag"}) == ""  # reported as the analysis's failure


def test_a_short_swims_analysis_prints_after_its_json_round_trip():
    """A swim shorter than a gait cycle has no tracking error or P_avg: None after json_safe, never a crash."""
    from snake_energy.analysis.analyze import format_summary
    from snake_sim.cli.json_output import json_safe

    summary = json_safe({"cycles": 0, "gait_period": 5.14, "sim_time": 3.0, "first_stamp": None,
                         "v_bar": math.nan, "p_avg": math.nan, "energy": 1.8, "cot": 0.05, "distance": 0.56,
                         "monitor_v_bar": math.nan, "monitor_p_avg": math.nan, "monitor_energy": 1.8,
                         "monitor_cot": 0.05, "monitor_distance": 0.56, "tracking_rms_deg": math.nan,
                         "max_joint_angle_deg": 20.0, "links_cross_at": None})
    text = format_summary(summary)
    assert "tracking" not in text and "n/a" in text and "energy" in text


def test_the_nodes_inside_a_composed_process_are_the_swims_not_observers():
    """An observer (a node the swim did not start) is waited for before the release; the recorder inside a
    composed process that records is the swim's own, and waiting for it cost every main command 2 s."""
    from snake_energy.launch.progress import swim_node_names

    composed = swim_node_names(["composed"], recording=True)
    assert {"simulator", "controller", "energy_monitor", "recorder"} <= composed
    assert "recorder" not in swim_node_names(["composed"], recording=False)
    assert "rviz2" not in composed
