"""Validity checks: crossing links and joint angles."""

import math

import numpy as np

from snake_sim.physics.model import SnakeModel
from snake_sim.robot.geometry import crossing_links, first_crossing, max_joint_angle
from snake_sim.robot.params import load_preset


def state(model, phi):
    return model.state_from_joints(np.asarray(phi, float), np.zeros(model.n - 1))


def test_a_straight_or_gently_curved_body_has_no_crossing():
    model = SnakeModel(load_preset("paper", n=10))
    assert crossing_links(model, state(model, np.zeros(9))) == []
    assert crossing_links(model, state(model, np.full(9, math.radians(30)))) == []  # an open arc


def test_a_body_folded_onto_itself_crosses():
    model = SnakeModel(load_preset("paper", n=4))
    # Two joints bent 150 deg the same way fold the front links back across the tail link.
    folded = state(model, [math.radians(150), math.radians(150), 0.0])
    pairs = crossing_links(model, folded)
    assert pairs and all(j >= i + 2 for i, j in pairs)
    states = np.vstack([state(model, np.zeros(3)), folded])
    assert first_crossing(model, states) == 1 and first_crossing(model, states[:1]) is None


def test_max_joint_angle_over_a_trajectory():
    model = SnakeModel(load_preset("paper", n=5))
    states = np.vstack([state(model, [0.1, -0.4, 0.2, 0.0]), state(model, [0.0, 0.3, -0.2, 0.5])])
    assert abs(max_joint_angle(model, states) - 0.5) < 1e-12


def test_a_swim_reports_its_largest_joint_angle_and_when_links_cross():
    from snake_energy.experiments.swim import SwimOptions, simulate_swim

    paper = simulate_swim(distance=0.05, options=SwimOptions(t_max=2.0))
    assert paper.first_link_crossing is None and abs(math.degrees(paper.max_joint_angle) - 20.0) < 0.5
    folded = simulate_swim(n=20, alpha=50, distance=0.05, options=SwimOptions(t_max=2.0))
    assert folded.first_link_crossing == 0.0  # the gait's own start pose folds 20 links at 50 deg (docs/study.md)


def test_link_ends_of_many_states_equal_the_model_s_joint_positions():
    from snake_sim.robot.geometry import link_ends

    model = SnakeModel(load_preset("paper", n=6))
    rng = np.random.default_rng(3)
    states = rng.normal(size=(5, model.layout.size))
    xs, ys = link_ends(model, states)
    for k, x in enumerate(states):
        jx, jy = model.joint_positions(x)
        assert np.allclose(xs[k], jx, atol=1e-14) and np.allclose(ys[k], jy, atol=1e-14)


def test_the_fast_path_reports_the_same_validity_as_the_reference():
    from snake_control.controller import GaitController
    from snake_control.gait import Gait
    from snake_control.pd import JointPD
    from snake_energy.experiments.fast_swim import fast_swim
    from snake_energy.experiments.swim import SwimOptions, swim

    for n, alpha in ((10, 20.0), (20, 50.0)):
        model = SnakeModel(load_preset("paper", n=n))
        controller = GaitController(Gait.from_degrees(n, alpha, 70.0, 20.0), JointPD.create(n - 1))
        options = SwimOptions(distance=0.05, t_max=2.0)
        fast, reference = fast_swim(model, controller, options), swim(model, controller, options)
        assert (fast.first_link_crossing is None) == (reference.first_link_crossing is None)
        assert abs(fast.max_joint_angle - reference.max_joint_angle) < math.radians(0.5), n


def test_body_states_have_the_joint_angles_and_the_crossings_of_any_pose_with_them():
    from snake_sim.robot.geometry import body_states

    model = SnakeModel(load_preset("paper", n=4))
    phi = np.array([[0.0, 0.0, 0.0], [math.radians(150), math.radians(150), 0.0]])
    states = body_states(model, phi)
    assert np.allclose(states[:, model.layout.theta] @ model.mats.D.T, phi, atol=1e-14)
    moved = model.state_from_joints(phi[1], np.zeros(3), heading=1.2, p=(3.0, -2.0))
    assert crossing_links(model, states[1]) == crossing_links(model, moved) != []
    assert first_crossing(model, states) == 1
