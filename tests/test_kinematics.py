"""model.kinematics against DART: the URDF's forward kinematics, computed without the simulator, puts every
link where the simulator has it, in a walking pose with the trunk tilted."""

import numpy as np

from model.kinematics import box_model, quaternion_xyzw, trunk_rotation
from plant.sim.biped_sim import N_ROOT, BipedSim


def test_forward_kinematics_matches_the_simulator():
    sim = BipedSim()
    sim.reset(seed=3)
    rng = np.random.default_rng(0)
    q = sim.skel.getPositions()
    q[N_ROOT:] += rng.uniform(-0.4, 0.4, q.size - N_ROOT)
    q[:3] = [0.1, -0.2, 0.05]  # a tilted, turned trunk (FreeJoint rotation vector)
    sim.skel.setPositions(q)
    truth = sim.ground_truth()
    model = box_model()
    frames = model.link_transforms(truth.trunk_pos, truth.trunk_rpy, q[N_ROOT:])
    assert set(frames) == {sim.skel.getBodyNode(i).getName() for i in range(sim.skel.getNumBodyNodes())}
    for link, (p, R) in frames.items():
        T = sim.skel.getBodyNode(link).getWorldTransform()
        np.testing.assert_allclose(p, T.translation(), atol=1e-9, err_msg=link)
        np.testing.assert_allclose(R, T.rotation(), atol=1e-9, err_msg=link)
    centres, quats = model.pose(truth.trunk_pos, truth.trunk_rpy, q[N_ROOT:])
    assert centres.shape == (len(model.boxes), 3) and quats.shape == (len(model.boxes), 4)
    np.testing.assert_allclose(np.linalg.norm(quats, axis=1), 1.0, atol=1e-12)
    foot = model.links.index("l_foot")
    T = sim.skel.getBodyNode("l_foot").getWorldTransform()
    np.testing.assert_allclose(centres[foot], T.translation() + T.rotation() @ [0.0, 0.02, -0.03], atol=1e-9)


def test_quaternions_of_rotations_round_trip():
    rng = np.random.default_rng(1)
    for _ in range(200):
        R = trunk_rotation(rng.uniform(-3.1, 3.1, 3))
        x, y, z, w = quaternion_xyzw(R)
        back = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                         [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                         [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        np.testing.assert_allclose(back, R, atol=1e-9)
    half_turn = np.diag([1.0, -1.0, -1.0])
    np.testing.assert_allclose(np.abs(quaternion_xyzw(half_turn)), [1.0, 0.0, 0.0, 0.0], atol=1e-12)
