"""Estimator core: FK geometry, static standing, support exchanges while walking, accuracy vs ground truth."""

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from bench.estimation import trial, truth_in_support_frame
from model.robot import load_urdf_text
from plant.sim.biped_sim import BipedSim, standing_pose
from model.robot import sole_geometry
from services.estimation.estimator import Estimator, EstimatorParams
from services.motion.cpg import CPG, CPGParams

UPRIGHT = dict(imu_quat=np.array([1.0, 0.0, 0.0, 0.0]), imu_gyro=np.zeros(3), imu_acc=np.array([0.0, 0.0, 9.81]))
DT = 0.01


def urdf_zero_pose() -> tuple[float, dict[str, np.ndarray]]:
    """CoM (trunk frame) and link origins at zero joint angles, from the URDF text alone (all rpy = 0)."""
    root = ET.fromstring(load_urdf_text())
    xyz = lambda e: np.array([float(v) for v in e.get("xyz").split()])  # noqa: E731
    origin = {"trunk": np.zeros(3)}
    joints = {j.find("child").get("link"): j for j in root.iter("joint")}
    for link in root.iter("link"):  # URDF lists parents before children here
        name = link.get("name")
        if name in joints:
            j = joints[name]
            origin[name] = origin[j.find("parent").get("link")] + xyz(j.find("origin"))
    mass = com = 0.0
    for link in root.iter("link"):
        inertial = link.find("inertial")
        m = float(inertial.find("mass").get("value"))
        mass += m
        com = com + m * (origin[link.get("name")] + xyz(inertial.find("origin")))
    return com / mass, origin


def test_fk_zero_pose_matches_urdf():
    com_t, origin = urdf_zero_pose()
    centre, _ = sole_geometry()
    est = Estimator()
    e = est.update(np.zeros(12), dt=DT, **UPRIGHT)
    sole_left = origin["l_foot"] + centre
    sole_right = origin["r_foot"] + centre * [1, -1, 1]
    assert e.support == "left"
    np.testing.assert_allclose(e.com, com_t - sole_left, atol=1e-9)
    np.testing.assert_allclose(e.swing_foot, sole_right - sole_left, atol=1e-9)
    assert e.com[2] == pytest.approx(0.4 + 0.04 + com_t[2], abs=1e-9)  # legs 2 x 0.2 m, sole 0.04 below the ankle
    assert e.swing_foot[1] == pytest.approx(-0.15, abs=1e-9)  # hip width 0.11 + 2 x 0.02 outward
    assert (e.pitch, e.roll, e.pitch_rate, e.roll_rate) == (0.0, 0.0, 0.0, 0.0)


def test_attitude_sign_conventions():
    """Lean forward = +pitch; lean left (negative right-handed x rotation) = +roll; rates follow."""
    a = 0.1
    for axis, field in ((np.array([0.0, 1.0, 0.0]), "pitch"), (np.array([-1.0, 0.0, 0.0]), "roll")):
        est = Estimator()
        q = np.concatenate([[np.cos(a / 2)], np.sin(a / 2) * axis])
        e = est.update(standing_pose(), q, 0.5 * axis, np.zeros(3), DT)
        assert getattr(e, field) == pytest.approx(a, abs=1e-9)
        assert getattr(e, field + "_rate") == pytest.approx(0.5, abs=0.01)


@pytest.fixture(scope="module")
def sim():
    return BipedSim()


@pytest.mark.parametrize("source", ["quaternion", "accelerometer"])
def test_static_standing(sim, source):
    sim.reset(2)
    est = Estimator(EstimatorParams(attitude_source=source))
    supports, heights, vel_err = set(), [], []
    for k in range(400):
        sim.step(standing_pose())
        s = sim.sense()
        e = est.update(s.joint_pos, s.imu_quat, s.imu_gyro, s.imu_acc, DT)
        supports.add(e.support)
        heights.append(e.swing_foot[2])
        if k >= 300:
            vel_err.append(e.com_vel - truth_in_support_frame(sim.ground_truth(), e.support)[1])
    gt = sim.ground_truth()
    assert np.rad2deg(abs(e.pitch - gt.trunk_rpy[1])) < 0.3
    assert np.rad2deg(abs(e.roll - gt.trunk_rpy[0])) < 0.3
    assert supports == {"left"} and e.step_index == 0  # no chattering
    assert np.std(heights) < 0.001
    half = 0.5 * e.swing_foot[1]  # CoM midway between the soles, over the feet
    assert abs(e.com[0]) < 0.02 and e.com[1] == pytest.approx(half, abs=0.01)
    assert e.com[2] == pytest.approx(gt.com[2], abs=0.005)
    # still settling slowly: compare with truth; tilt errors of the accelerometer mode leak gravity into v
    assert np.sqrt(np.mean(np.square(vel_err))) < (0.02 if source == "quaternion" else 0.05)


def test_walking_exchanges_and_step_sizes(sim):
    cpg_params = CPGParams()
    cpg, est = CPG(cpg_params), Estimator()
    sim.reset(4, cpg.step(0.0))
    settle = cpg_params.stand_time + cpg_params.ramp_time
    events, cpg_steps = [], 0
    for _ in range(800):
        before = cpg.step_index
        sim.step(cpg.step(DT))
        s = sim.sense()
        e = est.update(s.joint_pos, s.imu_quat, s.imu_gyro, s.imu_acc, DT, commanded_step=(0.0, 0.11, 0.0))
        assert sim.fall() is None
        if sim.time > settle:
            cpg_steps += cpg.step_index - before
            if e.step is not None:
                events.append(e.step)
                assert e.time_in_step == 0.0 and e.support == e.step.new_support
    assert abs(len(events) - cpg_steps) <= 1 and len(events) >= 5
    assert [ev.step_index for ev in events] == list(range(events[0].step_index, events[0].step_index + len(events)))
    for prev, ev in zip(events, events[1:]):
        assert ev.new_support != prev.new_support
        assert ev.duration == pytest.approx(1.0 / cpg_params.step_freq, abs=0.05)
        side = 1.0 if ev.new_support == "left" else -1.0
        assert side * ev.step_size[1] == pytest.approx(cpg_params.hip_width, abs=0.015)
        assert abs(ev.step_size[0]) < 0.02 and abs(ev.step_size[2]) < 0.05
        np.testing.assert_array_equal(ev.commanded, [0.0, 0.11, 0.0])
        assert side * ev.com[1] < 0.0  # the CoM is still on the old support side, i.e. inward of the new foot


def test_accuracy_10s_trial():
    r = trial(10.0, seed=1, pushes=[(1.0, 8.0)])
    assert not r["fell"]
    assert r["rmse_pitch_deg"] <= 1.0 and r["rmse_roll_deg"] <= 1.0
    assert r["rmse_com_m"] <= 0.015
    assert r["rmse_com_vel_m_s"] <= 0.05
    assert r["step_size_err_rms_m"] <= 0.01
    assert r["support_agreement"] >= 0.9
    assert abs(r["steps"] - r["cpg_steps"]) <= 1


def test_reset_and_bad_input():
    est = Estimator(EstimatorParams(initial_support="right"))
    assert est.update(np.zeros(12), dt=DT, **UPRIGHT).support == "right"
    est.reset()
    assert est.update(np.zeros(12), dt=DT, **UPRIGHT).step_index == 0
    with pytest.raises(ValueError):
        est.update(np.zeros(11), dt=DT, **UPRIGHT)
    with pytest.raises(ValueError):
        Estimator(EstimatorParams(attitude_source="magnetometer"))


def test_step_sizes_are_measured_where_the_feet_stood():
    """Closed loop (analytic, in place): S_E matches the ground-truth step from where the old support foot
    stood to where the new one landed; by the exchange tick the old foot has begun its swing, so the truth
    taken at that tick is shorter by millimetres, which S_E must not be."""
    from orchestrator import gait_metrics
    from orchestrator.inproc import InProcessStack

    stack = InProcessStack("analytic")
    first = stack.reset(3)
    truth, events = [first], {}
    for tick in stack.run():
        truth.append(tick.truth)
        if tick.step is not None:
            events[len(truth) - 1] = tick.step
        if tick.fall is not None or len(truth) > 1500:
            break
    assert tick.fall is None
    feet = gait_metrics.feet(truth)
    yaws = [np.array([getattr(g, f) for g in truth]) for f in ("left_yaw", "right_yaw")]
    steps = gait_metrics.steps_of(truth)
    forward = lambda v, yaw: np.cos(yaw) * v[0] + np.sin(yaw) * v[1]  # noqa: E731  (old foot's heading)
    measured, stood, at_exchange = [], [], []
    for i, length, support, lift_off in zip(steps.index, steps.length, steps.support, steps.lift_off):
        near = [k for k in events if abs(k - i) <= 10 and k > 600]  # after the start-up ramp
        if len(near) == 1 and events[near[0]].new_support == ("left", "right")[support]:
            k, new, old, yaw = near[0], feet[support], feet[1 - support], yaws[1 - support]
            measured.append(events[k].step_size[0])
            stood.append(forward(length, yaw[lift_off]))
            at_exchange.append(forward(new[k, :2] - old[k, :2], yaw[k]))
    measured, stood, at_exchange = map(np.array, (measured, stood, at_exchange))
    assert len(measured) >= 25
    assert np.sqrt(np.mean((measured - stood) ** 2)) < 0.0015
    assert np.mean(stood - at_exchange) > 0.002  # the swing start the estimator must leave out
