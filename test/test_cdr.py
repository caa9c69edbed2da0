"""snake_sim.ros.cdr against the bytes Fast DDS itself sends, against rosbags' strict decoder, and against
every way a message can be broken."""

import random
import struct

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from snake_sim.ros import cdr
from snake_sim.ros.interface import joint_names

# Received by a raw rclpy subscription from a typed publisher (rclpy 7.1.6, rmw_fastrtps_cpp 8.4.3):
# (names, position, velocity, effort, frame_id, stamp_ns) -> bytes.
FAST_DDS = [
    ((["joint_1", "j2x"], [1.0, 2.0], [3.0, 4.0], [], "", 3_000_000_007),
     "000100000300000007000000010000000000000002000000080000006a6f696e745f3100040000006a32780002000000000000"
     "00000000000000f03f000000000000004002000000000000000000000000000840000000000000104000000000"),
    ((["ab"], [1.5], [], [2.5], "odomx", 0),
     "000100000000000000000000060000006f646f6d780000000100000003000000616200000100000000000000000000000000f8"
     "3f00000000010000000000000000000440"),
    (([], [], [], [], "", 0), "000100000000000000000000010000000000000000000000000000000000000000000000"),
]
TYPES = get_typestore(Stores.ROS2_JAZZY)


def encoded(names, position, velocity, effort, frame_id="", stamp_ns=0) -> bytes:
    encoder = cdr.JointStateEncoder(names, len(position), len(velocity), len(effort), frame_id=frame_id)
    return encoder.encode(stamp_ns, position, velocity, effort)


@pytest.mark.parametrize(("fields", "wire"), FAST_DDS)
def test_the_encoder_writes_exactly_what_fast_dds_sends(fields, wire):
    assert encoded(*fields).hex() == wire


@pytest.mark.parametrize(("fields", "wire"), FAST_DDS)
def test_the_decoder_reads_what_fast_dds_sends(fields, wire):
    names, position, velocity, effort, frame_id, stamp_ns = fields
    for decode in (cdr.decode_joint_state, cdr.JointStateDecoder(names)):
        msg = decode(bytes.fromhex(wire))
        assert (msg.name, msg.frame_id, msg.stamp_ns) == (tuple(names), frame_id, stamp_ns)
        for got, want in ((msg.position, position), (msg.velocity, velocity), (msg.effort, effort)):
            np.testing.assert_array_equal(got, want)


def test_rosbags_strict_decoder_reads_the_robots_messages():
    names, rng = joint_names(20), np.random.default_rng(1)
    for frame_id in ("", "o", "od", "odo", "odom"):  # every padding after the frame
        values = rng.normal(size=(3, 19))
        msg = TYPES.deserialize_cdr(encoded(names, *values, frame_id=frame_id, stamp_ns=12_345_678_901),
                                    "sensor_msgs/msg/JointState")
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (12, 345_678_901, frame_id)
        assert list(msg.name) == names
        np.testing.assert_array_equal(np.array([msg.position, msg.velocity, msg.effort]), values)


def test_rosbags_bytes_and_big_endian_bytes_decode_alike():
    names = ["a", "bb", "ccc"]
    little = TYPES.serialize_cdr(TYPES.types["sensor_msgs/msg/JointState"](
        header=TYPES.types["std_msgs/msg/Header"](stamp=TYPES.types["builtin_interfaces/msg/Time"](sec=4, nanosec=5),
                                                  frame_id="x"),
        name=names, position=np.array([1.0, 2.0, 3.0]), velocity=np.array([]), effort=np.array([7.0, 8.0, 9.0])),
        "sensor_msgs/msg/JointState")
    decoder = cdr.JointStateDecoder(names)
    msg = decoder(little)
    assert msg.name == tuple(names) and msg.stamp_ns == 4_000_000_005
    np.testing.assert_array_equal(msg.effort, [7.0, 8.0, 9.0])
    swapped = big_endian_joint_state(4_000_000_005, "x", names, [1.0, 2.0, 3.0], [], [7.0, 8.0, 9.0])
    msg_be = decoder(swapped)
    assert (msg_be.stamp_ns, msg_be.frame_id, msg_be.name) == (msg.stamp_ns, msg.frame_id, msg.name)
    for a, b in ((msg.position, msg_be.position), (msg.velocity, msg_be.velocity), (msg.effort, msg_be.effort)):
        np.testing.assert_array_equal(a, b)
        assert b.dtype.isnative and b.flags.aligned and b.flags.writeable


def big_endian_joint_state(stamp_ns, frame_id, names, position, velocity, effort) -> bytes:
    """A hand-written big-endian writer (rclpy and rosbags only write little endian)."""
    out = bytearray(b"\x00\x00\x00\x00")

    def align(size):
        out.extend(b"\x00" * (-(len(out) - 4) % size))

    def string(text):
        align(4)
        raw = text.encode() + b"\x00"
        out.extend(struct.pack(">I", len(raw)) + raw)

    out.extend(struct.pack(">iI", *divmod(stamp_ns, 1_000_000_000)))
    string(frame_id)
    align(4)
    out.extend(struct.pack(">I", len(names)))
    for name in names:
        string(name)
    for values in (position, velocity, effort):
        align(4)
        out.extend(struct.pack(">I", len(values)))
        if values:
            align(8)
            out.extend(struct.pack(f">{len(values)}d", *values))
    return bytes(out)


def test_names_are_read_string_by_string_when_they_are_not_the_expected_ones():
    decoder = cdr.JointStateDecoder(joint_names(10))
    other = encoded(joint_names(9), [0.0] * 8, [0.0] * 8, [0.0] * 8)
    assert decoder(other).name == tuple(joint_names(9))
    # The expected names after a frame id: the block sits elsewhere but is still recognised or parsed.
    shifted = encoded(joint_names(10), [0.5] * 9, [], [], frame_id="abc")
    assert decoder(shifted).name == tuple(joint_names(10)) and decoder(shifted).frame_id == "abc"


def test_every_truncation_and_random_damage_is_a_cdr_error():
    good = encoded(joint_names(10), [0.1] * 9, [0.2] * 9, [0.3] * 9, frame_id="odom", stamp_ns=7)
    decoder = cdr.JointStateDecoder(joint_names(10))
    for end in range(len(good) - 4):  # the last effort value's bytes gone, and every shorter prefix
        with pytest.raises(cdr.CdrError):
            decoder(good[:end])
    rng = random.Random(3)
    for _ in range(2000):
        damaged = bytearray(good)
        for _ in range(rng.randint(1, 4)):
            damaged[rng.randrange(len(damaged))] = rng.randrange(256)
        try:
            msg = decoder(bytes(damaged))
        except cdr.CdrError:
            continue
        assert isinstance(msg, cdr.JointStateData)  # damage in a value or name byte can still decode


def decoded_or_error(decoder, data):
    try:
        msg = decoder(data)
    except cdr.CdrError as exc:
        return str(exc)
    return (msg.stamp_ns, msg.frame_id, msg.name, *(tuple(getattr(msg, f)) for f in cdr.JOINT_STATE_ARRAYS))


@pytest.mark.parametrize("arrays", [(9, 9, 9), (9, 0, 9), (0, 0, 9), (9, 9, 0)])
def test_a_decoder_that_knows_the_layout_reads_what_a_fresh_one_reads(arrays, monkeypatch):
    # After one good message the decoder reads messages laid out alike at the known offsets: the same
    # result, or the same error, as a decoder that parses every field, whatever the damage.
    names = joint_names(10)
    good = encoded(names, *([0.1 * (i + 1)] * n for i, n in enumerate(arrays)), frame_id="odom", stamp_ns=7)
    learned = cdr.JointStateDecoder(names)
    learned(good)
    with monkeypatch.context() as m:  # a message laid out alike never reaches the field-by-field reader
        m.setattr(cdr, "_Reader", None)
        restamped = bytearray(good)
        restamped[4:12] = struct.pack("<iI", 3, 5)
        assert learned(bytes(restamped)).stamp_ns == 3_000_000_005
    rng = random.Random(sum(arrays))
    for trial in range(3000):
        damaged = bytearray(good)
        if trial % 3 == 0:  # stamp and values only: the fast path
            values = rng.sample(range(4, 12), 2) + [rng.randrange(len(good) - 8, len(good))]
            for i in values:
                damaged[i] = rng.randrange(256)
        else:
            for _ in range(rng.randint(1, 3)):
                damaged[rng.randrange(len(damaged))] = rng.randrange(256)
        assert decoded_or_error(learned, bytes(damaged)) == decoded_or_error(cdr.JointStateDecoder(names),
                                                                              bytes(damaged))
    other_frame = encoded(names, [0.5] * 9, [0.5] * 9, [0.5] * 9, frame_id="base", stamp_ns=2_000_000_001)
    msg = learned(other_frame)
    assert (msg.frame_id, msg.stamp_ns, msg.velocity[0]) == ("base", 2_000_000_001, 0.5)


@pytest.mark.parametrize(("data", "needle"), [
    (b"\x00\x01", "shorter than the CDR encapsulation header"),
    (b"\x00\x07\x00\x00" + bytes(40), "not plain CDR"),
    (b"\x00\x01\x00\x00" + struct.pack("<iII", 0, 0, 0xFFFFFFFF), "header.frame_id"),
    (b"\x00\x01\x00\x00" + struct.pack("<iII", 0, 0, 1) + b"\x00\x00\x00\x00" + struct.pack("<I", 0x7FFFFFFF),
     "cannot fit"),
    (b"\x00\x01\x00\x00" + struct.pack("<iII", 0, 0, 2) + b"ab\x00\x00", "terminating NUL"),
    (b"\x00\x01\x00\x00" + struct.pack("<iII", 0, 0, 2) + b"\xff\x00\x00\x00", "not UTF-8"),
    (b"\x00\x01\x00\x00" + struct.pack("<iII", 0, 0, 1) + b"\x00\x00\x00\x00" + struct.pack("<II", 0, 1000) + bytes(16),
     "position"),
])
def test_malformed_bytes_say_what_is_wrong(data, needle):
    with pytest.raises(cdr.CdrError, match=needle):
        cdr.decode_joint_state(data)


def test_the_encoder_refuses_wrong_lengths_and_stamps_out_of_range():
    encoder = cdr.JointStateEncoder(joint_names(4), 3, 3, 0)
    with pytest.raises(ValueError, match="position needs 3 values, got 2"):
        encoder.encode(0, [0.0, 1.0], [0.0] * 3)
    with pytest.raises(ValueError, match="effort needs 0 values, got 1"):
        encoder.encode(0, [0.0] * 3, [0.0] * 3, [1.0])
    with pytest.raises(cdr.CdrError, match="int32 seconds"):
        encoder.encode(2**31 * 1_000_000_000, [0.0] * 3, [0.0] * 3)
    # A refused call leaves the encoder as it was.
    assert cdr.decode_joint_state(encoder.encode(5, [1.0] * 3, [2.0] * 3)).position.tolist() == [1.0] * 3


def test_the_clock_is_its_stamp():
    data = cdr.encode_clock(5_000_000_009)
    assert data.hex() == "000100000500000009000000"  # as Fast DDS sends rosgraph_msgs/Clock
    msg = TYPES.deserialize_cdr(data, "rosgraph_msgs/msg/Clock")
    assert (msg.clock.sec, msg.clock.nanosec) == (5, 9)


def body_messages():
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import Pose, PoseArray, PoseStamped
    from nav_msgs.msg import Odometry
    from visualization_msgs.msg import Marker, MarkerArray

    pose = PoseStamped()
    pose.header.stamp, pose.header.frame_id = Time(sec=1, nanosec=2), "odom"
    pose.pose.position.x, pose.pose.orientation.w = 0.5, 1.0
    odom = Odometry(child_frame_id="base_link")
    odom.pose.covariance[7], odom.twist.twist.angular.z = 0.25, -3.0
    links = PoseArray(poses=[Pose() for _ in range(3)])
    links.poses[2].position.y = 7.0
    marker = Marker(ns="links", id=4, type=Marker.CUBE, text="head", frame_locked=True)
    marker.color.r, marker.scale.x = 0.25, 0.3
    return [pose, odom, links, MarkerArray(markers=[marker, Marker(ns="x")])]


@pytest.mark.parametrize("msg", body_messages(), ids=lambda m: type(m).__name__)
def test_a_message_template_is_the_message_for_rclpy_and_rosbags(msg):
    from rclpy.serialization import deserialize_message, serialize_message

    data = cdr.MessageTemplate(msg).encode()
    assert deserialize_message(data, type(msg)) == deserialize_message(serialize_message(msg), type(msg))
    name = type(msg).__module__.split(".")[0] + "/msg/" + type(msg).__name__
    TYPES.deserialize_cdr(data, name)  # strict: sizes and padding


def test_a_message_template_writes_doubles_and_stamps_in_place():
    from rclpy.serialization import deserialize_message

    pose = body_messages()[0]
    template = cdr.MessageTemplate(pose)
    template.doubles[template.index("pose.position.y")] = -1.25
    template.set_stamp(template.stamp_offset("header.stamp"), 9_000_000_008)
    back = deserialize_message(template.encode(), type(pose))
    assert (back.pose.position.x, back.pose.position.y) == (0.5, -1.25)
    assert (back.header.stamp.sec, back.header.stamp.nanosec) == (9, 8)
    with pytest.raises(TypeError, match="not a double"):
        template.index("header.stamp.sec")
    with pytest.raises(KeyError):
        template.index("pose.position.w")


def test_a_joint_state_template_is_what_the_joint_state_encoder_writes():
    from sensor_msgs.msg import JointState

    msg = JointState(name=["a", "bcd"], position=[1.0, 2.0], velocity=[], effort=[3.0, 4.0])
    msg.header.stamp.sec = 6
    assert cdr.MessageTemplate(msg).encode() == encoded(["a", "bcd"], [1.0, 2.0], [], [3.0, 4.0], stamp_ns=6 * 10**9)


def test_the_body_messages_show_the_model_state():
    from snake_sim.physics.model import SnakeModel
    from snake_sim.robot.params import load_preset
    from snake_sim.ros.body_messages import BodyMessages

    model = SnakeModel(load_preset("paper"))
    body = BodyMessages(model)
    x = np.random.default_rng(4).normal(size=2 * (model.n + 2)) * 0.3
    pose, links = (TYPES.deserialize_cdr(data, name) for data, name in zip(
        body.view(x, 2_500_000_000), ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseArray"), strict=True))
    odom = TYPES.deserialize_cdr(body.odometry(x, 2_500_000_000), "nav_msgs/msg/Odometry")
    markers = TYPES.deserialize_cdr(body.marker_bytes(), "visualization_msgs/msg/MarkerArray")
    theta, p, thd, _ = model.split(x)
    heading = model.heading(x)
    for stamped in (pose, odom, links, *markers.markers):
        assert (stamped.header.stamp.sec, stamped.header.stamp.nanosec, stamped.header.frame_id) == (2, 5e8, "odom")
    for q, yaw in ((pose.pose.orientation, heading), (odom.pose.pose.orientation, heading)):
        assert (q.x, q.y) == (0.0, 0.0) and 2 * np.arctan2(q.z, q.w) == pytest.approx(yaw)
    assert (pose.pose.position.x, pose.pose.position.y) == (p[0], p[1]) == (odom.pose.pose.position.x,
                                                                            odom.pose.pose.position.y)
    assert odom.twist.twist.linear.x == pytest.approx(model.forward_velocity(x))
    assert odom.twist.twist.angular.z == pytest.approx(np.mean(thd))
    X, Y = model.link_positions(x)
    for i, (link, marker) in enumerate(zip(links.poses, markers.markers, strict=True)):
        assert (link.position.x, link.position.y) == (X[i], Y[i])
        assert 2 * np.arctan2(link.orientation.z, link.orientation.w) == pytest.approx(theta[i])
        assert marker.pose == link and marker.id == i and marker.scale.x == pytest.approx(2 * model.params.l * 0.95)
    assert markers.markers[-1].color.r == pytest.approx(0.9)  # the head


def test_float64_and_header_stamps_read_back():
    for value in (0.0, -2.5, 1e300, float("inf")):
        data = cdr.encode_float64(value)
        assert TYPES.deserialize_cdr(data, "std_msgs/msg/Float64").data == value
        assert cdr.decode_float64(data) == value
    assert np.isnan(cdr.decode_float64(cdr.encode_float64(float("nan"))))
    assert cdr.decode_float64(b"\x00\x00\x00\x00" + struct.pack(">d", 3.25)) == 3.25  # big endian
    pose = body_messages()[0]
    assert cdr.decode_header_stamp(cdr.MessageTemplate(pose).encode()) == 1_000_000_002
    for short in (b"", b"\x00\x01\x00\x00\x01", cdr.encode_float64(1.0)[:-1]):
        with pytest.raises(cdr.CdrError):
            cdr.decode_float64(short)


def test_odometry_reads_back_and_truncated_odometry_is_a_cdr_error():
    odom = body_messages()[1]
    odom.pose.pose.position.x, odom.twist.twist.linear.x = 1.5, 0.125
    data = cdr.MessageTemplate(odom).encode()
    msg = cdr.decode_odometry(data)
    assert (msg.child_frame_id, msg.position[0], msg.linear[0], msg.angular[2]) == ("base_link", 1.5, 0.125, -3.0)
    for end in range(0, len(data), 7):
        with pytest.raises(cdr.CdrError):
            cdr.decode_odometry(data[:end])
