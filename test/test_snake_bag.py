"""Bags: a recorded swim read by rosbags and mcap_ros2, replay, SIGTERM / SIGKILL + recover, analysis, bad input."""

import json
import os
import shutil
import signal
import struct
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from std_msgs.msg import Float64
from support.bags import ns, read_all
from support.ros import env_for, fresh_domain, listener, spin_until

from snake_sim import topics
from snake_sim.bag import msgdefs

SWIM_DISTANCE = 1.5  # m: more than one gait cycle (5.1 s), so P_avg exists


@pytest.fixture(scope="module")
def swim_bag(tmp_path_factory):
    bag = tmp_path_factory.mktemp("bags") / "swim"
    domain = fresh_domain()
    r = subprocess.run([sys.executable, "-m", "snake_energy.launch", "--distance", str(SWIM_DISTANCE),
                        "--bag", str(bag), "--json", "--domain-id", str(domain)],
                       env=env_for(domain), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return bag, json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_recorded_swim_is_a_complete_rosbag2_bag(swim_bag):
    bag, summary = swim_bag
    assert summary["bag"] == str(bag) and summary["reached"]
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    for key in ("version", "storage_identifier", "duration", "starting_time", "message_count",
                "topics_with_message_count", "compression_format", "compression_mode", "relative_file_paths",
                "files", "custom_data", "ros_distro"):
        assert key in meta, key
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["relative_file_paths"] == ["swim_0.mcap"]
    for entry in meta["topics_with_message_count"]:
        t = entry["topic_metadata"]
        assert set(t) == {"name", "type", "serialization_format", "offered_qos_profiles", "type_description_hash"}
        assert t["type_description_hash"].startswith("RIHS01_") and t["serialization_format"] == "cdr"
        assert t["offered_qos_profiles"] and t["offered_qos_profiles"][0]["reliability"] in ("reliable", "best_effort")

    msgs = read_all(bag)  # rosbags, directory (strict CDR sizes)
    counts = {e["topic_metadata"]["name"]: e["message_count"] for e in meta["topics_with_message_count"]}
    assert {t: len(v) for t, v in msgs.items()} == {t: c for t, c in counts.items() if c}
    assert sum(counts.values()) == meta["message_count"]

    # Sequence check: every control period's state, command and every decimated odometry is there.
    states = sorted({ns(m) for _, m in msgs[topics.JOINT_STATES]})
    last = states[-1]
    assert states == list(range(0, last + 1, 1_000_000))
    commands = {ns(m) for _, m in msgs[topics.JOINT_COMMAND]}
    assert set(range(0, last, 1_000_000)) <= commands
    odom = {ns(m) for _, m in msgs[topics.ODOM]}
    assert set(range(0, last + 1, 20_000_000)) <= odom
    assert last * 1e-9 == pytest.approx(summary["sim_time"], abs=2e-3)

    from rosbags.highlevel import AnyReader  # the bare file opens too

    with AnyReader([bag / "swim_0.mcap"]) as reader:
        assert reader.message_count == meta["message_count"]
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with (bag / "swim_0.mcap").open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summ = reader.get_summary()
        assert header.profile == "ros2"
        for channel in summ.channels.values():
            assert channel.message_encoding == "cdr"
            assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
            assert yaml.safe_load(channel.metadata["offered_qos_profiles"])
        for schema in summ.schemas.values():
            assert schema.encoding == "ros2msg"
            assert schema.data.decode() == msgdefs.full_definition(schema.name)
        assert any(m.name == "rosbag2" for m in reader.iter_metadata())
        decoded = sum(1 for _ in reader.iter_decoded_messages())
    assert decoded == meta["message_count"]


def test_schemas_contain_every_dependent_type():
    text = msgdefs.full_definition("visualization_msgs/msg/MarkerArray")
    included = {line[5:] for line in text.splitlines() if line.startswith("MSG: ")}
    assert {"visualization_msgs/Marker", "std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Pose",
            "geometry_msgs/Point", "geometry_msgs/Quaternion", "std_msgs/ColorRGBA"} <= included
    sections = text.split("=" * 80 + "\n")
    assert sections[0] == msgdefs.interface_file("visualization_msgs/msg/MarkerArray", "msg").read_text() + "\n"
    for section in sections[1:]:  # each dependency's own dependencies are included as well
        name, body = section.split("\n", 1)
        deps = msgdefs.dependencies(body, name[5:].split("/")[0])
        assert deps <= included, name


@pytest.mark.slow
def test_analysis_matches_the_live_monitor(swim_bag, tmp_path):
    bag, summary = swim_bag
    r = subprocess.run([sys.executable, "-m", "snake_energy.analysis.analyze", str(bag), "--out", str(tmp_path),
                        "--csv",
                        "--json"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    for key in ("v_bar", "p_avg", "cot", "energy", "distance"):
        assert got[key] == pytest.approx(got[f"monitor_{key}"], rel=1e-9), key
    assert got["cot"] == pytest.approx(summary["cot"], rel=1e-9) and got["v_bar"] == pytest.approx(summary["v_bar"])
    assert got["links_cross_at"] is None and got["max_joint_angle_deg"] == pytest.approx(20.0, abs=1.0)
    for name in ("joint_angles.png", "path.png", "power_energy.png", "forward_velocity.png"):
        assert (tmp_path / name).stat().st_size > 10_000
    assert (tmp_path / "joint_states.csv").read_text().count("\n") > 1000


@pytest.mark.slow
def test_replay_into_a_fresh_monitor_reproduces_the_live_values(swim_bag):
    bag, _ = swim_bag
    live = {t.rsplit("/", 1)[1]: v[-1][1].data for t, v in read_all(bag).items()
            if t.startswith(topics.ENERGY_PREFIX + "/")}
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    domain = fresh_domain()
    latest: dict[str, float] = {}
    env = env_for(domain)
    custom = meta["custom_data"]
    monitor = subprocess.Popen([sys.executable, "-m", "snake_energy.ros.monitor_node", "--ros-args", "-p",
                                f"gait_period:={custom['gait_period']}", "-p", "use_sim_time:=true",
                                "-p", f"command_wait:={custom['command_wait']}",
                                "-p", f"energy_source:={custom['energy_source']}"],
                               env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    inputs = ([topics.APPLIED_WORK, topics.ODOM] if custom["energy_source"] == "applied_work"
              else [topics.JOINT_STATES, topics.JOINT_COMMAND, topics.ODOM])
    try:
        with listener(domain) as (node, ex):
            for k in ("p_avg", "cot", "energy"):
                node.create_subscription(Float64, topics.energy(k), lambda m, k=k: latest.__setitem__(k, m.data),
                                         100)
            player = subprocess.run([sys.executable, "-m", "snake_sim.bag.ros.player_node", str(bag), "--rate", "1",
                                     "--clock", "--topics", *inputs, "--wait-for-subscriber", *inputs],
                                    env=env, capture_output=True, text=True, timeout=300)
            assert player.returncode == 0, player.stderr.read()
            # The three come on separate topics: wait for all of them (the player has finished).
            spin_until(ex, lambda: all(latest.get(k) == live[k] for k in ("p_avg", "cot", "energy")), timeout=10)
    finally:
        monitor.send_signal(signal.SIGINT)
        monitor.wait(timeout=20)
    for key in ("p_avg", "cot", "energy"):
        assert latest[key] == pytest.approx(live[key], rel=1e-9, abs=0), key


def _start_recorder(bag, domain, *extra):
    return subprocess.Popen([sys.executable, "-m", "snake_sim.bag.ros.recorder_node", "-o", str(bag), "/counter",
                             *extra], env=env_for(domain), start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)


def _publish_counter(domain, recorder, count):
    with listener(domain) as (node, ex):
        pub = node.create_publisher(Float64, "/counter", 100)
        assert spin_until(ex, lambda: pub.get_subscription_count() > 0, timeout=60), "recorder did not subscribe"
        spin_until(ex, lambda: False, timeout=0.5)
        for i in range(count):
            pub.publish(Float64(data=float(i)))
            if i % 50 == 0:
                spin_until(ex, lambda: False, timeout=0.005)
        pub.wait_for_all_acked()
        spin_until(ex, lambda: False, timeout=1.0)


def _counter_values(bag):
    return [m.data for _, m in read_all(bag)["/counter"]]


@pytest.mark.slow
def test_sigterm_finishes_the_bag(tmp_path):
    domain = fresh_domain()
    bag = tmp_path / "term"
    recorder = _start_recorder(bag, domain)
    try:
        _publish_counter(domain, recorder, 2000)
    finally:
        recorder.send_signal(signal.SIGTERM)
        assert recorder.wait(timeout=30) == 0, recorder.stderr.read()
    assert _counter_values(bag) == [float(i) for i in range(2000)]  # nothing received is lost


@pytest.mark.slow
def test_sigkill_then_recover_keeps_all_but_the_last_chunk_and_the_custom_data(tmp_path):
    domain = fresh_domain()
    bag = tmp_path / "killed"
    chunk = 4096
    recorder = _start_recorder(bag, domain, "--chunk-size", str(chunk), "--custom-data", "gait_period=5.14",
                               "n=10")
    try:
        _publish_counter(domain, recorder, 3000)
    finally:
        os.killpg(recorder.pid, signal.SIGKILL)
        recorder.wait(timeout=30)
    assert not (bag / "metadata.yaml").exists()
    bad = subprocess.run([sys.executable, "-m", "snake_energy.analysis.analyze", str(bag)], capture_output=True,
                         text=True,
                         timeout=60)
    assert bad.returncode != 0 and "recover" in bad.stderr and "Traceback" not in bad.stderr
    r = subprocess.run([sys.executable, "-m", "snake_sim.bag.recover", str(bag)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    values = _counter_values(bag)
    per_chunk = chunk // (8 + 31 + 4)  # a Float64 record is at least this big: the most one chunk holds
    assert values == [float(i) for i in range(len(values))]  # a prefix, in order
    assert len(values) >= 3000 - per_chunk
    # the rosbag2 record written when the bag opened carried the custom data through the crash
    from snake_sim.bag.metadata import read_metadata

    assert read_metadata(bag).custom_data == {"gait_period": "5.14", "n": "10"}


def test_recover_rebuilds_a_truncated_file_without_ros(tmp_path):
    from rosbags.typesys import Stores, get_typestore

    from snake_sim.bag.recover import recover
    from snake_sim.bag.writer import BagWriter

    store = get_typestore(Stores.ROS2_JAZZY)
    F64 = store.types["std_msgs/msg/Float64"]
    bag = tmp_path / "cut"
    writer = BagWriter(bag, chunk_size=2048)
    writer.add_topic("/x", "std_msgs/msg/Float64", [])
    for i in range(2000):
        writer.write("/x", i * 1000, bytes(store.serialize_cdr(F64(data=float(i)), "std_msgs/msg/Float64")))
    writer.close()
    data = (bag / "cut_0.mcap").read_bytes()
    (bag / "cut_0.mcap").write_bytes(data[: len(data) * 2 // 3])  # a crash in the middle of the data
    (bag / "metadata.yaml").unlink()
    report = recover(bag)
    assert not report.complete and 1000 < report.messages < 2000
    assert _counter_values_topic(bag, "/x") == [float(i) for i in range(report.messages)]


def _counter_values_topic(bag, topic):
    return [m.data for _, m in read_all(bag)[topic]]


def _middle_of_a_chunk(path) -> int:
    """An offset inside the compressed data of the file's middle chunk (message indexes between chunks
    are not covered by a CRC, so a flipped byte there is no damage a reader can see)."""
    from mcap.reader import make_reader

    with path.open("rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    chunk = chunks[len(chunks) // 2]
    return chunk.chunk_start_offset + chunk.chunk_length // 2


@pytest.mark.slow
def test_bad_bags_give_clear_errors(tmp_path, swim_bag):
    bag, _ = swim_bag
    text = tmp_path / "notes.txt"
    text.write_text("not a bag")
    truncated = tmp_path / "truncated.mcap"
    data = (bag / "swim_0.mcap").read_bytes()
    truncated.write_bytes(data[: len(data) // 2])
    empty_dir = tmp_path / "empty"
    empty_dir.mkdir()
    damaged = tmp_path / "damaged"  # one flipped byte in the middle of the data
    shutil.copytree(bag, damaged, ignore=shutil.ignore_patterns("analysis"))
    (damaged / "swim_0.mcap").rename(damaged / "damaged_0.mcap")
    meta = (damaged / "metadata.yaml").read_text().replace("swim_0.mcap", "damaged_0.mcap")
    (damaged / "metadata.yaml").write_text(meta)
    raw = bytearray((damaged / "damaged_0.mcap").read_bytes())
    raw[_middle_of_a_chunk(damaged / "damaged_0.mcap")] ^= 0xFF
    (damaged / "damaged_0.mcap").write_bytes(bytes(raw))
    for tool, path in (("snake_energy.analysis.analyze", damaged), ("snake_sim.bag.ros.player_node", damaged)):
        r = subprocess.run([sys.executable, "-m", tool, str(path), *(["--rate", "100"] if "player" in tool else [])],
                           capture_output=True, text=True, timeout=120, env=env_for(fresh_domain()))
        assert r.returncode == 2 and "is damaged" in r.stderr and "Traceback" not in r.stderr, (tool, r.stderr)
    r = subprocess.run([sys.executable, "-m", "snake_sim.bag.ros.player_node", str(damaged), "--rate", "100",
                        "--skip-damaged"], capture_output=True, text=True, timeout=120, env=env_for(fresh_domain()))
    assert r.returncode == 0 and "player: skipped damaged_0.mcap: chunk at byte" in r.stderr, r.stderr
    assert "skipped 1 damaged chunk(s)" in r.stderr and "Traceback" not in r.stderr
    for tool, path in (("snake_energy.analysis.analyze", text), ("snake_energy.analysis.analyze", truncated),
                       ("snake_energy.analysis.analyze", empty_dir), ("snake_energy.analysis.analyze",
                                                                      tmp_path / "missing"),
                       ("snake_sim.bag.ros.player_node", text), ("snake_sim.bag.ros.player_node", truncated),
                       ("snake_sim.bag.recover", text), ("snake_sim.bag.recover", empty_dir)):
        r = subprocess.run([sys.executable, "-m", tool, str(path)], capture_output=True, text=True, timeout=60,
                           env=env_for(fresh_domain()))
        assert r.returncode != 0, (tool, path)
        assert "Traceback" not in r.stderr and r.stderr.strip(), (tool, path, r.stderr)


@pytest.mark.slow
def test_unknown_message_type_is_refused_by_the_player(tmp_path):
    from snake_sim.bag.writer import BagWriter

    bag = tmp_path / "alien"
    with BagWriter(bag) as writer:
        writer.add_topic("/alien", "alien_msgs/msg/Probe", [], type_hash="RIHS01_" + "0" * 64,
                         definition=b"float64 x\n")
        writer.write("/alien", 1, b"\x00\x01\x00\x00" + b"\x00" * 8)
    r = subprocess.run([sys.executable, "-m", "snake_sim.bag.ros.player_node", str(bag)], capture_output=True,
                       text=True,
                       timeout=60, env=env_for(fresh_domain()))
    assert r.returncode == 2 and "alien_msgs/msg/Probe" in r.stderr and "Traceback" not in r.stderr


def test_split_by_size_writes_several_complete_files(tmp_path):
    from rosbags.typesys import Stores, get_typestore

    from snake_sim.bag.writer import BagWriter

    store = get_typestore(Stores.ROS2_JAZZY)
    F64 = store.types["std_msgs/msg/Float64"]
    bag = tmp_path / "split"
    with BagWriter(bag, chunk_size=1024, max_file_size=20_000) as writer:
        writer.add_topic("/x", "std_msgs/msg/Float64", [])
        for i in range(3000):
            writer.write("/x", i * 1000, bytes(store.serialize_cdr(F64(data=float(i)), "std_msgs/msg/Float64")))
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert len(meta["relative_file_paths"]) > 2
    assert [f["path"] for f in meta["files"]] == meta["relative_file_paths"] == [f"split_{i}.mcap" for i in
                                                                                   range(len(meta["files"]))]
    assert sum(f["message_count"] for f in meta["files"]) == meta["message_count"] == 3000
    assert _counter_values_topic(bag, "/x") == [float(i) for i in range(3000)]


@pytest.mark.slow
def test_a_swim_joins_a_domain_where_a_recorder_already_runs(tmp_path):
    domain = fresh_domain()
    outside = subprocess.Popen([sys.executable, "-m", "snake_energy.analysis.bag_cli", "record", "-o",
                                str(tmp_path / "outside"),
                                "-a"], env=env_for(domain), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                               text=True, start_new_session=True)
    try:
        from snake_energy.launch.ros.domain import foreign_nodes

        assert spin_wait(lambda: "/recorder" in foreign_nodes(domain, listen=0.5), 60), "the recorder did not start"
        r = subprocess.run([sys.executable, "-m", "snake_energy.launch", "--distance", "0.3", "--no-bag", "--json",
                            "--domain-id", str(domain)], env=env_for(domain), capture_output=True, text=True,
                           timeout=300)
        assert r.returncode == 0, r.stderr[-3000:]
        assert f"ROS domain {domain}" in r.stderr
        summary = json.loads(r.stdout.strip().splitlines()[-1])
    finally:
        os.killpg(outside.pid, signal.SIGINT)
        outside.wait(timeout=60)
    recorded = read_all(tmp_path / "outside")
    states = sorted({ns(m) for _, m in recorded[topics.JOINT_STATES]})  # a quiet lockstep loop resends its state
    last = round(summary["sim_time"] * 1000)
    assert states[0] == 0 and states == list(range(0, states[-1] + 1, 1_000_000)) and len(states) >= last


def spin_wait(predicate, timeout: float) -> bool:
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
    return predicate()


@pytest.mark.slow
def test_play_counts_offsets_from_the_bags_start_remaps_and_publishes_one_clock(swim_bag):
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    from snake_sim.bag.reader import BagReader

    bag, _ = swim_bag
    with BagReader(bag) as reader:
        start = reader.start_time
        odom = [m.log_time for m in reader.messages(topics=[topics.ODOM])]
    offset = (odom[len(odom) // 2] - start) * 1e-9  # mid-swim, counted from the bag's first message
    lo, hi = start + round(offset * 1e9), start + round((offset + 0.5) * 1e9)
    expected = sum(lo <= t < hi for t in odom)
    assert 0 < expected < len(odom)
    domain = fresh_domain()
    got: list[int] = []
    clocks: list[int] = []
    with listener(domain) as (node, ex):
        node.create_subscription(Odometry, "/other/odom", lambda m: got.append(ns(m)), 1000)
        node.create_subscription(Clock, topics.CLOCK, lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec),
                                 QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT))
        player = subprocess.Popen([sys.executable, "-m", "snake_energy.analysis.bag_cli", "play", str(bag), "--clock",
                                   "--topics", topics.ODOM, topics.CLOCK, "--start-offset", repr(offset),
                                   "--playback-duration", "0.5", "--remap", f"{topics.ODOM}:=/other/odom",
                                   "--wait-for-subscriber", topics.ODOM],
                                  env=env_for(domain), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        spin_until(ex, lambda: player.poll() is not None, timeout=120)
        spin_until(ex, lambda: False, timeout=0.5)
    errors = player.stderr.read()
    assert player.returncode == 0, errors
    assert len(got) == expected and f"published {expected} messages" in errors
    # One clock, from the log times (wall time: about 1.8e18 ns), never the recorded sim time beside it.
    assert clocks and clocks == sorted(clocks) and min(clocks) >= lo


@pytest.mark.slow
def test_play_start_paused_answers_rosbag2s_control_services(tmp_path):
    from rosbag2_interfaces.srv import IsPaused, PlayNext, Resume, SetRate
    from std_msgs.msg import Float64

    from snake_sim.bag.qos import QosProfile
    from snake_sim.bag.writer import BagWriter

    bag = tmp_path / "ten"
    with BagWriter(bag) as writer:
        writer.add_topic("/counter", "std_msgs/msg/Float64", [QosProfile()])
        for k in range(10):  # one message every 0.2 s of bag time
            writer.write("/counter", 10**9 + k * 200_000_000, b"\x00\x01\x00\x00" + struct.pack("<d", k))
    domain = fresh_domain()
    got: list[float] = []
    with listener(domain) as (node, ex):
        node.create_subscription(Float64, "/counter", lambda m: got.append(m.data), 100)
        player = subprocess.Popen([sys.executable, "-m", "snake_energy.analysis.bag_cli", "play", str(bag),
                                   "--start-paused",
                                   "--wait-for-subscriber", "/counter"],
                                  env=env_for(domain), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)

        def call(srv_type, name, request):
            client = node.create_client(srv_type, f"/rosbag2_player/{name}")
            assert client.wait_for_service(timeout_sec=30)
            future = client.call_async(request)
            assert spin_until(ex, future.done, timeout=10)
            return future.result()

        try:
            assert call(IsPaused, "is_paused", IsPaused.Request()).paused
            spin_until(ex, lambda: False, timeout=1.0)
            assert got == []  # paused: nothing plays
            assert call(PlayNext, "play_next", PlayNext.Request()).success
            assert spin_until(ex, lambda: got == [0.0], timeout=10)
            assert call(SetRate, "set_rate", SetRate.Request(rate=4.0)).success
            assert not call(SetRate, "set_rate", SetRate.Request(rate=-1.0)).success
            call(Resume, "resume", Resume.Request())
            assert not call(PlayNext, "play_next", PlayNext.Request()).success  # only while paused
            assert spin_until(ex, lambda: player.poll() is not None, timeout=60)
            spin_until(ex, lambda: False, timeout=0.3)
        finally:
            if player.poll() is None:
                player.kill()
    assert player.returncode == 0 and got == [float(k) for k in range(10)], (got, player.stderr.read())


def test_the_bag_verbs_take_ros2_bags_flags():
    from snake_sim.bag.ros import player_node, recorder_node

    rec = recorder_node.parse_args(["-o", "b", "-s", "mcap", "--topics", "/a", "/b", "-b", "1000", "-d", "2",
                                    "--use-sim-time"])
    assert rec.topics == ["/a", "/b"] and rec.max_bag_size == 1000 and rec.max_bag_duration == 2.0 and rec.use_sim_time
    play = player_node.parse_args(["b", "-l", "--playback-duration", "3", "--remap", "/a:=/c", "-r", "2"])
    assert play.loop and play.playback_duration == 3.0 and play.remap == {"/a": "/c"} and play.rate == 2.0
    for bad in (["b", "-r", "1e-300"], ["b", "--start-offset", "nan"], ["b", "--remap", "a:=b"],
                ["b", "--playback-duration", "0"]):
        with pytest.raises(SystemExit):
            player_node.parse_args(bad)


def test_the_flags_docs_bags_md_lists_are_the_verbs_own():
    import contextlib
    import io
    import re
    from pathlib import Path

    from snake_energy.analysis import bag_cli

    text = Path(__file__).resolve().parent.parent.joinpath("docs", "bags.md").read_text()
    table = text.split("| `ros2 bag` (Jazzy) | `snake-bag` | notes |", 1)[1].split("\n\n", 1)[0]
    checked = 0
    for row in table.splitlines()[2:]:
        cells = row.split(" | ")
        ours = cells[1] if len(cells) > 2 else ""
        ours = cells[0].strip("| ") if ours == "same" else ours
        verb = re.match(r"`(\w+)", ours.strip())
        if verb is None:
            continue
        out = io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):
            bag_cli.main([verb.group(1), "--help"])
        for flag in re.findall(r"(?<![\w-])(--?[a-z][a-z-]*)", ours):
            assert re.search(rf"(?<![\w-]){re.escape(flag)}\b", out.getvalue()), (verb.group(1), flag)
            checked += 1
    assert checked >= 20  # the table was found and read


@pytest.mark.slow
def test_the_swim_publishes_tf_and_a_robot_description_that_match_its_links(swim_bag):
    import json as json_module
    import math

    import tf2_msgs
    from rosbags.typesys import Stores, get_typestore
    from urdf_parser_py.urdf import URDF

    from snake_sim.bag.reader import BagReader

    bag, _ = swim_bag
    with BagReader(bag) as reader:
        tf_topic = reader.topics[topics.TF]
    jazzy = get_typestore(Stores.ROS2_JAZZY).hash_rihs01("tf2_msgs/msg/TFMessage")
    generated = json_module.loads((Path(tf2_msgs.__file__).parents[3] / ".." / "share" / "tf2_msgs" / "msg"
                                   / "TFMessage.json").resolve().read_text())["type_hashes"][0]["hash_string"]
    assert tf_topic.type == "tf2_msgs/msg/TFMessage" and tf_topic.type_description_hash == jazzy == generated
    recorded = read_all(bag)
    (_, description), = recorded[topics.ROBOT_DESCRIPTION]
    robot = URDF.from_xml_string(description.data)
    assert len(robot.links) == 10 and [j.name for j in robot.joints] == [f"joint_{i}" for i in range(1, 10)]
    links = {ns(m): m.poses for _, m in recorded[topics.LINKS]}
    compared = 0
    for _, msg in recorded[topics.TF]:
        stamps = {ns(t) for t in msg.transforms}
        assert len(stamps) == 1 and [t.header.frame_id for t in msg.transforms][:2] == ["odom", "base_link"]
        stamp = stamps.pop()
        if stamp not in links:
            continue
        x = y = yaw = 0.0
        for k, t in enumerate(msg.transforms):
            tr, q = t.transform.translation, t.transform.rotation
            c, s = math.cos(yaw), math.sin(yaw)
            x, y, yaw = x + c * tr.x - s * tr.y, y + s * tr.x + c * tr.y, yaw + 2 * math.atan2(q.z, q.w)
            if k >= 1:  # link_k's frame sits at its tail end; its CM, l = 0.07 m along its x
                pose = links[stamp][k - 1]
                assert t.child_frame_id == f"link_{k}"
                assert (x + 0.07 * math.cos(yaw), y + 0.07 * math.sin(yaw)) == pytest.approx(
                    (pose.position.x, pose.position.y), abs=1e-12)
        compared += 1
    assert compared >= 10
