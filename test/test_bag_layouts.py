"""Every `snake-bag` verb on the bag layouts real rosbag2 (Jazzy and older) writes, made here with the
mcap library directly (not the project's writer): split files, no metadata.yaml, an old metadata
version, a topic whose type is not installed, a service-event topic, an empty type hash, a schema
rosbag2 could not find (encoding ``unknown``), files without chunk CRCs or compression."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.writer import CompressionType, Writer
from rosbags.typesys import Stores, get_typestore

from snake_sim import topics
from snake_sim.bag import msgdefs
from snake_sim.bag.metadata import read_metadata
from snake_sim.bag.reader import BagReader

STORE = get_typestore(Stores.ROS2_JAZZY)
JOINT_STATE = "sensor_msgs/msg/JointState"
QOS_V9 = ("- history: keep_last\n  depth: 10\n  reliability: reliable\n  durability: volatile\n"
          "  deadline:\n    sec: 0\n    nsec: 0\n  lifespan:\n    sec: 0\n    nsec: 0\n  liveliness: automatic\n"
          "  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n  avoid_ros_namespace_conventions: false\n")
QOS_V8 = ("- history: 1\n  depth: 10\n  reliability: 1\n  durability: 2\n  deadline:\n    sec: 0\n    nsec: 0\n"
          "  lifespan:\n    sec: 0\n    nsec: 0\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 0\n"
          "    nsec: 0\n  avoid_ros_namespace_conventions: false\n")
GAIT_PERIOD = 0.05
STATES = 400  # 0.4 s at 1 ms: 8 gait cycles of the toy gait below
N = 5


def joint_state(k: int, effort: bool = True):
    t = k * 1e-3
    phase = 2 * np.pi * t / GAIT_PERIOD + np.arange(N - 1)
    header = STORE.types["std_msgs/msg/Header"](
        stamp=STORE.types["builtin_interfaces/msg/Time"](sec=0, nanosec=k * 1_000_000), frame_id="")
    return STORE.types[JOINT_STATE](
        header=header, name=[f"joint_{j + 1}" for j in range(N - 1)], position=0.2 * np.sin(phase),
        velocity=0.2 * 2 * np.pi / GAIT_PERIOD * np.cos(phase),
        effort=np.cos(phase) if effort else np.zeros(0))


def cdr(msg, type_name: str) -> bytes:
    return bytes(STORE.serialize_cdr(msg, type_name))


class Rosbag2Like:
    """Writes MCAP files the way rosbag2's storage plugin does by default (no chunk CRCs, no
    compression, one schema per type, channel metadata offered_qos_profiles + topic_type_hash)."""

    def __init__(self, path: Path, qos: str = QOS_V9, custom_data: dict | None = None, record: bool = True) -> None:
        self.path = path
        self.stream = path.open("wb")
        self.writer = Writer(self.stream, chunk_size=4096, compression=CompressionType.NONE, enable_crcs=False)
        self.writer.start(profile="ros2", library="rosbag2 test double")
        self.custom_data, self.record = custom_data, record
        self.bag_information()  # rosbag2 >= Jazzy writes it when the file opens and again at close
        self.schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.qos = qos
        self.count: dict[str, int] = {}
        self.times: list[int] = []

    def topic(self, name: str, type_name: str, definition: str | None = None, encoding: str = "ros2msg",
              type_hash: str | None = None) -> None:
        if type_name not in self.schemas:
            text = msgdefs.full_definition(type_name) if definition is None else definition
            self.schemas[type_name] = self.writer.register_schema(type_name, encoding, text.encode())
        if type_hash is None:
            type_hash = msgdefs.type_hash(type_name)
        self.channels[name] = self.writer.register_channel(
            name, "cdr", self.schemas[type_name], {"offered_qos_profiles": self.qos, "topic_type_hash": type_hash})
        self.count[name] = 0

    def write(self, topic: str, t_ns: int, data: bytes) -> None:
        self.writer.add_message(self.channels[topic], log_time=t_ns, data=data, publish_time=t_ns,
                                sequence=self.count[topic])
        self.count[topic] += 1
        self.times.append(t_ns)

    def bag_information(self) -> None:
        if self.record:  # what rosbag2 >= Jazzy stores in the file (trimmed to what readers use)
            info = {"version": 9, "storage_identifier": "mcap", "custom_data": self.custom_data,
                    "ros_distro": "jazzy", "relative_file_paths": [self.path.name]}
            self.writer.add_metadata("rosbag2", {"serialized_metadata": yaml.safe_dump(info)})

    def close(self) -> None:
        self.bag_information()
        self.writer.finish()
        self.stream.close()


def swim_messages(bag: Rosbag2Like, ks: range, t0_ns: int = 1_700_000_000_000_000_000) -> None:
    for k in ks:
        state = joint_state(k)
        bag.write(topics.JOINT_STATES, t0_ns + k * 1_000_000, cdr(state, JOINT_STATE))
        command = joint_state(k)
        bag.write(topics.JOINT_COMMAND, t0_ns + k * 1_000_000 + 500, cdr(command, JOINT_STATE))


def swim_topics(bag: Rosbag2Like) -> None:
    bag.topic(topics.JOINT_STATES, JOINT_STATE)
    bag.topic(topics.JOINT_COMMAND, JOINT_STATE)


def metadata_yaml(bag_dir: Path, files: list[Rosbag2Like], version: int = 9, custom: dict | None = None) -> None:
    topics = {}
    for f in files:
        for name, count in f.count.items():
            entry = topics.setdefault(name, {"count": 0})
            entry["count"] += count
    times = [t for f in files for t in f.times]
    qos = QOS_V9 if version >= 9 else QOS_V8
    info = {
        "version": version, "storage_identifier": "mcap",
        "duration": {"nanoseconds": max(times) - min(times)},
        "starting_time": {"nanoseconds_since_epoch": min(times)}, "message_count": len(times),
        "topics_with_message_count": [
            {"topic_metadata": {"name": name, "type": JOINT_STATE if "joint" in name else "other",
                                "serialization_format": "cdr",
                                "offered_qos_profiles": yaml.safe_load(qos) if version >= 9 else qos},
             "message_count": e["count"]} for name, e in topics.items()],
        "compression_format": "", "compression_mode": "",
        "relative_file_paths": [f.path.name for f in files],
    }
    if version >= 9:
        info["custom_data"] = custom
        info["ros_distro"] = "jazzy"
    (bag_dir / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}))


def make_layout(root: Path, layout: str) -> Path:
    bag = root / layout
    bag.mkdir(parents=True)
    custom = {"gait_period": str(GAIT_PERIOD), "n": str(N)}
    if layout == "split":
        first, second = Rosbag2Like(bag / "split_0.mcap", custom_data=custom), Rosbag2Like(bag / "split_1.mcap",
                                                                                             custom_data=custom)
        for f in (first, second):
            swim_topics(f)
        swim_messages(first, range(0, STATES // 2))
        swim_messages(second, range(STATES // 2, STATES))
        first.close()
        second.close()
        metadata_yaml(bag, [first, second], custom=custom)
    elif layout == "no_metadata":
        f = Rosbag2Like(bag / "no_metadata_0.mcap", custom_data=custom)
        swim_topics(f)
        swim_messages(f, range(STATES))
        f.close()  # the rosbag2 record still has the custom data
    elif layout == "old_metadata":
        # rosbag2 before Jazzy stored no bag information in the file
        f = Rosbag2Like(bag / "old_metadata_0.mcap", qos=QOS_V8, record=False)
        swim_topics(f)
        swim_messages(f, range(STATES))
        f.close()
        metadata_yaml(bag, [f], version=5)
    elif layout in ("alien_type", "service_event", "empty_hash", "unknown_schema"):
        f = Rosbag2Like(bag / f"{layout}_0.mcap", custom_data=custom)
        swim_topics(f)
        if layout == "alien_type":  # a type this machine does not have, its schema in the file
            f.topic("/alien", "test_msgs/msg/Probe", definition="float64 x\n", type_hash="")
        elif layout == "service_event":  # rosbag2's service-event schema: a srv definition rosbags cannot parse
            text = ("=" * 80 + "\nSRV: std_srvs/srv/Trigger\n---\nbool success\nstring message\n")
            f.topic("/simulator/reset/_service_event", "std_srvs/srv/Trigger_Event", definition=text,
                    type_hash="")
        elif layout == "empty_hash":
            f.topic("/odd", "std_msgs/msg/Float64", type_hash="")
        else:  # rosbag2 found no definition: encoding 'unknown', empty data
            f.topic("/mystery", "mystery_msgs/msg/Thing", definition="", encoding="unknown", type_hash="")
        swim_messages(f, range(STATES))
        extra = {"alien_type": "/alien", "service_event": "/simulator/reset/_service_event", "empty_hash": "/odd",
                 "unknown_schema": "/mystery"}[layout]
        for k in range(10):
            f.write(extra, 1_700_000_000_000_000_000 + k * 10_000_000 + 7, b"\x00\x01\x00\x00" + bytes(12))
        f.close()
        metadata_yaml(bag, [f], custom=custom)
    else:
        raise ValueError(layout)
    return bag


LAYOUTS = ("split", "no_metadata", "old_metadata", "alien_type", "service_event", "empty_hash", "unknown_schema")


def snake_bag_process(*args, env=None, timeout=120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "snake_energy.analysis.bag_cli", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, env=env)


class Verbs:
    """The ROS-free verbs in this process (the unit tier starts no process): (code, stdout, stderr)."""

    def __init__(self, capsys) -> None:
        self.capsys = capsys

    def __call__(self, *args) -> subprocess.CompletedProcess:
        from snake_energy.analysis.bag_cli import main

        self.capsys.readouterr()
        code = main([str(a) for a in args])
        out, err = self.capsys.readouterr()
        return subprocess.CompletedProcess(args, code, out, err)


@pytest.fixture
def snake_bag(capsys) -> Verbs:
    return Verbs(capsys)


@pytest.fixture(scope="module")
def layouts(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("layouts")
    return {name: make_layout(root, name) for name in LAYOUTS}


@pytest.fixture(scope="module")
def reference(layouts) -> dict:
    """The analysis of the plainest layout: every other one must give the same numbers."""
    from snake_energy.analysis.analyze import analyze

    return analyze(layouts["split"], None, None, None)[0]


@pytest.mark.parametrize("layout", LAYOUTS)
def test_info_lists_what_the_bag_holds(layouts, layout, snake_bag):
    r = snake_bag("info", layouts[layout])
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert ("Topic: /joint_states | Type: sensor_msgs/msg/JointState | Count: 400 | Serialization Format: cdr"
            in r.stdout)
    assert "Storage id:        mcap" in r.stdout and "Duration:          0.399000500s" in r.stdout
    if layout == "service_event":
        assert "Services:          1" in r.stdout
        assert "Service: /simulator/reset | Type: std_srvs/srv/Trigger | Event Count: 10" in r.stdout
    if layout == "split":
        assert "split_0.mcap\n                   split_1.mcap" in r.stdout
    if layout == "no_metadata":
        assert "no metadata.yaml" in r.stderr


@pytest.mark.parametrize("layout", LAYOUTS)
def test_analyze_gives_the_same_numbers_on_every_layout(layouts, reference, layout, snake_bag):
    r = snake_bag("analyze", layouts[layout], "--json", "--no-plots",
                  *(["--gait-period", GAIT_PERIOD, "--n", N] if layout == "old_metadata" else []))
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    got = json.loads(r.stdout.splitlines()[-1])
    assert got["cycles"] == 7 and got["energy"] > 0
    for key in ("energy", "p_avg", "sim_time", "max_joint_angle_deg"):
        assert got[key] == pytest.approx(reference[key], rel=1e-12), key


def test_analyze_checks_topics_before_asking_for_the_gait_period(tmp_path, snake_bag):
    f = Rosbag2Like(tmp_path / "odd_0.mcap", record=False)
    f.topic("/odd", "std_msgs/msg/Float64")
    f.write("/odd", 1, cdr(STORE.types["std_msgs/msg/Float64"](data=1.0), "std_msgs/msg/Float64"))
    f.close()
    r = snake_bag("analyze", tmp_path, "--no-plots")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "has no /joint_states (topics: /odd)" in r.stderr


@pytest.mark.parametrize("layout", LAYOUTS)
def test_recover_reindexes_every_layout_and_changes_nothing_twice(layouts, layout, tmp_path, snake_bag):
    bag = tmp_path / layout
    shutil.copytree(layouts[layout], bag)
    before = {p.name: p.read_bytes() for p in bag.glob("*.mcap")}
    r = snake_bag("recover", bag)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert "every file was complete" in r.stdout
    assert {p.name: p.read_bytes() for p in bag.glob("*.mcap")} == before  # the files are not touched
    meta = read_metadata(bag)
    first = (bag / "metadata.yaml").read_text()
    assert meta.version == 9 and meta.message_count == sum(t.message_count for t in meta.topics_with_message_count)
    assert all(q.history == "keep_last" for t in meta.topics_with_message_count
               for q in t.topic_metadata.offered_qos_profiles)  # old integer policies become names
    if layout != "old_metadata":
        assert meta.custom_data == {"gait_period": str(GAIT_PERIOD), "n": str(N)}
    assert snake_bag("recover", bag).returncode == 0 and (bag / "metadata.yaml").read_text() == first


@pytest.mark.parametrize("layout", ["alien_type", "service_event", "empty_hash", "unknown_schema", "split"])
def test_recover_rebuilds_an_unfinished_file_with_the_schemas_it_holds(layouts, layout, tmp_path, snake_bag):
    bag = tmp_path / layout
    shutil.copytree(layouts[layout], bag)
    last = sorted(bag.glob("*.mcap"))[-1]
    with BagReader(layouts[layout]) as reader:
        original = {name: (t.type, t.definition, t.type_description_hash) for name, t in reader.topics.items()}
    last.write_bytes(last.read_bytes()[:-300])  # the recorder killed before the summary
    (bag / "metadata.yaml").unlink()
    r = snake_bag("recover", bag)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert f"rebuilt {last.name}" in r.stdout and (bag / f"{last.name}.unfinished").exists()
    assert not (tmp_path / f"{layout}.recovering").exists()
    with BagReader(bag) as reader:
        assert {name: (t.type, t.definition, t.type_description_hash)
                for name, t in reader.topics.items()} == original
        assert reader.custom_data == {"gait_period": str(GAIT_PERIOD), "n": str(N)}
        assert sum(1 for _ in reader.messages()) > 700


@pytest.mark.slow
@pytest.mark.parametrize("layout", ["alien_type", "service_event", "split", "no_metadata"])
def test_play_skips_what_it_cannot_publish_and_plays_the_rest(layouts, layout):
    from support.ros import env_for, fresh_domain

    r = snake_bag_process("play", layouts[layout], "--rate", "10", env=env_for(fresh_domain()))
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    if layout == "alien_type":
        assert r.stderr.count("ignoring") == 1 and "ignoring /alien" in r.stderr
        assert "published 800 messages" in r.stderr
    else:
        assert "ignoring" not in r.stderr and "published 8" in r.stderr


@pytest.mark.slow
def test_play_with_only_an_uninstalled_topic_says_so(layouts):
    from support.ros import env_for, fresh_domain

    r = snake_bag_process("play", layouts["alien_type"], "--topics", "/alien", env=env_for(fresh_domain()))
    assert r.returncode == 2 and "ignoring /alien" in r.stderr and "nothing to play" in r.stderr


def test_unknown_verbs_and_help(tmp_path, snake_bag):
    r = snake_bag("squash", tmp_path)
    assert r.returncode == 2 and "unknown verb 'squash'" in r.stderr
    r = snake_bag("--help")
    assert r.returncode == 0 and all(verb in r.stdout for verb in ("record", "play", "info", "recover", "analyze"))
    r = snake_bag("info", tmp_path / "missing")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "does not exist" in r.stderr


def test_the_analysis_reads_joint_states_as_the_monitor_does_and_any_cdr_as_rosbags_does():
    """snake_sim.ros.cdr reads the bag's JointStates (the live monitor's reader, several times faster than
    rosbags'); CDR it refuses (big endian) is read by rosbags, and a loop topic of another type is a
    one-line error, never a crash."""
    from snake_energy.analysis.analyze import AnalysisError, Decoder
    from snake_sim.bag.reader import Topic

    msg = joint_state(7)
    decoder = Decoder({topics.JOINT_STATES: Topic(topics.JOINT_STATES, JOINT_STATE),
                       topics.JOINT_COMMAND: Topic(topics.JOINT_COMMAND, "std_msgs/msg/Float64")},
                      {topics.JOINT_STATES: tuple(msg.name)})
    little = decoder.joint_state(topics.JOINT_STATES, cdr(msg, JOINT_STATE))
    big = decoder.joint_state(topics.JOINT_STATES, bytes(STORE.serialize_cdr(msg, JOINT_STATE, little_endian=False)))
    for got in (little, big):
        assert got.stamp_ns == 7_000_000 and got.name == tuple(msg.name)
        for field in ("position", "velocity", "effort"):
            assert np.array_equal(getattr(got, field), getattr(msg, field))
    stray = cdr(STORE.types["std_msgs/msg/Float64"](data=1.0), "std_msgs/msg/Float64")
    with pytest.raises(AnalysisError, match="is not a sensor_msgs/JointState"):
        decoder.joint_state(topics.JOINT_COMMAND, stray)
