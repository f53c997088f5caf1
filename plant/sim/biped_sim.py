"""DART simulation of the kid-size biped (model/biped.urdf) with servo models.

One ``step(joint_targets)`` is one control tick: the targets enter a latency
queue, then ``control_dt / physics_dt`` physics steps run, each computing the
servo torques from the delayed targets and stepping DART. Everything is SI.

Physics
=======
==================  ==========  ==================================================
item                default     notes
==================  ==========  ==================================================
physics_dt          0.001 s     1 kHz. Foot contacts of the stepping gait are
                                unstable at 2 ms (a feasibility probe fell on 10/10
                                seeds) and stable at 1 ms.
control_dt          0.01 s      100 Hz control tick (10 physics steps)
collision           FCL         the ODE detector aborts the process on NaN states
friction            1.0         Coulomb coefficient of every shape (feet, floor)
floor               z = 0       static box, top face at z = 0
self-collision      off         legs of this gait never cross (feet 2 cm apart)
==================  ==========  ==================================================

Servo
=====
Per joint, every physics step, vectorized over the 12 joints:
tau = clip(kp * dead(q_target - q) - kd * dq + ripple, -tau_max, tau_max), plus
DART's implicit joint damping ``joint_damping * dq``. ``q_target`` is the target
sent ``latency_ticks`` control ticks earlier; ``dead`` is an optional backlash
deadband of total width ``backlash`` (rad); ``ripple`` is a torque disturbance
drawn per joint and control tick (std ``torque_noise``; it is what makes
open-loop trials differ between seeds). The compliance of the servo is this PD.

==============  ===========  ===================================================
parameter       default      notes
==============  ===========  ===================================================
kp              80 N m/rad   MX-106-class position loop
kd              1.5 N m s/r  mostly motor back-EMF: stall torque / no-load
                             speed = 8.4 / 4.7 ~ 1.8 for an MX-106 at 12 V. With
                             kd = 0.3 the single-support lateral roll mode
                             (~1.2 Hz, at the stride frequency) is so lightly
                             damped that forward walking fell on 3/3 seeds.
tau_max         8.4 N m      MX-106 stall torque
joint_damping   0.5 N m s/r  DART implicit (unconditionally stable) damping
latency_ticks   1            control ticks between command and actuation
torque_noise    0.05 N m     per joint, per control tick
==============  ===========  ===================================================

Plant variants (a robot unlike the controllers' model): ``latency_ticks``, ``backlash``, weaker ``kp`` or
``torque_limit``, and ``trunk_mass_offset`` (kg added to the trunk, 4.2 kg in the URDF) with
``trunk_com_offset`` (m, the trunk's CoM moved forward along its x axis).

URDF position and velocity limits (6 rad/s) are enforced by DART joint-limit
constraints (``Joint.setLimitEnforcement(True)``).

Sensors
=======
``sense()`` adds Gaussian noise from a numpy Generator seeded in ``reset``,
independent of the torque-ripple generator (sensing never changes the physics).

=========  =====  ======  =====================================================
field      shape  unit    meaning (noise std default)
=========  =====  ======  =====================================================
joint_pos  12     rad     encoder angles, JOINT_NAMES order (0.001)
joint_vel  12     rad/s   joint velocities (0.02)
imu_quat   4      1       (w, x, y, z) trunk frame -> world; perturbed by a
                          random rotation vector (0.005 rad per axis)
imu_gyro   3      rad/s   trunk angular velocity in the trunk frame (0.01)
imu_acc    3      m/s^2   specific force R^T (a - g) in the trunk frame at the
                          trunk origin (hip-joint plane centre), a averaged
                          over the last control tick (0.05)
=========  =====  ======  =====================================================

Ground truth
============
``ground_truth()``, world frame, noise-free:
com, com_vel (m, m/s); trunk_pos (m); trunk_rpy (rad: roll + = lean left,
i.e. minus the right-handed x rotation; pitch + = lean forward; yaw + = left,
from the Z-Y-X decomposition); trunk_angvel (rad/s, world); left_foot,
right_foot = (x, y, z, yaw) of the foot frame (ankle axes intersection, 0.04 m
above the sole); sole_height = lowest sole corner height (m) of (left, right);
left_contact, right_contact (foot touches the floor).

Termination
===========
``fall()`` returns None or a ``Fall``:

==========  =====================================================================
reason      condition
==========  =====================================================================
tilt        angle between trunk z axis and world z axis > 45 deg
height      trunk origin height < 60 % of its height right after ``reset``
numerical   non-finite state or generalized speed norm > 100 (rad/s, m/s); the
            physics then stops advancing (no crash, no hang)
==========  =====================================================================

``push(force_world, duration)`` applies a constant world-frame force at the
trunk CoM from now for ``duration`` s (re-applied every physics step, because
``World.step()`` clears external forces). ``time`` is sim time since ``reset``
(s); ``tick`` counts control ticks since construction.
"""

from __future__ import annotations

import hashlib
from collections import deque
from dataclasses import dataclass

import dartpy as dart
import numpy as np

from interfaces.robot import JOINT_NAMES, N_JOINTS
from model.robot import load_urdf_text, sole_geometry
from plant.sim.config import SimConfig

GRAVITY = np.array([0.0, 0.0, -9.81])
SOLE_CORNERS = sole_geometry()[1]  # left foot frame, m
N_ROOT = 6  # FreeJoint dofs


@dataclass(frozen=True)
class SensorReading:
    """Noisy sensor values of one control tick (see module docstring)."""

    joint_pos: np.ndarray
    joint_vel: np.ndarray
    imu_quat: np.ndarray
    imu_gyro: np.ndarray
    imu_acc: np.ndarray


@dataclass(frozen=True)
class GroundTruthState:
    """Noise-free world-frame state (see module docstring)."""

    com: np.ndarray
    com_vel: np.ndarray
    trunk_pos: np.ndarray
    trunk_rpy: np.ndarray
    trunk_angvel: np.ndarray
    left_foot: np.ndarray
    right_foot: np.ndarray
    sole_height: np.ndarray
    left_contact: bool
    right_contact: bool


@dataclass(frozen=True)
class Fall:
    """Why a trial ended: reason in {"tilt", "height", "numerical"}."""

    reason: str
    detail: str


def standing_pose(extension: float = 0.04) -> np.ndarray:
    """12 joint angles: legs straight down, knees bent to leg shortening ``extension``, feet flat."""
    knee = 2.0 * np.arccos(1.0 - extension)
    leg = np.array([0.0, 0.0, -0.5 * knee, knee, -0.5 * knee, 0.0])
    return np.concatenate([leg, leg])


def _quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    return q if q[0] >= 0.0 else -q


def _perturb(q: np.ndarray, rotvec: np.ndarray) -> np.ndarray:
    """q * exp(rotvec): quaternion q (w, x, y, z) rotated by a body-frame rotation vector."""
    angle = float(np.linalg.norm(rotvec))
    axis = rotvec / angle if angle > 0.0 else rotvec
    w2, (x2, y2, z2) = np.cos(0.5 * angle), np.sin(0.5 * angle) * axis
    w1, x1, y1, z1 = q
    out = np.array([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ])
    return out if out[0] >= 0.0 else -out


def _rpy(R: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) in the project convention from a rotation matrix (Z-Y-X)."""
    yaw = np.arctan2(R[1, 0], R[0, 0])
    pitch = np.arcsin(np.clip(-R[2, 0], -1.0, 1.0))
    roll_rh = np.arctan2(R[2, 1], R[2, 2])
    return np.array([-roll_rh, pitch, yaw])


class BipedSim:
    """The biped on a flat floor; see the module docstring for the spec."""

    def __init__(self, config: SimConfig = SimConfig()):
        self.config = c = config
        self._substeps = int(round(c.control_dt / c.physics_dt))
        self.world = dart.simulation.World()
        self.world.setTimeStep(c.physics_dt)
        self.world.setGravity(GRAVITY)
        self.skel = dart.utils.DartLoader().parseSkeletonString(load_urdf_text(), dart.common.Uri(""))
        self.world.addSkeleton(self.skel)
        self.world.addSkeleton(self._floor())
        self._dofs = np.array([self.skel.getJoint(n).getIndexInSkeleton(0) for n in JOINT_NAMES])
        assert np.array_equal(self._dofs, np.arange(N_ROOT, N_ROOT + N_JOINTS)), "URDF dof order != JOINT_NAMES"
        for n in JOINT_NAMES:
            j = self.skel.getJoint(n)
            j.setLimitEnforcement(True)
            j.setDampingCoefficient(0, c.joint_damping)
        for b in self.skel.getBodyNodes():
            for s in b.getShapeNodes():
                if s.hasDynamicsAspect():
                    s.getDynamicsAspect().setFrictionCoeff(c.friction)
        self.trunk = self.skel.getBodyNode("trunk")
        if c.trunk_mass_offset or c.trunk_com_offset:  # a plant variant: the trunk's mass and CoM off the URDF's
            self.trunk.setMass(self.trunk.getMass() + c.trunk_mass_offset)
            self.trunk.setLocalCOM(self.trunk.getLocalCOM() + [c.trunk_com_offset, 0.0, 0.0])
        self.feet = (self.skel.getBodyNode("l_foot"), self.skel.getBodyNode("r_foot"))
        self._forces = np.zeros(self.skel.getNumDofs())
        self._max_speed2 = c.max_speed**2
        self.tick = 0
        self.reset(0)

    def _floor(self) -> dart.dynamics.Skeleton:
        floor = dart.dynamics.Skeleton("floor")
        _, body = floor.createWeldJointAndBodyNodePair()
        shape = body.createShapeNode(dart.dynamics.BoxShape([20.0, 20.0, 0.1]))
        shape.createCollisionAspect()
        shape.createDynamicsAspect().setFrictionCoeff(self.config.friction)
        tf = dart.math.Isometry3()
        tf.set_translation([0.0, 0.0, -0.05])
        shape.setRelativeTransform(tf)
        return floor

    # ------------------------------------------------------------------ trial control
    def reset(self, seed: int, pose: np.ndarray | None = None) -> None:
        """Place the robot at rest in ``pose`` (default ``standing_pose()``), soles on the floor; reseed noise."""
        c = self.config
        pose = standing_pose() if pose is None else np.asarray(pose, dtype=float)
        plant_seq, sensor_seq = np.random.SeedSequence(seed).spawn(2)
        self._plant_rng = np.random.default_rng(plant_seq)
        self.rng = np.random.default_rng(sensor_seq)
        self.world.reset()
        # a fresh detector drops FCL's broad-phase tree, whose history changes contact order (bit-exact resets)
        self.world.getConstraintSolver().setCollisionDetector(dart.collision.FCLCollisionDetector())
        q = np.zeros(self.skel.getNumDofs())
        q[N_ROOT:] = pose
        self.skel.setPositions(q)
        self.skel.setVelocities(np.zeros_like(q))
        q[5] = -float(self._sole_heights().min())
        self.skel.setPositions(q)
        self._queue = deque([pose.copy() for _ in range(c.latency_ticks)])
        self._push_force = np.zeros(3)
        self._push_steps = 0
        self._fault: str | None = None
        self._lying = False
        self._v_prev = self.trunk.getLinearVelocity().copy()
        self._acc = np.zeros(3)
        self._stand_height = float(self.trunk.getWorldTransform().translation()[2])
        self.time = 0.0

    def _sole_heights(self) -> np.ndarray:
        """Lowest sole-corner height (m) of the left and right foot."""
        out = np.empty(2)
        for i, (foot, corners) in enumerate(zip(self.feet, (SOLE_CORNERS, SOLE_CORNERS * [1.0, -1.0, 1.0]))):
            F = foot.getWorldTransform()
            out[i] = (corners @ F.rotation()[2] + F.translation()[2]).min()
        return out

    def push(self, force_world: np.ndarray, duration: float) -> None:
        """Apply ``force_world`` (N, world frame) at the trunk CoM for ``duration`` s from now."""
        self._push_force = np.asarray(force_world, dtype=float).copy()
        self._push_steps = int(round(duration / self.config.physics_dt))

    # ------------------------------------------------------------------ dynamics
    def step(self, joint_targets: np.ndarray) -> None:
        """One control tick: queue the targets, run the physics steps with the delayed targets."""
        c = self.config
        self._queue.append(np.asarray(joint_targets, dtype=float).copy())
        target = self._queue.popleft()
        self.tick += 1
        self.time += c.control_dt
        if self._fault is not None or self._lying:
            return
        skel, world, forces = self.skel, self.world, self._forces
        kp, kd, lim, half_gap = c.kp, c.kd, c.torque_limit, 0.5 * c.backlash
        ripple = self._plant_rng.normal(0.0, c.torque_noise, N_JOINTS)
        com_local = self.trunk.getLocalCOM()
        for _ in range(self._substeps):
            q = skel.getPositions()
            dq = skel.getVelocities()
            if not dq @ dq < self._max_speed2:  # also catches NaN
                self._fault = f"generalized speed norm {np.sqrt(dq @ dq):.3g} at t={self.time:.3f}s"
                return
            err = target - q[N_ROOT:]
            if half_gap > 0.0:
                err = np.sign(err) * np.maximum(np.abs(err) - half_gap, 0.0)
            forces[N_ROOT:] = np.clip(kp * err - kd * dq[N_ROOT:] + ripple, -lim, lim)
            skel.setForces(forces)
            if self._push_steps > 0:
                self.trunk.addExtForce(self._push_force, com_local, False, True)
                self._push_steps -= 1
            world.step()
        v = self.trunk.getLinearVelocity()
        self._acc = (v - self._v_prev) / c.control_dt
        self._v_prev = v.copy()
        if not np.isfinite(skel.getPositions()).all():
            self._fault = f"non-finite positions at t={self.time:.3f}s"

    def lie_still(self) -> None:
        """Stop the physics until the next ``reset``: a fallen robot lies where it fell, at rest (its
        velocities zeroed), instead of flailing on under its joint targets until the solver diverges."""
        self.skel.setVelocities(np.zeros(self.skel.getNumDofs()))
        self._acc = np.zeros(3)
        self._v_prev = np.zeros(3)
        self._lying = True

    # ------------------------------------------------------------------ outputs
    def sense(self) -> SensorReading:
        """Noisy sensor reading of the current state."""
        c, rng = self.config, self.rng
        R = self.trunk.getWorldTransform().rotation()
        gyro = self.trunk.getSpatialVelocity()[:3]
        acc = R.T @ (self._acc - GRAVITY)
        return SensorReading(
            joint_pos=self.skel.getPositions()[N_ROOT:] + rng.normal(0.0, c.joint_pos_noise, N_JOINTS),
            joint_vel=self.skel.getVelocities()[N_ROOT:] + rng.normal(0.0, c.joint_vel_noise, N_JOINTS),
            imu_quat=_perturb(_quat(R), rng.normal(0.0, c.orientation_noise, 3)),
            imu_gyro=gyro + rng.normal(0.0, c.gyro_noise, 3),
            imu_acc=acc + rng.normal(0.0, c.acc_noise, 3),
        )

    def ground_truth(self) -> GroundTruthState:
        """Noise-free world-frame state."""
        T = self.trunk.getWorldTransform()
        feet = []
        for foot in self.feet:
            F = foot.getWorldTransform()
            p, R = F.translation(), F.rotation()
            feet.append(np.array([p[0], p[1], p[2], np.arctan2(R[1, 0], R[0, 0])]))
        contacts = self.world.getLastCollisionResult()
        return GroundTruthState(
            com=self.skel.getCOM(),
            com_vel=self.skel.getCOMLinearVelocity(),
            trunk_pos=T.translation(),
            trunk_rpy=_rpy(T.rotation()),
            trunk_angvel=T.rotation() @ self.trunk.getSpatialVelocity()[:3],
            left_foot=feet[0],
            right_foot=feet[1],
            sole_height=self._sole_heights(),
            left_contact=bool(contacts.inCollision(self.feet[0])),
            right_contact=bool(contacts.inCollision(self.feet[1])),
        )

    def fall(self) -> Fall | None:
        """None while the robot stands or walks, else why the trial ended."""
        c = self.config
        if self._fault is not None:
            return Fall("numerical", self._fault)
        T = self.trunk.getWorldTransform()
        tilt = float(np.arccos(np.clip(T.rotation()[2, 2], -1.0, 1.0)))
        if tilt > c.fall_tilt:
            return Fall("tilt", f"trunk tilt {np.rad2deg(tilt):.1f} deg at t={self.time:.2f}s")
        h = float(T.translation()[2])
        if h < c.fall_height_fraction * self._stand_height:
            return Fall("height", f"trunk height {h:.3f} m < {c.fall_height_fraction:.0%} of {self._stand_height:.3f} m")
        return None

    def state_hash(self) -> str:
        """SHA-1 of the generalized positions and velocities (bit-exact determinism checks)."""
        h = hashlib.sha1(self.skel.getPositions().tobytes())
        h.update(self.skel.getVelocities().tobytes())
        return h.hexdigest()
