"""CPG core and abstract-leg mapping (checked against DART forward kinematics of the URDF)."""

import dartpy as dart
import numpy as np
import pytest

from model.robot import joint_limits, load_urdf_text
from plant.sim.biped_sim import standing_pose
from services.motion.cpg import CPG, CPGParams
from services.motion.leg_ik import ankle_from_leg, joints_from_leg, leg_from_ankle, leg_from_joints

HIP_Y = 0.055
DT = 0.01


@pytest.fixture(scope="module")
def skel():
    return dart.utils.DartLoader().parseSkeletonString(load_urdf_text(), dart.common.Uri(""))


def rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def random_legs(n, rng):
    lo = np.array([0.02, -0.3, -0.5, -0.5, -0.2, -0.3])
    hi = np.array([0.4, 0.3, 0.5, 0.5, 0.2, 0.3])
    return rng.uniform(lo, hi, size=(n, 6))


def test_mapping_matches_dart_fk(skel):
    rng = np.random.default_rng(0)
    for leg in random_legs(50, rng):
        for side, name in ((0, "l"), (1, "r")):
            q = np.zeros(18)
            q[6 + 6 * side : 12 + 6 * side] = joints_from_leg(leg)
            skel.setPositions(q)
            trunk = skel.getBodyNode("trunk").getWorldTransform()
            foot = skel.getBodyNode(f"{name}_foot").getWorldTransform()
            hip = np.array([0.0, HIP_Y if side == 0 else -HIP_Y, 0.0])
            ankle = trunk.rotation().T @ (foot.translation() - trunk.translation()) - hip
            assert np.allclose(ankle, ankle_from_leg(leg), atol=1e-9)
            rho, psi, f_roll, f_pitch = leg[1], leg[3], leg[4], leg[5]
            expected = rz(psi) @ rx(rho) @ ry(f_pitch) @ rx(f_roll - rho)
            assert np.allclose(trunk.rotation().T @ foot.rotation(), expected, atol=1e-9)


def test_inverses():
    rng = np.random.default_rng(1)
    for leg in random_legs(50, rng):
        assert np.allclose(leg_from_joints(joints_from_leg(leg)), leg, atol=1e-12)
        back = leg_from_ankle(ankle_from_leg(leg), leg[3])
        assert np.allclose(back[:4], leg[:4], atol=1e-12)


def test_knee_formula():
    assert joints_from_leg(np.array([0.04, 0, 0, 0, 0, 0]))[3] == pytest.approx(2 * np.arccos(0.96))


def test_starts_standing_and_ramps():
    cpg = CPG()
    assert np.allclose(cpg.step(0.0), standing_pose(CPGParams().extension))
    for _ in range(99):
        q = cpg.step(DT)
    assert cpg.phase == 0.0 and cpg.lean() == pytest.approx((cpg.params.lean_pitch, 0.0), abs=1e-4)
    assert np.allclose(q, CPG(CPGParams(stand_time=0.0)).step(0.0), atol=1e-4)
    assert cpg.gain() == 0.0
    for _ in range(600):
        cpg.step(DT)
    assert cpg.gain() == 1.0


def feet_in_heading_frame(q, lean_pitch):
    """Ankle positions (x, y) and yaw of both legs in the upright heading frame from the joint targets."""
    out = []
    for side in (0, 1):
        leg = leg_from_joints(q[6 * side : 6 * side + 6])
        p = ry(lean_pitch) @ (ankle_from_leg(leg) + [0.0, HIP_Y if side == 0 else -HIP_Y, 0.0])
        out.append(np.array([p[0], p[1], leg[3]]))
    return out


@pytest.mark.parametrize("step", [(0.0, 0.11, 0.0), (0.04, 0.11, 0.0), (-0.03, 0.14, 0.0), (0.0, 0.11, 0.2)])
def test_touchdown_matches_footstep(step):
    """At each support exchange the new support foot sits at the commanded footstep from the old one."""
    cpg = CPG(CPGParams(sway=0.0))
    lean = cpg.params.lean_pitch
    last, checked = 0, 0
    for _ in range(1200):
        fs = (step[0], step[1] if cpg.support == "right" else -step[1], step[2] if cpg.support == "right" else -step[2])
        q = cpg.step(DT, fs)
        if cpg.step_index != last:
            last = cpg.step_index
            if cpg.time > 6.0:
                left, right = feet_in_heading_frame(q, lean)
                new, old = (left, right) if cpg.support == "left" else (right, left)
                sign = 1.0 if cpg.support == "left" else -1.0
                expected = np.array([step[0], sign * step[1], sign * step[2]])
                assert np.allclose(new - old, expected, atol=2e-3)
                checked += 1
    assert checked >= 10


def test_phase_support_and_frequency():
    p = CPGParams()
    cpg = CPG(p)
    supports = []
    for _ in range(1000):
        cpg.step(DT)
        assert 0.0 <= cpg.phase < 2 * np.pi
        supports.append(cpg.support)
    assert cpg.step_index == pytest.approx((10.0 - p.stand_time) * p.step_freq, abs=1)
    changes = sum(a != b for a, b in zip(supports, supports[1:]))
    assert changes == cpg.step_index


def test_time_remaining_sets_step_end():
    cpg = CPG()
    for _ in range(600):
        cpg.step(DT)
    idx = cpg.step_index
    while cpg.step_index == idx:
        cpg.step(DT)
    idx, t0 = cpg.step_index, cpg.time
    while cpg.step_index == idx:
        cpg.step(DT, None, time_remaining=0.4 - (cpg.time - t0))
    assert cpg.time - t0 == pytest.approx(0.4, abs=DT + 1e-9)


def test_smooth_under_changing_commands_and_limits():
    """Footstep and timing jump every few ticks; joint targets never jump."""
    rng = np.random.default_rng(2)
    cpg = CPG()
    lim = joint_limits()
    q_prev = cpg.step(0.0)
    fs, tr = None, None
    max_delta = 0.0
    for k in range(1500):
        if k % 7 == 0:
            fs = (rng.uniform(-0.08, 0.08), rng.uniform(0.09, 0.2) * (1 if cpg.support == "right" else -1), rng.uniform(-0.3, 0.3))
            tr = rng.choice([None, rng.uniform(0.1, 0.6)])
        q = cpg.step(DT, fs, tr)
        assert np.all(q >= lim["lower"]) and np.all(q <= lim["upper"])
        max_delta = max(max_delta, float(np.abs(q - q_prev).max()))
        q_prev = q
    assert max_delta < 0.1  # rad per 10 ms tick (nominal gait: 0.05)


def test_lift_gives_clearance():
    """Kinematic swing-foot lift of the swing leg after the ramp is >= 2.5 cm."""
    cpg = CPG()
    heights = []
    for _ in range(800):
        q = cpg.step(DT)
        if cpg.time > 6.0:
            left, right = (ankle_from_leg(leg_from_joints(q[s : s + 6]))[2] for s in (0, 6))
            heights.append(abs(left - right))
    assert max(heights) > 0.025


def _world_ankle_and_sole(q, side, pitch):
    """Ankle position and foot rotation of one leg in the world for a trunk pitched by ``pitch`` (rad)."""
    leg = leg_from_joints(q[6 * side : 6 * side + 6])
    hip = [0.0, HIP_Y if side == 0 else -HIP_Y, 0.0]
    rho, psi, f_roll, f_pitch = leg[1], leg[3], leg[4], leg[5]
    foot = rz(psi) @ rx(rho) @ ry(f_pitch) @ rx(f_roll - rho)
    return ry(pitch) @ (ankle_from_leg(leg) + hip), ry(pitch) @ foot


def test_tilt_compensation_keeps_swing_foot_in_world_frame():
    """A trunk tipped forward by 0.2 rad mid-swing: the swing foot keeps its world position and stays
    flat; the support leg does not change; without an attitude (open loop) nothing changes."""
    params = CPGParams(sway=0.0, tilt_deadband=0.0, tilt_reference_tau=1e6)
    calm, tipped, blind = CPG(params), CPG(params), CPG(params)
    lean = params.lean_pitch
    while calm.time < 7.0 or not 0.4 < (calm.phase % np.pi) / np.pi < 0.6:
        q_calm = calm.step(DT, attitude=(lean, 0.0))
        tilt = 0.2 if calm.time > 7.0 else 0.0
        q_tipped = tipped.step(DT, attitude=(lean + tilt, 0.0))
        q_blind = blind.step(DT)
    sw = 1 if calm.support == "left" else 0
    ankle_calm, foot_calm = _world_ankle_and_sole(q_calm, sw, lean)
    ankle_tipped, foot_tipped = _world_ankle_and_sole(q_tipped, sw, lean + 0.2)
    assert np.allclose(ankle_tipped, ankle_calm, atol=1e-6)
    assert np.allclose(foot_tipped, foot_calm, atol=1e-6)
    sup = 1 - sw
    assert np.allclose(q_tipped[6 * sup : 6 * sup + 6], q_calm[6 * sup : 6 * sup + 6])
    assert np.allclose(q_blind, q_calm)
    assert tipped.tilt[sw, 0] == pytest.approx(0.2)


def test_tilt_compensation_fades_on_the_support_leg():
    params = CPGParams(tilt_deadband=0.0, tilt_reference_tau=1e6)
    cpg = CPG(params)
    while cpg.time < 7.0 or not 0.4 < (cpg.phase % np.pi) / np.pi < 0.6:
        cpg.step(DT, attitude=(params.lean_pitch + (0.1 if cpg.time > 7.0 else 0.0), 0.0))
    sw, idx = (1 if cpg.support == "left" else 0), cpg.step_index
    while cpg.step_index == idx:
        cpg.step(DT, attitude=(params.lean_pitch + 0.1, 0.0))
    assert cpg.tilt[sw, 0] == pytest.approx(0.1)  # held through touchdown
    for _ in range(15):
        cpg.step(DT, attitude=(params.lean_pitch + 0.1, 0.0))
    assert abs(cpg.tilt[sw, 0]) < 0.1 * np.exp(-0.15 / params.tilt_fade) * 1.01


def test_plan_of_the_old_support_is_ignored_unless_it_carries_urgency():
    from interfaces import FootstepPlan, WalkCommand
    from services.motion.modes import footstep_and_timing

    cmd = WalkCommand(tick=0, t=0.0, mode="analytic", step_size=[0.02, 0.0, 0.0])
    stale = FootstepPlan(tick=0, t=0.0, support="left", footstep=[0.25, -0.11, 0.0], time_remaining=0.0)  # CPG on the right already
    step, timing = footstep_and_timing(cmd, "right", 0.4, 0.11, stale)
    assert step == (0.02, 0.11, 0.0) and timing is None  # S~ at the nominal rate
    step, timing = footstep_and_timing(cmd, "right", 0.4, 0.11, stale, carry_urgency=True)
    assert step == (0.02, 0.11, 0.0) and timing == 0.0  # the new step starts at once
    calm = FootstepPlan(tick=0, t=0.0, support="left", footstep=[0.0, -0.11, 0.0], time_remaining=0.1)
    assert footstep_and_timing(cmd, "right", 0.4, 0.11, calm, carry_urgency=True)[1] is None
    fresh = FootstepPlan(tick=0, t=0.0, support="right", footstep=[0.1, 0.11, 0.0], time_remaining=0.2)
    assert footstep_and_timing(cmd, "right", 0.4, 0.11, fresh, carry_urgency=True) == ((0.1, 0.11, 0.0), 0.2)


@pytest.mark.parametrize("mode, compensates", [("open_loop", False), ("analytic", True), ("learned", True),
                                               ("learned_only", True)])
def test_every_mode_with_a_balance_controller_compensates_the_trunk_tilt(mode, compensates):
    """The motion node feeds the measured attitude to the CPG's tilt compensation in every mode that runs the
    estimator, and waits for it in lockstep there; open_loop ignores it."""
    from interfaces import SensorFrame, StateEstimate, WalkCommand
    from services.motion.modes import mode_inputs
    from services.motion.service import MotionNode

    def estimate(k: int, pitch: float) -> StateEstimate:
        return StateEstimate(tick=k, t=k * DT, pitch=pitch, roll=0.0, pitch_rate=0.0, roll_rate=0.0, support="left",
                             com=[0.0, 0.0, 0.45], com_vel=[0.0] * 3, swing_foot=[0.0, -0.11, 0.0], time_in_step=0.0,
                             step_index=0, episode=1)

    cmd = WalkCommand(tick=0, t=0.0, mode=mode)
    upright, tipped = MotionNode(), MotionNode()
    differs = False
    for k in range(1, 760):
        frame = SensorFrame(tick=k, t=k * DT, joint_pos=[0.0] * 12, joint_vel=[0.0] * 12,
                            imu_quat=[1.0, 0.0, 0.0, 0.0], imu_gyro=[0.0] * 3, imu_acc=[0.0, 0.0, 9.81], episode=1)
        tip = 0.2 if k > 700 else 0.0  # rad, tipped forward after the start-up ramp, as by a push
        a = upright.tick(frame, cmd, state=estimate(k, 0.05)).positions
        b = tipped.tick(frame, cmd, state=estimate(k, 0.05 + tip)).positions
        differs = differs or a != b
    assert differs == compensates
    assert ("state" in mode_inputs(mode)) == compensates
