"""Reading a recorded swim for the analysis: the bag opened with the project's reader, the messages
decoded (the per-period JointStates with the project's CDR reader, the rest with rosbags), the plotted
series decimated, the validity scan in blocks and the optional CSV tables. ROS-free."""

from __future__ import annotations

import csv
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from snake_sim import defaults
from snake_sim.bag.errors import BagError
from snake_sim.bag.reader import BagReader
from snake_sim.physics.model import SnakeModel
from snake_sim.robot.geometry import body_states, first_crossing
from snake_sim.robot.params import load_preset
from snake_sim.ros import cdr
from snake_sim.stamps import stamp_ns

MAX_PLOT_POINTS = 20_000  # per plotted series
JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
VALIDITY_BLOCK = 4096  # states per block of the joint-limit and crossing scan


class AnalysisError(RuntimeError):
    """An expected failure (not a bag, unreadable, missing topics): reported without a traceback."""


@dataclass
class Series:
    """A time series of rows, appended one sample at a time."""
    t: list[float] = field(default_factory=list)
    rows: list[np.ndarray] = field(default_factory=list)

    def add(self, t: float, values) -> None:
        """One sample at time t."""
        self.t.append(t)
        self.rows.append(np.asarray(values, float))

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(times, rows) as arrays."""
        return np.asarray(self.t), np.asarray(self.rows)


def _flatten(prefix: str, value, out: dict) -> None:
    if hasattr(value, "__dataclass_fields__"):
        for name in value.__dataclass_fields__:
            if name.startswith("__"):
                continue  # rosbags' type tag
            _flatten(f"{prefix}.{name}" if prefix else name, getattr(value, name), out)
    elif isinstance(value, np.ndarray):
        for i, v in enumerate(value.tolist()):
            out[f"{prefix}[{i}]"] = v
    elif isinstance(value, list | tuple):
        if all(isinstance(v, str | int | float) for v in value):
            for i, v in enumerate(value):
                out[f"{prefix}[{i}]"] = v
        else:
            out[f"{prefix}.count"] = len(value)  # arrays of messages: too wide for a table
    elif isinstance(value, str | int | float | bool):
        out[prefix] = value


def open_bag(bag: Path) -> BagReader:
    """The bag opened with the project's reader (streams chunk by chunk, checks every CRC)."""
    try:
        return BagReader(bag).open()
    except BagError as exc:
        raise AnalysisError(str(exc)) from None


class Decoder:
    """CDR bytes -> rosbags message objects, for the topics asked for: the types rosbags knows for Jazzy,
    else the schema the bag itself holds (ros2msg). A topic whose type cannot be resolved either way
    raises AnalysisError when it is needed and is skipped (one warning) when it is not."""

    def __init__(self, topics: dict, names_expected: dict[str, tuple[str, ...]] | None = None) -> None:
        """``names_expected``: per JointState topic, the names its messages usually carry (read faster)."""
        from rosbags.typesys import Stores, get_typestore  # costly: rosbags

        self.store = get_typestore(Stores.ROS2_JAZZY)
        self.topics = topics
        self.types: dict[str, str | None] = {}
        self.joint_decoders: dict[str, cdr.JointStateDecoder] = {}
        self.names_expected = names_expected or {}

    def type_of(self, topic: str) -> str | None:
        """The message type rosbags decodes ``topic`` with (None: it cannot)."""
        if topic not in self.types:
            self.types[topic] = self._resolve(self.topics[topic])
        return self.types[topic]

    def _resolve(self, topic) -> str | None:
        from rosbags.typesys import get_types_from_msg  # costly: rosbags

        if topic.type in self.store.types:
            return topic.type
        if topic.schema_encoding == "ros2msg" and topic.definition and "/msg/" in topic.type:
            try:
                self.store.register(get_types_from_msg(topic.definition.decode(), topic.type))
                return topic.type
            except Exception:  # noqa: BLE001 - rosbags' parser raises its own and generic types
                return None
        return None

    def joint_state(self, topic: str, data: bytes) -> cdr.JointStateData:
        """A sensor_msgs/JointState topic's message: read by snake_sim.ros.cdr, as the live monitor reads it
        (the same floats as rosbags', several times faster); rosbags' reading for CDR it does not take."""
        if self.topics[topic].type == JOINT_STATE_TYPE:
            decoder = self.joint_decoders.get(topic)
            if decoder is None:
                decoder = self.joint_decoders[topic] = cdr.JointStateDecoder(self.names_expected.get(topic, ()))
            try:
                return decoder(data)
            except cdr.CdrError:
                pass  # a layout the fast reader refuses (big-endian CDR, say): rosbags decides
        msg = self.decode(topic, data)
        try:
            return cdr.JointStateData(stamp_ns(msg.header.stamp), msg.header.frame_id, tuple(msg.name),
                                      *(np.asarray(getattr(msg, f), float) for f in ("position", "velocity", "effort")))
        except AttributeError:
            raise AnalysisError(f"{topic}: {self.topics[topic].type} is not a sensor_msgs/JointState") from None

    def decode(self, topic: str, data: bytes):
        """``data`` of ``topic`` as a rosbags message object; AnalysisError if it cannot be decoded."""
        msgtype = self.type_of(topic)
        if msgtype is None:
            raise AnalysisError(f"{topic}: its type {self.topics[topic].type or '(none)'} cannot be decoded "
                                "(not a Jazzy type and no usable schema in the bag)")
        try:
            return self.store.deserialize_cdr(data, msgtype)
        except Exception as exc:  # noqa: BLE001 - any decoding failure is the bag's, not ours
            raise AnalysisError(f"{topic}: message cannot be decoded as {msgtype}: {exc}") from None


class Decimated:
    """Every ``step``-th sample of a series: plots need a few thousand points, not every period."""

    def __init__(self, expected: int, max_points: int = MAX_PLOT_POINTS) -> None:
        self.step = max(1, -(-int(expected) // max_points))
        self.series = Series()
        self.seen = 0

    def add(self, t: float, values) -> None:
        """Keep every k-th sample, so that a series holds at most its point budget."""
        if self.seen % self.step == 0:
            self.series.add(t, values)
        self.seen += 1


class ValidityScan:
    """The largest joint angle and the first time links cross, over every state, in blocks."""

    def __init__(self, robot) -> None:
        self.robot = robot
        self.t: list[float] = []
        self.phi: list = []
        self.max_angle = 0.0
        self.cross_at: float | None = None
        self.count = 0

    def add(self, t: float, phi) -> None:
        """The joint angles at time t, scanned a block at a time."""
        self.t.append(t)
        self.phi.append(phi)
        if len(self.t) >= VALIDITY_BLOCK:
            self.flush()

    def flush(self) -> None:
        """Scan the block held so far for the largest joint angle and the first link crossing."""
        if not self.t:
            return
        block = validity(self.robot, np.asarray(self.t), np.asarray(self.phi, float))
        self.count += len(self.t)
        self.max_angle = max(self.max_angle, block["max_joint_angle_deg"])
        if self.cross_at is None:
            self.cross_at = block["links_cross_at"]
        self.t, self.phi = [], []

    def result(self) -> dict:
        """The largest joint angle (deg) and when links first crossed (None: never)."""
        self.flush()
        return {"max_joint_angle_deg": self.max_angle if self.count else math.nan, "links_cross_at": self.cross_at}


class CsvTables:
    """``--csv``: one CSV per topic, fields flattened; topics that cannot be decoded are skipped."""

    def __init__(self, out: Path, decoder: Decoder) -> None:
        self.out, self.decoder = out, decoder
        self.writers: dict[str, tuple] = {}
        self.skipped: set[str] = set()

    def add(self, topic: str, log_time: int, data: bytes, msg=None) -> None:
        """One message as a CSV row of its topic's table (fields flattened)."""
        if topic in self.skipped:
            return
        if msg is None:
            if self.decoder.type_of(topic) is None:
                self.skipped.add(topic)
                print(f"snake-bag analyze: {topic}: type {self.decoder.topics[topic].type} cannot be decoded; "
                      "no CSV for it", file=sys.stderr)
                return
            msg = self.decoder.decode(topic, data)
        row: dict = {"log_time_ns": log_time}
        _flatten("", msg, row)
        if topic not in self.writers:
            f = (self.out / (topic.strip("/").replace("/", "__") + ".csv")).open("w", newline="")
            w = csv.DictWriter(f, fieldnames=list(row), extrasaction="ignore")
            w.writeheader()
            self.writers[topic] = (f, w)
        self.writers[topic][1].writerow(row)

    def close(self) -> None:
        """Close every table's file."""
        for f, _ in self.writers.values():
            f.close()

def validity(robot, t: np.ndarray, phi: np.ndarray) -> dict:
    """The largest joint angle and when links first crossed (None: never), from the joint angles alone."""
    if phi.ndim != 2 or not phi.size:
        return {"max_joint_angle_deg": math.nan, "links_cross_at": None}
    if phi.shape[1] != robot.n - 1:  # the shape alone decides: any robot with that many equal links
        robot = load_preset(defaults.PRESET, n=phi.shape[1] + 1)
    k = first_crossing(model := SnakeModel(robot), body_states(model, phi))
    return {"max_joint_angle_deg": math.degrees(float(np.max(np.abs(phi)))),
            "links_cross_at": None if k is None else float(t[k])}
