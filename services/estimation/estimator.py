"""State estimator: trunk attitude, tilted whole-body pose, support foot, CoM state, step events.

Pure core: numpy in, numpy out, no I/O. ``Estimator.update`` takes one tick of
sensor readings and returns an ``Estimate`` with exactly the fields of
``interfaces.estimation.StateEstimate`` plus ``step`` (a ``StepEnd`` with the
fields of ``StepEvent`` on the tick of a support exchange, else None). Only the
robot's own sensors are used, never ground truth.

Inputs (one control tick)
=========================
==============  =====  ======  ==================================================
argument        shape  unit    meaning
==============  =====  ======  ==================================================
joint_pos       12     rad     encoder angles, JOINT_NAMES order
imu_quat        4      1       (w, x, y, z) trunk -> world orientation of the IMU
imu_gyro        3      rad/s   trunk angular velocity, trunk frame
imu_acc         3      m/s^2   specific force R^T (a - g), trunk frame, at the
                               trunk origin (CoM velocity; attitude with
                               ``attitude_source = "accelerometer"``)
dt              -      s       time since the previous update
commanded_step  3      m, rad  commanded step size S~ (x, y, yaw); the value
                               given with the exchange tick goes into StepEnd
==============  =====  ======  ==================================================

Pipeline (top to bottom in ``update``)
======================================
==================  ===========================================================
stage               method
==================  ===========================================================
attitude            nonlinear complementary filter on SO(3) (Mahony, Hamel,
                    Pflimlin, IEEE TAC 2008): R <- R exp(gyro dt), then
                    R <- R exp(a log(R^T R_imu)), a = dt / (attitude_tau + dt).
                    The gyro carries the fast motion, the IMU's own (noisy,
                    drift-free) orientation the low frequencies. With
                    ``attitude_source = "accelerometer"`` (an IMU without an
                    orientation output) the correction instead turns the
                    estimated "up" R^T e_z toward the measured specific force
                    direction with a = dt / (acc_tau + dt); yaw then drifts,
                    which nothing downstream uses.
angles, rates       pitch, roll = Z-Y-X Euler angles of R (interfaces.robot:
                    roll = minus the right-handed x angle); rates = Z-Y-X
                    Euler-angle rates from the gyro (same sign convention)
forward kinematics  kinematics-only DART skeleton of the URDF, trunk at the
                    origin: whole-body CoM (all 13 link masses) and both foot
                    frames (ankle points) in the trunk frame
tilted pose         rotated by the yaw-free part of R (Rz(-yaw) R), so z is
                    world-vertical; the support foot's sole centre is the
                    origin, its heading the x axis ("support frame": support
                    foot pinned flat to the floor, interfaces.estimation)
support exchange    the swing foot becomes the support foot when its lowest
                    sole corner is ``exchange_height`` below the support foot's
                    and the support has lasted ``min_step_time`` (hysteresis)
CoM velocity        v_com = v_trunk + v_rel. v_trunk (trunk origin = IMU point):
                    complementary velocity filter (Higgins, IEEE TAES 1975),
                    v <- v + a dt with the world acceleration a = R f + g from
                    the accelerometer, then v <- v + b (v_fd - v), b = dt /
                    (trunk_vel_tau + dt), v_fd = finite difference of the
                    trunk origin relative to the currently lower foot (the
                    loaded one, also while the old support foot lifts before
                    the exchange is declared). v_rel: finite difference of
                    the CoM relative to the trunk origin (only the legs and
                    the attitude move it), low-passed (``rel_vel_tau``). All
                    in the support frame; at an exchange both are rotated by
                    the heading change, so the frame jump never appears as a
                    velocity
step event          S_E = new support foot frame (ankle point, on the floor)
                    relative to the old one in the old support frame (x, y m,
                    yaw rad; the CPG's footstep convention, in place
                    ~ (0, +-hip width, 0)), the median over the step's double
                    support (the ticks after the swing foot rose where both
                    soles are within ``level_band``): by the exchange the old
                    foot has lifted and begun its swing, and measured then
                    the step would come out short by that start (4-7 mm in
                    place under the analytic controller); the exchange tick's
                    value if the step had no double support. theta_E =
                    attitude at the exchange
==================  ===========================================================

Parameters (``EstimatorParams``)
===============================
================  ============  ===============================================
parameter         default       meaning
================  ============  ===============================================
attitude_source   "quaternion"  "quaternion" (IMU orientation + gyro) or
                                "accelerometer" (gravity direction + gyro)
attitude_tau      0.1 s         filter time constant toward the IMU quaternion
acc_tau           1.0 s         time constant toward the accelerometer's gravity
                                direction (walking accelerations are ~1 m/s^2:
                                keep it long)
exchange_height   0.003 m       swing foot must be this much lower than the
                                support foot to take over (relative foot height
                                noise is ~0.3 mm)
min_step_time     0.15 s        minimum time between two support exchanges
level_band        0.0015 m      both soles this level: double support (S_E)
trunk_vel_tau     0.2 s         crossover of the trunk velocity filter: below
                                1 / (2 pi tau) kinematics, above accelerometer
rel_vel_tau       0.02 s        low-pass of the CoM-relative-to-trunk velocity
initial_support   "left"        support foot after ``reset`` (the CPG starts
                                on the left foot)
================  ============  ===============================================

Outputs (``Estimate``; ``StepEnd`` as interfaces.estimation.StepEvent)
=====================================================================
========================  =====  ====================================================
field                     unit   meaning
========================  =====  ====================================================
pitch, roll               rad    trunk attitude (+ = lean forward / left)
pitch_rate, roll_rate     rad/s  their rates
support                   -      "left" / "right"
com, com_vel              m, m/s CoM in the support frame (3,)
swing_foot                m      swing sole centre in the support frame (3,)
time_in_step, step_index  s, -   since the last exchange / exchanges since reset
step                      -      StepEnd on the exchange tick, else None
========================  =====  ====================================================

``update`` costs ~0.1 ms of CPU on an idle core (FK ~30 us of it), 0.2-0.3 ms
inside the simulation loop on a loaded 2-core machine.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import dartpy as dart
import numpy as np

from interfaces.params import Params
from interfaces.robot import N_JOINTS
from model.robot import load_urdf_text, sole_geometry

SIDES = ("left", "right")
N_ROOT = 6  # floating-base dofs of the loaded skeleton
FOOT_LINKS = ("l_foot", "r_foot")
GRAVITY = np.array([0.0, 0.0, -9.81])  # m/s^2, world
EYE3 = np.eye(3)


class EstimatorParams(Params):
    """Estimator parameters (SI units); see the module docstring."""

    attitude_source: Literal["quaternion", "accelerometer"] = "quaternion"
    attitude_tau: float = 0.1
    acc_tau: float = 1.0
    exchange_height: float = 0.003
    min_step_time: float = 0.15
    level_band: float = 0.0015
    trunk_vel_tau: float = 0.2
    rel_vel_tau: float = 0.02
    initial_support: Literal["left", "right"] = "left"


@dataclass(frozen=True)
class StepEnd:
    """A support exchange (fields of interfaces.estimation.StepEvent; m, rad, s)."""

    step_index: int
    new_support: str
    theta_pitch_e: float
    theta_roll_e: float
    theta_rate_pitch_e: float
    theta_rate_roll_e: float
    step_size: np.ndarray
    duration: float
    commanded: np.ndarray
    com: np.ndarray
    com_vel: np.ndarray


@dataclass(frozen=True)
class Estimate:
    """One tick's state (fields of interfaces.estimation.StateEstimate; support frame, m, m/s, rad, rad/s, s)."""

    pitch: float
    roll: float
    pitch_rate: float
    roll_rate: float
    support: str
    com: np.ndarray
    com_vel: np.ndarray
    swing_foot: np.ndarray
    time_in_step: float
    step_index: int
    step: StepEnd | None = None


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a (w, x, y, z) quaternion (normalized here)."""
    w, x, y, z = q / math.sqrt(float(q @ q))
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def _exp(w0: float, w1: float, w2: float) -> np.ndarray:
    """Rotation matrix of the rotation vector (w0, w1, w2) (rad), Rodrigues' formula."""
    th2 = w0 * w0 + w1 * w1 + w2 * w2
    if th2 < 1e-18:
        a, b = 1.0, 0.5
    else:
        th = math.sqrt(th2)
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    K = np.array([[0.0, -w2, w1], [w2, 0.0, -w0], [-w1, w0, 0.0]])
    return EYE3 + a * K + b * (K @ K)


def _log(E: np.ndarray) -> tuple[float, float, float]:
    """Rotation vector (rad) of a rotation matrix with angle < pi."""
    c = min(max(0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0), -1.0), 1.0)
    th = math.acos(c)
    k = 0.5 if th < 1e-6 else 0.5 * th / math.sin(th)
    return k * (E[2, 1] - E[1, 2]), k * (E[0, 2] - E[2, 0]), k * (E[1, 0] - E[0, 1])


def _rz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class Estimator:
    """Attitude filter + tilted FK + support detection + CoM filter; see the module docstring."""

    def __init__(self, params: EstimatorParams = EstimatorParams()):
        if params.attitude_source not in ("quaternion", "accelerometer"):
            raise ValueError(f"attitude_source must be 'quaternion' or 'accelerometer', not {params.attitude_source!r}")
        if params.initial_support not in SIDES:
            raise ValueError(f"initial_support must be one of {SIDES}, not {params.initial_support!r}")
        self.params = params
        self._skel = dart.utils.DartLoader().parseSkeletonString(load_urdf_text(), dart.common.Uri(""))
        self._feet = tuple(self._skel.getBodyNode(n) for n in FOOT_LINKS)
        self._q = np.zeros(self._skel.getNumDofs())
        centre, corners = sole_geometry()
        mirror = np.array([1.0, -1.0, 1.0])
        self._sole = (centre, centre * mirror)
        self._corners = (corners, corners * mirror)
        self.reset()

    def reset(self) -> None:
        """Forget all state: attitude re-initialized from the next IMU reading, step count 0."""
        self._R: np.ndarray | None = None
        self._support = 0 if self.params.initial_support == "left" else 1
        self._prev = None  # previous tick: trunk origin in each foot's support frame, CoM in the yaw-free frame
        self._trunk_vel = np.zeros(3)  # trunk-origin velocity, support frame (m/s)
        self._rel_vel = np.zeros(3)  # CoM velocity relative to the trunk origin, support frame (m/s)
        self._time_in_step = 0.0
        self._step_index = 0
        self._swung = False  # the swing foot has risen above level_band in this step
        self._double_support: list[tuple[float, float, float]] = []  # new-minus-old foot (x, y, yaw), level ticks

    # ------------------------------------------------------------------ stages
    def _attitude(self, imu_quat, imu_gyro, imu_acc, dt: float) -> np.ndarray:
        """Complementary filter on SO(3); returns the trunk -> world rotation estimate."""
        p = self.params
        if self._R is None:
            self._R = _quat_matrix(np.asarray(imu_quat, dtype=float))
            if p.attitude_source == "accelerometer":
                self._R = self._gravity_aligned(self._R, np.asarray(imu_acc, dtype=float))
            return self._R
        g0, g1, g2 = (float(v) for v in imu_gyro)
        R = self._R @ _exp(g0 * dt, g1 * dt, g2 * dt)
        if p.attitude_source == "quaternion":
            a = dt / (p.attitude_tau + dt)
            e0, e1, e2 = _log(R.T @ _quat_matrix(np.asarray(imu_quat, dtype=float)))
            R = R @ _exp(a * e0, a * e1, a * e2)
        else:
            f = np.asarray(imu_acc, dtype=float)
            n = math.sqrt(float(f @ f))
            if n > 1e-6:
                a = dt / (p.acc_tau + dt) / n
                m0, m1, m2 = f
                u0, u1, u2 = R[2]  # estimated "up" in the trunk frame
                R = R @ _exp(a * (m1 * u2 - m2 * u1), a * (m2 * u0 - m0 * u2), a * (m0 * u1 - m1 * u0))
        self._R = R
        return R

    @staticmethod
    def _gravity_aligned(R: np.ndarray, f: np.ndarray) -> np.ndarray:
        """R with its tilt replaced by the one the specific force f (trunk frame) implies, keeping R's heading."""
        up = f / np.linalg.norm(f)
        roll_rh = math.atan2(up[1], up[2])
        pitch = math.atan2(-up[0], math.hypot(up[1], up[2]))
        yaw = math.atan2(R[1, 0], R[0, 0])
        cr, sr, cp, sp = math.cos(roll_rh), math.sin(roll_rh), math.cos(pitch), math.sin(pitch)
        return _rz(yaw) @ np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]]) @ np.array(
            [[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])

    def _pose(self, joint_pos: np.ndarray, Rt: np.ndarray):
        """Tilted FK: CoM, per foot (frame origin, rotation, sole centre, lowest sole-corner z), all in the yaw-free frame."""
        self._q[N_ROOT:] = joint_pos
        self._skel.setPositions(self._q)
        com = Rt @ self._skel.getCOM()
        feet = []
        for body, sole, corners in zip(self._feet, self._sole, self._corners):
            T = body.getWorldTransform()
            Rf = Rt @ T.rotation()
            pf = Rt @ T.translation()
            feet.append((pf, Rf, pf + Rf @ sole, pf[2] + float((corners @ Rf[2]).min())))
        return com, feet

    # ------------------------------------------------------------------ tick
    def update(self, joint_pos, imu_quat, imu_gyro, imu_acc, dt: float, commanded_step=(0.0, 0.0, 0.0)) -> Estimate:
        """One tick: sensor readings (see module docstring) -> Estimate (with ``step`` on a support exchange)."""
        p = self.params
        joint_pos = np.asarray(joint_pos, dtype=float)
        if joint_pos.shape != (N_JOINTS,):
            raise ValueError(f"joint_pos must have shape ({N_JOINTS},), got {joint_pos.shape}")

        # attitude: Z-Y-X Euler angles and their rates (project convention: roll = -right-handed x angle)
        R = self._attitude(imu_quat, imu_gyro, imu_acc, dt)
        yaw = math.atan2(R[1, 0], R[0, 0])
        pitch = math.asin(min(max(-R[2, 0], -1.0), 1.0))
        roll_rh = math.atan2(R[2, 1], R[2, 2])
        w0, w1, w2 = (float(v) for v in imu_gyro)
        sr, cr = math.sin(roll_rh), math.cos(roll_rh)
        tp = math.tan(pitch)
        roll_rate = -(w0 + (sr * w1 + cr * w2) * tp)
        pitch_rate = cr * w1 - sr * w2

        # tilted pose: CoM and feet in the yaw-free frame, then in each foot's support frame
        Rh = _rz(-yaw) @ R
        com_h, feet = self._pose(joint_pos, Rh)
        headings = [math.atan2(Rf[1, 0], Rf[0, 0]) for _, Rf, _, _ in feet]
        to_foot = [_rz(-h) for h in headings]
        com_feet = [Rf @ (com_h - f[2]) for Rf, f in zip(to_foot, feet)]
        sup, sw = self._support, 1 - self._support
        self._time_in_step += dt

        # CoM velocity = trunk-origin velocity (accelerometer prediction, corrected toward the finite
        # difference w.r.t. the lower foot) + low-passed finite difference of the CoM relative to the trunk
        trunk_feet = [-(Rf @ f[2]) for Rf, f in zip(to_foot, feet)]
        if self._prev is not None:
            trunk_prev, com_h_prev = self._prev
            low = 0 if feet[0][3] <= feet[1][3] else 1
            v_fd = _rz(headings[low] - headings[sup]) @ ((trunk_feet[low] - trunk_prev[low]) / dt)
            acc = to_foot[sup] @ (Rh @ np.asarray(imu_acc, dtype=float) + GRAVITY)
            v = self._trunk_vel + acc * dt
            self._trunk_vel = v + dt / (p.trunk_vel_tau + dt) * (v_fd - v)
            self._rel_vel += dt / (p.rel_vel_tau + dt) * (to_foot[sup] @ ((com_h - com_h_prev) / dt) - self._rel_vel)
        self._prev = (trunk_feet, com_h)

        d_yaw = _wrap(headings[sw] - headings[sup])
        ankle = to_foot[sup] @ (feet[sw][0] - feet[sup][0])
        gap = feet[sw][3] - feet[sup][3]
        if gap > p.level_band:
            self._swung = True
        elif self._swung and gap >= -p.level_band:
            self._double_support.append((float(ankle[0]), float(ankle[1]), d_yaw))

        step = None
        if gap < -p.exchange_height and self._time_in_step >= p.min_step_time:
            turn = _rz(-d_yaw)
            self._trunk_vel, self._rel_vel = turn @ self._trunk_vel, turn @ self._rel_vel
            size = np.median(self._double_support, axis=0) if self._double_support \
                else np.array([ankle[0], ankle[1], d_yaw])
            step = StepEnd(
                step_index=self._step_index,
                new_support=SIDES[sw],
                theta_pitch_e=pitch,
                theta_roll_e=-roll_rh,
                theta_rate_pitch_e=pitch_rate,
                theta_rate_roll_e=roll_rate,
                step_size=size,
                duration=self._time_in_step,
                commanded=np.array(commanded_step, dtype=float),
                com=com_feet[sw].copy(),
                com_vel=self._trunk_vel + self._rel_vel,
            )
            self._support, self._step_index, self._time_in_step = sw, self._step_index + 1, 0.0
            self._swung, self._double_support = False, []
            sup, sw = sw, sup

        return Estimate(
            pitch=pitch,
            roll=-roll_rh,
            pitch_rate=pitch_rate,
            roll_rate=roll_rate,
            support=SIDES[sup],
            com=com_feet[sup],
            com_vel=self._trunk_vel + self._rel_vel,
            swing_foot=to_foot[sup] @ (feet[sw][2] - feet[sup][2]),
            time_in_step=self._time_in_step,
            step_index=self._step_index,
            step=step,
        )
