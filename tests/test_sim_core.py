"""BipedSim core: model, standing, open-loop stepping, pushes, determinism, sensors."""

import numpy as np
import pytest

from interfaces.robot import JOINT_NAMES
from model.robot import joint_limits, load_urdf_text
from plant.sim.biped_sim import BipedSim, Fall, standing_pose
from plant.sim.config import SimConfig
from services.motion.cpg import CPG


@pytest.fixture(scope="module")
def sim():
    return BipedSim()


def run_cpg(sim, seconds, seed=0, footstep_x=None):
    cpg = CPG()
    sim.reset(seed, cpg.step(0.0))
    for _ in range(int(round(seconds / sim.config.control_dt))):
        fs = None if footstep_x is None else (footstep_x, 0.11 if cpg.support == "right" else -0.11, 0.0)
        sim.step(cpg.step(sim.config.control_dt, fs))
        if sim.fall() is not None:
            break
    return sim.fall()


def test_model(sim):
    assert sim.skel.getNumBodyNodes() == 13
    assert 6.0 <= sim.skel.getMass() <= 8.0
    assert [sim.skel.getDof(6 + i).getName() for i in range(12)] == list(JOINT_NAMES)
    sim.reset(0)
    assert 0.45 <= sim.ground_truth().com[2] <= 0.55
    lim = joint_limits()
    assert np.all(lim["lower"] < standing_pose()) and np.all(standing_pose() < lim["upper"])
    assert "l_ankle_roll" in load_urdf_text()


def test_stands_two_seconds(sim):
    sim.reset(3)
    h0 = sim.ground_truth().trunk_pos[2]
    for _ in range(200):
        sim.step(standing_pose())
    gt = sim.ground_truth()
    assert sim.fall() is None
    assert abs(gt.trunk_pos[2] - h0) < 0.01 and gt.left_contact and gt.right_contact
    assert np.all(np.abs(gt.trunk_rpy[:2]) < 0.05)


def test_open_loop_ten_seconds(sim):
    assert run_cpg(sim, 10.0, seed=1) is None
    assert sim.ground_truth().trunk_pos[2] > 0.38


def test_strong_push_falls(sim):
    sim.reset(0)
    for _ in range(50):
        sim.step(standing_pose())
    sim.push(np.array([60.0, 0.0, 0.0]), 0.1)  # 6 N s from behind
    for _ in range(300):
        sim.step(standing_pose())
        if sim.fall():
            break
    f = sim.fall()
    assert isinstance(f, Fall) and f.reason in ("tilt", "height")


def test_small_push_survives(sim):
    sim.reset(0)
    for _ in range(50):
        sim.step(standing_pose())
    sim.push(np.array([5.0, 0.0, 0.0]), 0.1)
    for _ in range(200):
        sim.step(standing_pose())
    assert sim.fall() is None


def test_same_seed_same_hash():
    hashes = []
    for seed in (7, 7, 8):
        s = BipedSim()
        run_cpg(s, 3.0, seed=seed)
        hashes.append(s.state_hash())
    assert hashes[0] == hashes[1] != hashes[2]
    reused = BipedSim()
    run_cpg(reused, 2.0, seed=3)
    run_cpg(reused, 3.0, seed=7)
    assert reused.state_hash() == hashes[0]  # reset() is bit-exact whatever ran before


def test_sense_and_ground_truth(sim):
    sim.reset(0)
    for _ in range(20):
        sim.step(standing_pose())
    r = sim.sense()
    assert r.joint_pos.shape == r.joint_vel.shape == (12,)
    assert abs(np.linalg.norm(r.imu_quat) - 1.0) < 1e-9 and r.imu_quat[0] > 0.99
    assert np.linalg.norm(r.imu_acc - [0.0, 0.0, 9.81]) < 0.5
    assert np.all(np.abs(r.imu_gyro) < 0.2)
    assert np.allclose(r.joint_pos, standing_pose(), atol=0.06)
    gt = sim.ground_truth()
    assert np.allclose(gt.left_foot[:3], [0.0, 0.055, 0.04], atol=0.01)
    assert np.allclose(gt.right_foot[:3], [0.0, -0.055, 0.04], atol=0.01)


def test_rpy_convention(sim):
    """Lean left (roll +) and forward (pitch +) as in interfaces.robot."""
    sim.reset(0)
    q = sim.skel.getPositions()
    q[:3] = [-0.1, 0.2, 0.0]  # rotation vector: -0.1 about x (lean left), 0.2 about y (lean forward)
    sim.skel.setPositions(q)
    roll, pitch, _ = sim.ground_truth().trunk_rpy
    assert roll == pytest.approx(0.1, abs=0.01) and pitch == pytest.approx(0.2, abs=0.01)


def test_numerical_trouble_is_a_fall():
    s = BipedSim(SimConfig(max_speed=50.0))
    v = s.skel.getVelocities()
    v[0] = np.nan
    s.skel.setVelocities(v)
    s.step(standing_pose())
    s.step(standing_pose())
    assert s.fall().reason == "numerical"
    assert s.tick == 2


def test_imu_quaternion_matches_orientation():
    from scipy.spatial.transform import Rotation

    s = BipedSim(SimConfig(orientation_noise=0.0))
    q = s.skel.getPositions()
    q[:3] = [0.3, -0.2, 1.0]
    s.skel.setPositions(q)
    x, y, z, w = Rotation.from_rotvec([0.3, -0.2, 1.0]).as_quat()
    assert np.allclose(s.sense().imu_quat, np.sign(w) * np.array([w, x, y, z]), atol=1e-9)


def test_a_fallen_robot_lies_still_until_reset():
    from interfaces import Push
    from plant.sim.service import SimPlant
    plant = SimPlant(SimConfig(), 0)
    plant.request_push(Push(tick=20, t=0.2, push_id=1, impulse=6.0, direction=[1.0, 0.0], duration=0.1))
    fall = next(e for _ in range(400) if (e := plant.advance(standing_pose())) is not None)
    lying = plant.ground_truth()
    for _ in range(300):
        assert plant.advance(standing_pose()) is None  # a fall is reported once per episode
    still = plant.ground_truth()
    assert fall.reason in ("tilt", "height") and still.tick == lying.tick + 300
    assert still.com == lying.com and still.com_vel == [0.0, 0.0, 0.0]
    plant.request_reset(1)
    plant.advance(standing_pose())
    assert plant.episode == 1 and plant.ground_truth().com[2] > 0.4


def test_a_trunk_mass_and_com_offset_make_a_plant_unlike_the_model():
    import msgspec

    nominal = BipedSim()
    heavy = BipedSim(SimConfig(trunk_mass_offset=1.0, trunk_com_offset=0.02))
    assert heavy.skel.getMass() == pytest.approx(nominal.skel.getMass() + 1.0)
    # standing in the same pose: the whole-body CoM is the nominal one with 1 kg more, 0.02 m further forward,
    # at the trunk's CoM
    trunk_x, m0 = nominal.trunk.getCOM()[0], nominal.skel.getMass()
    expected = (m0 * nominal.skel.getCOM()[0] + 1.0 * trunk_x + 5.2 * 0.02) / (m0 + 1.0)
    assert heavy.skel.getCOM()[0] == pytest.approx(expected, abs=1e-9)
    with pytest.raises(msgspec.ValidationError, match="trunk_mass_offset"):
        msgspec.convert({"trunk_mass_offset": 50.0}, SimConfig)
