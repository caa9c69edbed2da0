"""The robot's frames and URDF (ROS-free): the TF chain reproduces every link's pose, the URDF's joints
reproduce the chain, and a URDF parser reads it."""

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from snake_sim.physics.model import SnakeModel
from snake_sim.robot.params import load_preset
from snake_sim.robot.robot_description import BASE_FRAME, ODOM_FRAME, frames, joint_names, link_names, link_radius, urdf


def compose(a, b):
    x, y, yaw = a
    c, s = math.cos(yaw), math.sin(yaw)
    return x + c * b[0] - s * b[1], y + s * b[0] + c * b[1], yaw + b[2]


@pytest.mark.parametrize("n", [2, 5, 10])
def test_the_tf_chain_puts_every_link_where_the_model_has_it(n):
    model = SnakeModel(load_preset("paper", n=n))
    rng = np.random.default_rng(n)
    x = model.state_from_joints(rng.uniform(-1, 1, n - 1), np.zeros(n - 1), heading=0.7, p=(1.5, -2.0))
    theta, p, _, _ = model.split(x)
    X, Y = model.link_positions(x)
    tree = frames(theta, X, Y, p, model.heading(x), model.params.l)
    assert [(t.parent, t.child) for t in tree] == [(ODOM_FRAME, BASE_FRAME)] + list(
        zip([BASE_FRAME, *link_names(n)[:-1]], link_names(n), strict=True))
    pose = (0.0, 0.0, 0.0)
    for k, t in enumerate(tree):
        pose = compose(pose, (t.x, t.y, t.yaw))
        if k == 0:
            assert pose == pytest.approx((p[0], p[1], model.heading(x)), abs=1e-12)
        if k >= 1:
            i = k - 1  # link_{i+1}: its CM is l along its x from its frame
            cm = compose(pose, (model.params.l, 0.0, 0.0))
            assert cm[:2] == pytest.approx((X[i], Y[i]), abs=1e-12) and cm[2] == pytest.approx(theta[i], abs=1e-12)
    phi = model.mats.D @ theta
    for t, angle in zip(tree[2:], phi, strict=True):  # each joint: 2l along the parent, rotated by -phi_i
        assert (t.x, t.y) == (2 * model.params.l, 0.0) and t.yaw == pytest.approx(-angle, abs=1e-15)


def test_the_urdf_has_n_links_and_n_minus_1_limited_revolute_joints_about_minus_z():
    params = load_preset("paper", n=10)
    root = ET.fromstring(urdf(params))
    links = [e.get("name") for e in root.iter("link")]
    joints = root.findall("joint")  # the robot's own; the <ros2_control> block names them again
    assert links == link_names(10) and [j.get("name") for j in joints] == joint_names(10)
    assert [j.get("name") for j in root.find("ros2_control").findall("joint")] == joint_names(10)
    for i, j in enumerate(joints):
        assert j.get("type") == "revolute" and j.find("axis").get("xyz") == "0 0 -1"
        assert (j.find("parent").get("link"), j.find("child").get("link")) == (f"link_{i + 1}", f"link_{i + 2}")
        limit = j.find("limit")
        assert float(limit.get("upper")) == pytest.approx(math.pi / 2) == -float(limit.get("lower"))
        assert float(j.find("origin").get("xyz").split()[0]) == 2 * params.l
    inertial = root.find("link/inertial")
    assert float(inertial.find("mass").get("value")) == params.m
    assert float(inertial.find("inertia").get("izz")) == pytest.approx(params.J)
    # Neutrally buoyant: the cylinder displaces the link's mass of water.
    r = link_radius(params)
    assert 1000.0 * math.pi * r * r * 2 * params.l == pytest.approx(params.m)


def test_a_urdf_parser_reads_it_and_its_joints_give_the_tf_chain():
    from urdf_parser_py.urdf import URDF

    model = SnakeModel(load_preset("paper", n=6))
    robot = URDF.from_xml_string(urdf(model.params))
    assert robot.get_root() == "link_1" and len(robot.links) == 6 and len(robot.joints) == 5
    phi = np.array([0.3, -0.2, 0.5, 0.1, -0.4])
    x = model.state_from_joints(phi, np.zeros(5), heading=0.2, p=(0.0, 0.0))
    theta, p, _, _ = model.split(x)
    X, Y = model.link_positions(x)
    chain = frames(theta, X, Y, p, model.heading(x), model.params.l)[2:]
    for joint, angle, t in zip(robot.joints, phi, chain, strict=True):
        ox, oy, _ = joint.origin.xyz
        assert joint.type == "revolute" and joint.origin.rpy == [0.0, 0.0, 0.0]
        yaw = angle * joint.axis[2]  # a rotation about the joint's axis (0 0 -1) by its position phi_i
        assert (ox, oy, yaw) == pytest.approx((t.x, t.y, t.yaw), abs=1e-15)
        assert joint.limit.upper == pytest.approx(math.pi / 2) and joint.limit.effort > 0
